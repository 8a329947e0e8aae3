"""The paper's benchmark functions F1-F4 (its Table 1) as vectorised problems, with their true minima.

Each problem is 2-D on [-10, 10]^2 (F3 takes any dimension) and evaluates a whole population at once:
``f(X)`` maps X of shape (n, dim) to (n,) values; ``evaluate(X)`` gives the optimizers ``(values, zeros)``
(no constraints). ``true_minimum`` and ``argmin`` come from a 4001 x 4001 grid plus local refinement
(../shared/paper/NOTES.md), refined further by Nelder-Mead to 7 digits; ``paper`` holds the paper's Table 3
row for each algorithm as ``(average best-so-far, median best-so-far, average mean fitness)``; ``note`` says
where our reading of the garbled formula, or the paper's numbers, differ and why.

The readings (they match Haupt & Haupt, *Practical Genetic Algorithms*, 2004, test functions f13, f14, f5,
f7)::

    F1 = (x^2 + y^2)^0.25 sin(30 ((x + 0.5)^2 + y^2)^0.1) + |x| + |y|
    F2 = J0(x^2 + y^2) + 0.1 |1 - x| + 0.1 |1 - y|          J0: Bessel function of the first kind, order 0
    F3 = sum_i (|x_i| - 10 cos(sqrt(|10 x_i|)))
    F4 = x sin(4x) + 1.1 y sin(2y)
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np


def bessel_j0(x: np.ndarray) -> np.ndarray:
    """Bessel function of the first kind, order 0 (scipy.special's Cephes implementation)."""
    from scipy.special import j0

    return j0(np.asarray(x, dtype=np.float64))


@dataclass(frozen=True)
class BenchmarkFunction:
    """A box-bounded test function evaluated on a whole population (minimisation)."""

    name: str
    formula: str
    dim: int
    true_minimum: float
    argmin: tuple
    #: algorithm name -> (average best-so-far, median best-so-far, average mean fitness) of the paper's Table 3
    paper: dict = field(default_factory=dict)
    note: str = ""
    bound: float = 10.0

    @property
    def lower(self) -> np.ndarray:
        return np.full(self.dim, -self.bound)

    @property
    def upper(self) -> np.ndarray:
        return np.full(self.dim, self.bound)

    def __call__(self, X: np.ndarray) -> np.ndarray:
        """The function's values at the points X, shape (n, dim) -> (n,)."""
        X = np.asarray(X, dtype=np.float64)
        if X.ndim != 2 or X.shape[1] != self.dim:
            raise ValueError(f"{self.name}: expected points of shape (n, {self.dim}), got {X.shape}")
        return _FORMULAS[self.name.split()[0]](X)

    def evaluate(self, X: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The optimizers' protocol (base.py): ``(f, cv)``, unconstrained, so cv = 0."""
        f = self(X)
        return f, np.zeros(f.shape)


def _f1(X):
    x, y = X[:, 0], X[:, 1]
    return (x * x + y * y) ** 0.25 * np.sin(30.0 * ((x + 0.5) ** 2 + y * y) ** 0.1) + np.abs(x) + np.abs(y)


def _f2(X):
    x, y = X[:, 0], X[:, 1]
    return bessel_j0(x * x + y * y) + 0.1 * np.abs(1.0 - x) + 0.1 * np.abs(1.0 - y)


def _f3(X):
    return np.sum(np.abs(X) - 10.0 * np.cos(np.sqrt(np.abs(10.0 * X))), axis=1)


def _f4(X):
    x, y = X[:, 0], X[:, 1]
    return x * np.sin(4.0 * x) + 1.1 * y * np.sin(2.0 * y)


def _rastrigin(X):
    return 10.0 * X.shape[1] + np.sum(X * X - 10.0 * np.cos(2.0 * np.pi * X), axis=1)


def _ackley(X):
    d = X.shape[1]
    return (-20.0 * np.exp(-0.2 * np.sqrt(np.sum(X * X, axis=1) / d))
            - np.exp(np.sum(np.cos(2.0 * np.pi * X), axis=1) / d) + 20.0 + np.e)


def _griewank(X):
    i = np.sqrt(np.arange(1, X.shape[1] + 1))
    return 1.0 + np.sum(X * X, axis=1) / 4000.0 - np.prod(np.cos(X / i), axis=1)


def _schwefel(X):
    return 418.9828872724338 * X.shape[1] - np.sum(X * np.sin(np.sqrt(np.abs(X))), axis=1)


_FORMULAS = {"F1": _f1, "F2": _f2, "F3": _f3, "F4": _f4, "Rastrigin": _rastrigin, "Ackley": _ackley,
             "Griewank": _griewank, "Schwefel": _schwefel}

F1 = BenchmarkFunction(
    "F1", "(x^2+y^2)^0.25 sin(30((x+0.5)^2+y^2)^0.1) + |x| + |y|", 2, -0.2474052, (-0.2021499, 0.0),
    paper={"ICA": (2.4e-3, 1.9e-3, 3e-3), "NICA": (2e-3, 1.2e-3, 2.6e-3), "PSO": (3.2e-3, 2.8e-3, 3.9e-3),
           "GA": (0.252, 0.231, 0.326)},
    note="The paper's values (about +0.002) cannot come from F1 as printed, whose minimum is -0.2474 at "
         "(-0.2022, 0); near 0 is the value at the origin (0). We report our F1 against its true minimum.")
F2 = BenchmarkFunction(
    "F2", "J0(x^2+y^2) + 0.1|1-x| + 0.1|1-y|", 2, -0.3355865, (1.0, 1.6606053),
    paper={"ICA": (-0.313, -0.316, -0.31), "NICA": (-0.336, -0.328, -0.342), "PSO": (-0.306, -0.312, -0.297),
           "GA": (-0.280, -0.29, -0.268)},
    note="The paper's NICA row is internally inconsistent: its average best (-0.336) and average mean fitness "
         "(-0.342) lie below the true minimum -0.335587, while its median best is -0.328.")
F3 = BenchmarkFunction(
    "F3", "sum_i (|x_i| - 10 cos(sqrt(|10 x_i|)))", 2, -20.0, (0.0, 0.0),
    paper={"ICA": (-19.45, -19.67, -19.33), "NICA": (-19.51, -19.73, -19.42), "PSO": (-17.5, -17.83, -19.39),
           "GA": (-16.10, -16.23, -15.86)},
    note="The printed formula lost the absolute value of x_i (read literally its minimum is -28.057 at "
         "(-4.111, -4.111), which every algorithm finds). The minimum -20 is a cusp at the origin and "
         "-16.1297 is a wide trap; runs that end in the trap pull the averages to about -19.")
F4 = BenchmarkFunction(
    "F4", "x sin(4x) + 1.1 y sin(2y)", 2, -18.5547211, (9.0389916, 8.6681890),
    paper={"ICA": (-18.19, -18.29, -18.13), "NICA": (-18.13, -18.23, -18.7), "PSO": (-13.70, -13.82, -13.63),
           "GA": (-17.82, -17.92, -17.76)},
    note="The paper's NICA average mean fitness (-18.7) lies below the true minimum -18.5547, so it cannot "
         "be a mean of F4 values; the four corner minima (+-9.039, +-8.668) are equal.")

#: name -> function, in the paper's order
FUNCTIONS: dict[str, BenchmarkFunction] = {f.name: f for f in (F1, F2, F3, F4)}


def _held_out(kind: str, dim: int, bound: float, argmin: float, formula: str) -> BenchmarkFunction:
    return BenchmarkFunction(f"{kind} {dim}", formula, dim, 0.0, (argmin,) * dim, bound=bound)


#: Functions the paper did not use, in 2 and 10 dimensions (standard definitions and boxes, minimum 0): the
#: optimizers' changes are checked on these as well, so nothing is tuned on F1-F4 or the missions alone.
HELD_OUT: dict[str, BenchmarkFunction] = {f.name: f for dim in (2, 10) for f in (
    _held_out("Rastrigin", dim, 5.12, 0.0, "10 d + sum_i (x_i^2 - 10 cos(2 pi x_i))"),
    _held_out("Ackley", dim, 32.768, 0.0, "-20 exp(-0.2 sqrt(mean x_i^2)) - exp(mean cos(2 pi x_i)) + 20 + e"),
    _held_out("Griewank", dim, 600.0, 0.0, "1 + sum_i x_i^2 / 4000 - prod_i cos(x_i / sqrt(i))"),
    _held_out("Schwefel", dim, 500.0, 420.9687463, "418.98289 d - sum_i x_i sin(sqrt(|x_i|))"))}

#: Table 3's row labels
TABLE3_ROWS = ("Average best-so-far", "Median best-so-far", "Average mean fitness")

__all__ = ["F1", "F2", "F3", "F4", "FUNCTIONS", "HELD_OUT", "TABLE3_ROWS", "BenchmarkFunction", "bessel_j0"]
