"""One interface for every optimizer, shaped like ``scipy.optimize.minimize``.

    result = minimize(problem, "nica", rng=7, max_iterations=200)

A *problem* has ``lower`` and ``upper`` bound arrays of shape (dim,) and ``evaluate(X) -> ndarray`` mapping a
whole population X of shape (n, dim) to costs of shape (n,) in one call (minimisation). The
:class:`Evaluator` is the only thing that calls it: it counts evaluated points (not calls), refuses to exceed
the budget and tracks the best point ever evaluated, so every algorithm reports best-so-far the same way.

An algorithm is a subclass of :class:`Optimizer` that declares its options (name -> default, check) and fills
two hooks: ``initialize()`` (evaluate the first population) and ``step()`` (one generation). Randomness comes
only from the ``numpy.random.Generator`` handed to it.
"""

from __future__ import annotations

import math
import time
from typing import Callable

import numpy as np

from ..errors import OptimizerError


class OptimizeResult(dict):
    """Result of :func:`minimize`: a dict with attribute access (as scipy's).

    Keys: ``x`` (best point), ``fun`` (its cost), ``nit`` (generations run), ``nfev`` (points evaluated),
    ``history_best`` / ``history_mean`` (best-so-far and population-mean cost after initialisation and after
    each generation: ``nit + 1`` values), ``history_nfev`` (evaluations used at each of those points),
    ``population`` / ``population_fun`` (final population), ``algorithm``, ``seconds``, ``success``,
    ``message``.
    """

    def __getattr__(self, name):
        try:
            return self[name]
        except KeyError as exc:
            raise AttributeError(name) from exc

    __setattr__ = dict.__setitem__

    def __repr__(self) -> str:
        keys = ("algorithm", "fun", "nit", "nfev", "seconds", "message")
        return "OptimizeResult(" + ", ".join(f"{k}={self.get(k)!r}" for k in keys) + ")"


class Evaluator:
    """Counts evaluations, enforces the budget exactly, and keeps the best point seen."""

    def __init__(self, problem, max_evaluations: int | None):
        self.problem = problem
        self.max_evaluations = max_evaluations
        self.nfev = 0
        self.best_x: np.ndarray | None = None
        self.best_fun = math.inf

    @property
    def remaining(self) -> int | float:
        return math.inf if self.max_evaluations is None else self.max_evaluations - self.nfev

    def __call__(self, X: np.ndarray) -> np.ndarray:
        X = np.asarray(X, dtype=np.float64)
        n = X.shape[0]
        if n > self.remaining:
            raise OptimizerError(f"evaluation budget exceeded: {n} asked, {self.remaining} left")
        if n == 0:
            return np.empty(0)
        f = np.array(self.problem.evaluate(X), dtype=np.float64)    # our own copy: callers keep it
        if f.shape != (n,):
            raise OptimizerError(f"problem.evaluate returned shape {f.shape}, expected ({n},)")
        i = int(f.argmin())                      # the first NaN if there is one
        if math.isnan(f[i]):                     # a failed evaluation counts as infinitely bad
            f[np.isnan(f)] = np.inf
            i = int(f.argmin())
        self.nfev += n
        if f[i] < self.best_fun:
            self.best_fun = float(f[i])
            self.best_x = X[i].copy()
        return f


def _positive_int(v):
    return None if isinstance(v, (int, np.integer)) and not isinstance(v, bool) and v > 0 else "a whole number > 0"


def _fraction(v):
    return None if _is_number(v) and 0.0 <= v <= 1.0 else "a number in [0, 1]"


def _non_negative(v):
    return None if _is_number(v) and v >= 0 else "a number >= 0"


def _positive(v):
    return None if _is_number(v) and v > 0 else "a number > 0"


def _is_number(v) -> bool:
    return isinstance(v, (int, float, np.integer, np.floating)) and not isinstance(v, bool) and math.isfinite(v)


checks = {"positive_int": _positive_int, "fraction": _fraction, "non_negative": _non_negative,
          "positive": _positive}


