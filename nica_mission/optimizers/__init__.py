"""Optimizers behind one interface: ``minimize(problem, algorithm, rng=..., max_iterations=...)``."""

from .base import Evaluator, OptimizeResult, Optimizer, minimize
from .ica import ICA
from .nica import NICA

#: name -> class; the CLI, the spec and the benchmarks all read this one table.
ALGORITHMS: dict[str, type[Optimizer]] = {"nica": NICA, "ica": ICA}

__all__ = ["ALGORITHMS", "Evaluator", "ICA", "NICA", "OptimizeResult", "Optimizer", "minimize"]
