"""One interface for every optimizer, shaped like ``scipy.optimize.minimize``.

    result = minimize(problem, "nica", rng=7, max_iterations=200)

A *problem* has ``lower`` and ``upper`` bound arrays of shape (dim,) and ``evaluate(X) -> (f, cv)`` mapping a
whole population X of shape (n, dim) in one call to its costs ``f`` (minimisation) and its constraint
violations ``cv`` >= 0, both of shape (n,); ``cv == 0`` is feasible. An unconstrained problem may return ``f``
alone (cv = 0). The cost and the violation stay apart, as scipy's ``OptimizeResult.maxcv``: no sentinel cost
folds feasibility into ``f``.

Ranking (Deb, "An efficient constraint handling method for genetic algorithms", CMAME 186, 2000): a feasible
point beats an infeasible one, two infeasible points compare by their violation, two feasible ones by their
cost, i.e. the order of the pairs ``(cv, f)``. :func:`improves`, :func:`ranking` and :func:`best_index` apply it;
algorithms that need one number per point (ICA's powers, NICA's masses) use :func:`merit`, Deb's
parameter-less scalar with the same order. Without violations all of them reduce to plain comparisons of
``f`` (and cost nothing more).

The :class:`Evaluator` is the only thing that calls ``evaluate``: it counts evaluated points (not calls),
refuses to exceed the budget and tracks the best point ever evaluated by that ranking, so every algorithm
reports best-so-far the same way.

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

    Keys: ``x`` (best point), ``fun`` (its cost), ``maxcv`` (its constraint violation, 0 when feasible),
    ``nit`` (generations run), ``nfev`` (points evaluated), ``history_best`` / ``history_maxcv`` /
    ``history_mean`` (cost and violation of the best-so-far point and the population-mean cost after
    initialisation and after each generation: ``nit + 1`` values), ``history_nfev`` (evaluations used at each
    of those points), ``population`` / ``population_fun`` / ``population_cv`` (final population),
    ``algorithm``, ``seconds``, ``success`` (a finite cost and no violation), ``message``.
    """

    def __getattr__(self, name):
        try:
            return self[name]
        except KeyError as exc:
            raise AttributeError(name) from exc

    __setattr__ = dict.__setitem__

    def __repr__(self) -> str:
        keys = ("algorithm", "fun", "maxcv", "nit", "nfev", "seconds", "message")
        return "OptimizeResult(" + ", ".join(f"{k}={self.get(k)!r}" for k in keys) + ")"