class Optimizer:
    """Base of all algorithms: option handling, the run loop, history and the result."""

    name = "base"
    #: option name -> (default, check); check(value) returns None or what the value should be.
    options: dict = {"population": (100, _positive_int)}

    def __init__(self, **options):
        for key in options:
            if key not in self.options:
                raise TypeError(f"unknown option {key!r} for {self.name}")
        self.params = {}
        for key, (default, check) in self.options.items():
            value = options.get(key, default)
            problem = check(value)
            if problem is not None:
                raise ValueError(f"{key}: expected {problem}, got {value!r}")
            self.params[key] = value

    @classmethod
    def option_names(cls):
        return tuple(cls.options)

    # ----- hooks ---------------------------------------------------------------------------------------
    def initialize(self) -> None:
        raise NotImplementedError

    def step(self) -> None:
        raise NotImplementedError

    # ----- helpers for subclasses ---------------------------------------------------------------------
    def random_population(self, n: int) -> np.ndarray:
        return self._lo + self.rng.random((n, self.dim)) * self._width

    def clip(self, X: np.ndarray, out: np.ndarray | None = None) -> np.ndarray:
        """``X`` clipped to the box (``np.clip``'s values; ``out=X`` clips in place)."""
        return np.minimum(np.maximum(X, self._lo, out=out), self._hi, out=out)

    # ----- the loop ------------------------------------------------------------------------------------
    def run(self, problem, rng, *, max_iterations: int | None, max_evaluations: int | None,
            callback: Callable | None = None) -> OptimizeResult:
        if max_iterations is None and max_evaluations is None:
            raise OptimizerError("give max_iterations or max_evaluations")
        if max_evaluations is not None and max_evaluations < self.params["population"]:
            raise OptimizerError(f"max_evaluations {max_evaluations} is below the population "
                                 f"{self.params['population']}: not even one generation fits")
        t0 = time.perf_counter()
        self.problem = problem
        self.rng = np.random.default_rng(rng)
        self.lower = np.asarray(problem.lower, dtype=np.float64)
        self.upper = np.asarray(problem.upper, dtype=np.float64)
        self.dim = self.lower.size
        # The bounds as plain numbers when every axis has the same ones (the benchmark functions, the unit box
        # of the planner): an (n, dim) array against a scalar is one contiguous loop, against a (dim,) row a
        # broadcast that costs twice as much on few dimensions. The values are the same either way.
        self._lo, self._hi = _same_on_every_axis(self.lower), _same_on_every_axis(self.upper)
        self._width = _same_on_every_axis(self.upper - self.lower)
        self.evaluate = Evaluator(problem, max_evaluations)
        self.iteration = 0
        self.initialize()
        hist_best = [self.evaluate.best_fun]
        hist_mean = [self.population_mean()]
        hist_nfev = [self.evaluate.nfev]
        message = "maximum number of iterations reached"
        while max_iterations is None or self.iteration < max_iterations:
            if self.evaluate.remaining <= 0:
                message = "evaluation budget used"
                break
            self.iteration += 1
            self.step()
            hist_best.append(self.evaluate.best_fun)
            hist_mean.append(self.population_mean())
            hist_nfev.append(self.evaluate.nfev)
            if callback is not None and callback(self.iteration, self.evaluate.best_fun):
                message = "stopped by callback"
                break
        else:
            if max_iterations is not None and self.evaluate.remaining <= 0:
                message = "evaluation budget used"
        X, F = self.population_arrays()
        return OptimizeResult(
            x=self.evaluate.best_x, fun=self.evaluate.best_fun, nit=self.iteration, nfev=self.evaluate.nfev,
            history_best=np.asarray(hist_best), history_mean=np.asarray(hist_mean),
            history_nfev=np.asarray(hist_nfev), population=X, population_fun=F, algorithm=self.name,
            seconds=time.perf_counter() - t0, success=bool(np.isfinite(self.evaluate.best_fun)), message=message)

    def population_arrays(self):
        return self.X, self.f

    def population_mean(self) -> float:
        """Mean cost of the population, over its finite costs when some are infinite."""
        f = self.population_arrays()[1]
        mean = float(f.sum()) / f.size           # f.mean() bit for bit, without its overhead
        if math.isfinite(mean):
            return mean
        finite = f[np.isfinite(f)]
        return float(finite.mean()) if finite.size else math.inf


def _same_on_every_axis(a: np.ndarray):
    """``a`` as one float when all its entries are equal, else ``a`` itself."""
    return float(a[0]) if a.size and np.all(a == a[0]) else a


def minimize(problem, algorithm="nica", *, rng=None, max_iterations: int | None = 100,
             max_evaluations: int | None = None, callback: Callable | None = None, **options) -> OptimizeResult:
    """Minimise ``problem`` with the named algorithm (or an :class:`Optimizer` instance).

    ``rng`` is a seed or a ``numpy.random.Generator``; the same seed gives the same result bit for bit.
    The run stops after ``max_iterations`` generations or when ``max_evaluations`` points have been
    evaluated, whichever comes first (give ``max_iterations=None`` to run on budget alone).
    ``callback(iteration, best_fun)`` is called after each generation; returning True stops the run.
    """
    from . import ALGORITHMS

    if isinstance(algorithm, Optimizer):
        if options:
            raise OptimizerError("pass options to the Optimizer instance, not to minimize()")
        opt = algorithm
    else:
        name = str(algorithm).lower()
        if name not in ALGORITHMS:
            raise OptimizerError(f"unknown algorithm {algorithm!r} (known: {', '.join(ALGORITHMS)})")
        try:
            opt = ALGORITHMS[name](**options)
        except (TypeError, ValueError) as exc:
            raise OptimizerError(f"{name}: {exc}") from None
    return opt.run(problem, rng, max_iterations=max_iterations, max_evaluations=max_evaluations,
                   callback=callback)
