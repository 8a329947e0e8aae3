"""Optimizers behind one interface: ``minimize(problem, algorithm, rng=..., max_iterations=...)``."""

from .base import Evaluator, OptimizeResult, Optimizer, minimize
from .ga import GA
from .ica import ICA
from .nica import NICA
from .pso import PSO

#: name -> class; the CLI, the spec and the benchmarks all read this one table.
ALGORITHMS: dict[str, type[Optimizer]] = {"nica": NICA, "ica": ICA, "pso": PSO, "ga": GA}

__all__ = ["ALGORITHMS", "Evaluator", "GA", "ICA", "NICA", "OptimizeResult", "Optimizer", "PSO", "minimize"]