class Evaluator:
    """Counts evaluations, enforces the budget exactly, and keeps the best point seen (by ``(cv, f)``)."""

    def __init__(self, problem, max_evaluations: int | None):
        self.problem = problem
        self.max_evaluations = max_evaluations
        self.nfev = 0
        self.best_x: np.ndarray | None = None
        self.best_fun = math.inf
        self.best_cv = math.inf

    @property
    def remaining(self) -> int | float:
        return math.inf if self.max_evaluations is None else self.max_evaluations - self.nfev

    def __call__(self, X: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``(f, cv)`` of the points ``X`` (fresh arrays: callers keep them)."""
        X = np.asarray(X, dtype=np.float64)
        n = X.shape[0]
        if n > self.remaining:
            raise OptimizerError(f"evaluation budget exceeded: {n} asked, {self.remaining} left")
        if n == 0:
            return np.empty(0), np.empty(0)
        out = self.problem.evaluate(X)
        if isinstance(out, tuple):
            if len(out) != 2:
                raise OptimizerError(f"problem.evaluate returned a tuple of {len(out)}, expected (f, cv)")
            f, cv = np.array(out[0], dtype=np.float64), np.array(out[1], dtype=np.float64)
        else:
            f, cv = np.array(out, dtype=np.float64), np.zeros(n)
        if f.shape != (n,) or cv.shape != (n,):
            raise OptimizerError(f"problem.evaluate returned shapes {f.shape} and {cv.shape}, expected ({n},)")
        i = int(f.argmin())                          # the first NaN if there is one
        if np.count_nonzero(cv) or math.isnan(f[i]):  # the rare cases; a NaN in cv counts as non-zero
            bad = np.isnan(f) | np.isnan(cv)         # a failed evaluation is infinitely bad and infeasible
            f[bad], cv[bad] = np.inf, np.inf
            if cv.min() < 0:
                raise OptimizerError("problem.evaluate returned a negative constraint violation")
            i = best_index(f, cv)
        self.nfev += n
        if (cv[i], f[i]) < (self.best_cv, self.best_fun):
            self.best_fun, self.best_cv = float(f[i]), float(cv[i])
            self.best_x = X[i].copy()
        return f, cv


def improves(f: np.ndarray, cv: np.ndarray, f_ref: np.ndarray, cv_ref: np.ndarray) -> np.ndarray:
    """Where ``(cv, f)`` ranks strictly before ``(cv_ref, f_ref)`` (Deb's rule), elementwise."""
    if not (np.count_nonzero(cv) or np.count_nonzero(cv_ref)):      # count_nonzero: cheaper than any()
        return f < f_ref
    return (cv < cv_ref) | ((cv == cv_ref) & (f < f_ref))


def ranking(f: np.ndarray, cv: np.ndarray) -> np.ndarray:
    """Indices from best to worst by ``(cv, f)``; ties keep their order (a stable sort)."""
    if not np.count_nonzero(cv):
        return np.argsort(f, kind="stable")
    return np.lexsort((f, cv))


def best_index(f: np.ndarray, cv: np.ndarray) -> int:
    """The first best point by ``(cv, f)``."""
    if not np.count_nonzero(cv):
        return int(f.argmin())
    low = cv.min()
    return int(np.where(cv == low, f, np.inf).argmin()) if math.isfinite(low) else int(f.argmin())


def merit(f: np.ndarray, cv: np.ndarray) -> np.ndarray:
    """One number per point in the order of ``(cv, f)`` (Deb 2000): ``f`` where feasible, the worst feasible
    cost of the set plus ``cv`` where not (``cv`` alone when nothing is feasible). ``f`` itself when every
    point is feasible. Two infeasible points with equal ``cv`` tie (their costs do not count)."""
    if not np.count_nonzero(cv):
        return f
    feasible = (cv == 0) & np.isfinite(f)
    worst = float(f[feasible].max()) if feasible.any() else 0.0
    return np.where(cv == 0, f, worst + cv)


def best_of(X: np.ndarray, f: np.ndarray, cv: np.ndarray, n: int):
    """The best ``n`` rows of ``(X, f, cv)`` by Deb's rule, best first: (mu + lambda) truncation."""
    keep = ranking(f, cv)[:n]
    return X.take(keep, axis=0), f[keep], cv[keep]


def tournament(rng: np.random.Generator, m: np.ndarray, k: int, size: int) -> np.ndarray:
    """``k`` winners of tournaments of ``size`` entrants drawn uniformly with replacement from the points of
    merit ``m`` (lower wins; the first entrant of equals)."""
    entrants = rng.integers(0, m.size, size=(k, size))
    return entrants[np.arange(k), m[entrants].argmin(axis=1)]


def gaussian_mutation(rng: np.random.Generator, X: np.ndarray, rate: float, sigma, *,
                      at_least_one: bool = False) -> np.ndarray:
    """``X`` with each coordinate, with probability ``rate``, moved by N(0, sigma^2) (``sigma`` a number or a
    (dim,) row); ``at_least_one``: every row gets at least one coordinate moved, so that none is a copy."""
    mutate = rng.random(X.shape) < rate
    if at_least_one:
        mutate[np.arange(X.shape[0]), rng.integers(0, X.shape[1], X.shape[0])] = True
    return np.where(mutate, X + rng.standard_normal(X.shape) * sigma, X)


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

    def initial_population(self, n: int) -> np.ndarray:
        """The first population: uniform in the box, its first rows replaced by the problem's own starting
        points where it offers some (``problem.initial_points(n, rng) -> (m, dim) or None``, e.g. the planner's
        paths around no-fly zones); problems without them get exactly the uniform population."""
        X = self.random_population(n)
        hook = getattr(self.problem, "initial_points", None)
        seeds = hook(n, self.rng) if hook is not None else None
        if seeds is not None and len(seeds):
            m = min(n, len(seeds))
            X[:m] = self.clip(np.asarray(seeds, dtype=np.float64)[:m])
        return X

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
        # The generations the run is planned for, for schedules that run from start to end (PSO's inertia,
        # NICA's shrinking attractor set): the iteration limit, or what the budget allows.
        planned = [] if max_iterations is None else [max_iterations]
        if max_evaluations is not None:
            per_step = self.evaluations_per_step()
            planned.append(max(1, math.ceil((max_evaluations - self.params["population"]) / per_step)))
        self.planned_iterations = min(planned)
        self.iteration = 0
        self.initialize()
        hist_best = [self.evaluate.best_fun]
        hist_cv = [self.evaluate.best_cv]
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
            hist_cv.append(self.evaluate.best_cv)
            hist_mean.append(self.population_mean())
            hist_nfev.append(self.evaluate.nfev)
            if callback is not None and callback(self.iteration, self.evaluate.best_fun):
                message = "stopped by callback"
                break
        else:
            if max_iterations is not None and self.evaluate.remaining <= 0:
                message = "evaluation budget used"
        X, F = self.population_arrays()
        ev = self.evaluate
        if ev.best_cv > 0:
            message += "; no feasible point found"
        return OptimizeResult(
            x=ev.best_x, fun=ev.best_fun, maxcv=ev.best_cv, nit=self.iteration, nfev=ev.nfev,
            history_best=np.asarray(hist_best), history_maxcv=np.asarray(hist_cv), history_mean=np.asarray(hist_mean),
            history_nfev=np.asarray(hist_nfev), population=X, population_fun=F, population_cv=self.cv.copy(),
            algorithm=self.name, seconds=time.perf_counter() - t0,
            success=bool(math.isfinite(ev.best_fun) and ev.best_cv == 0), message=message)

    def population_arrays(self):
        return self.X, self.f

    def evaluations_per_step(self) -> int:
        """Points one generation evaluates (for :attr:`planned_iterations`)."""
        return self.params["population"]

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
    ``callback(iteration, best_fun)`` is called after each generation; returning True stops the run. The result's
    ``fun`` and ``maxcv`` are the cost and the constraint violation of the best point by ``(cv, f)``.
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
