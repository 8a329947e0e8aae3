"""Repeated independent runs of the optimizers, and the paper's comparisons built from them.

A :class:`Run` names a problem, an algorithm, a seed and a budget; :func:`execute` carries it out and returns a
compact :class:`RunResult` (best cost and point, evaluations, histories). :func:`run_all` carries out many runs
serially, over local processes (``workers``) or on a Dask distributed scheduler (``dask`` address). Each run
draws its random numbers only from its own seed, so the results do not depend on where or in which order the
runs are carried out: parallel equals serial bit for bit.

On top of that:

* :func:`function_runs` / :func:`summarize_functions` / :func:`format_table3`: the paper's Table 3 (average
  best-so-far, median best-so-far, average mean fitness) on F1-F4, with the paper's values and the true minima;
* :func:`planner_runs` / :func:`summarize_planner` / :func:`format_planner`: the four algorithms on planning
  scenarios at an equal evaluation budget (Fig. 8);
* :func:`plot_convergence`: mean best-so-far (or mean cost) per generation, one line per algorithm.

Library code: nothing here prints. Progress is reported through ``progress(done, total)``.
"""

from __future__ import annotations

import math
import time
import warnings
from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from .errors import NicaError, OptimizerError

#: algorithm registry key -> the name the paper's tables use
DISPLAY = {"ica": "ICA", "nica": "NICA", "pso": "PSO", "ga": "GA"}
#: the paper's column order
PAPER_ORDER = ("ica", "nica", "pso", "ga")
#: a run "hits" the minimum when its best cost is within this of the true minimum
HIT_TOLERANCE = 1e-3


class ComparisonError(NicaError):
    """A benchmark cannot be set up or carried out (bad names, unreachable scheduler, ...)."""


# ----- runs ------------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class Run:
    """One independent optimisation run.

    The problem is either ``problem`` itself (it must pickle, as the benchmark functions do) or built in the
    process that carries out the run by ``factory(*factory_args)`` (cached per process: a planning problem
    loads its DTM once per worker).
    """

    algorithm: str
    seed: tuple
    max_iterations: int | None
    max_evaluations: int | None = None
    options: dict = field(default_factory=dict)
    problem: object = None
    factory: Callable | None = None
    factory_args: tuple = ()
    label: str = ""


@dataclass
class RunResult:
    label: str
    algorithm: str
    seed: tuple
    fun: float
    maxcv: float
    x: np.ndarray
    nfev: int
    nit: int
    seconds: float
    history_best: np.ndarray
    history_maxcv: np.ndarray
    history_mean: np.ndarray
    history_nfev: np.ndarray
    final_mean: float
    extra: dict = field(default_factory=dict)

    def same_outcome(self, other: "RunResult") -> bool:
        """Equal in everything but the time taken."""
        return (self.label == other.label and self.algorithm == other.algorithm and self.seed == other.seed
                and self.nfev == other.nfev and self.nit == other.nit
                and np.array_equal(self.x, other.x) and _same_float(self.fun, other.fun)
                and _same_float(self.maxcv, other.maxcv)
                and np.array_equal(self.history_best, other.history_best)
                and np.array_equal(self.history_maxcv, other.history_maxcv)
                and np.array_equal(self.history_mean, other.history_mean)
                and np.array_equal(self.history_nfev, other.history_nfev) and self.extra == other.extra)


def _same_float(a, b) -> bool:
    return a == b or (math.isnan(a) and math.isnan(b))


_PROBLEMS: dict = {}


def _problem_of(run: Run):
    if run.problem is not None:
        return run.problem
    if run.factory is None:
        raise ComparisonError(f"run {run.label!r}: no problem and no factory")
    key = (getattr(run.factory, "__module__", ""), getattr(run.factory, "__qualname__", repr(run.factory)),
           run.factory_args)
    if key not in _PROBLEMS:
        _PROBLEMS[key] = run.factory(*run.factory_args)
    return _PROBLEMS[key]


def execute(run: Run) -> RunResult:
    """Carry out one run (in whatever process this is)."""
    from .optimizers import minimize

    problem = _problem_of(run)
    res = minimize(problem, run.algorithm, rng=list(run.seed), max_iterations=run.max_iterations,
                   max_evaluations=run.max_evaluations, **run.options)
    extra = {}
    details = getattr(problem, "details", None)
    if callable(details) and res.x is not None:
        d = details(np.asarray(res.x)[None, :])
        extra = {"feasible": bool(d.violations.feasible[0]), "time_s": float(d.time_s[0]),
                 "length_m": float(d.length_m[0])}
    return RunResult(label=run.label, algorithm=run.algorithm, seed=tuple(run.seed), fun=float(res.fun),
                     maxcv=float(res.maxcv), x=None if res.x is None else np.asarray(res.x), nfev=int(res.nfev), nit=int(res.nit),
                     seconds=float(res.seconds), history_best=np.asarray(res.history_best),
                     history_maxcv=np.asarray(res.history_maxcv),
                     history_mean=np.asarray(res.history_mean), history_nfev=np.asarray(res.history_nfev),
                     final_mean=float(res.history_mean[-1]), extra=extra)


def run_all(runs: list[Run], *, workers: int = 1, dask: str | None = None,
            progress: Callable[[int, int], None] | None = None, dask_timeout_s: float = 10.0) -> list[RunResult]:
    """Carry out ``runs`` and return their results in the same order.

    ``workers`` > 1 spreads them over that many local processes; ``dask`` is the address of a running Dask
    distributed scheduler (``tcp://host:8786``) to send them to instead (needs the ``dask`` extra).
    """
    from .parallel import map_ordered

    runs = list(runs)
    if workers < 1:
        raise ComparisonError(f"workers: expected a whole number >= 1, got {workers}")
    _check_algorithms(runs)
    return map_ordered(execute, runs, workers=workers, dask=dask, progress=progress, dask_timeout_s=dask_timeout_s)


def _check_algorithms(runs):
    from .optimizers import ALGORITHMS

    for run in runs:
        if run.algorithm not in ALGORITHMS:
            raise ComparisonError(f"unknown algorithm {run.algorithm!r} (known: {', '.join(ALGORITHMS)})")
        cls = ALGORITHMS[run.algorithm]
        try:
            cls(**run.options)
        except (TypeError, ValueError) as exc:
            raise OptimizerError(f"{run.algorithm}: {exc}") from None


def seeds(base: int, runs: int) -> list[tuple]:
    """Seeds of ``runs`` independent runs: ``(base, 0), (base, 1), ...`` (numpy SeedSequence entropy)."""
    return [(int(base), r) for r in range(runs)]


def split_options(algorithms, options: dict) -> dict:
    """``{"nica.alpha": 0.5, "population": 50}`` -> per-algorithm option dicts.

    A key ``ALG.NAME`` goes to that algorithm only; a plain ``NAME`` goes to every listed algorithm that has
    that option, and must belong to at least one of them.
    """
    from .optimizers import ALGORITHMS

    out = {a: {} for a in algorithms}
    for key, value in options.items():
        if "." in key:
            alg, name = key.split(".", 1)
            alg = alg.lower()
            if alg not in out:
                raise ComparisonError(f"--option {key}: {alg!r} is not among the algorithms run "
                                      f"({', '.join(out)})")
            if name not in ALGORITHMS[alg].option_names():
                raise ComparisonError(f"--option {key}: {alg} has no option {name!r} (its options: "
                                      f"{', '.join(ALGORITHMS[alg].option_names())})")
            out[alg][name] = value
        else:
            takers = [a for a in out if key in ALGORITHMS[a].option_names()]
            if not takers:
                raise ComparisonError(f"--option {key}: no algorithm run has this option")
            for a in takers:
                out[a][key] = value
    return out


# ----- Table 3: the benchmark functions ---------------------------------------------------------------------
def function_runs(functions, algorithms=PAPER_ORDER, *, runs: int = 20, iterations: int | None = 100,
                  evaluations: int | None = None, population: int = 100, seed: int = 0,
                  options: dict | None = None) -> list[Run]:
    """The runs of Table 3: every algorithm on every function, ``runs`` seeds each (the same seeds for all)."""
    from .optimizers.functions import FUNCTIONS

    per_alg = split_options(algorithms, options or {})
    out = []
    for fname in functions:
        if fname not in FUNCTIONS:
            raise ComparisonError(f"unknown function {fname!r} (known: {', '.join(FUNCTIONS)})")
        for alg in algorithms:
            opts = {"population": population, **per_alg[alg]}
            for s in seeds(seed, runs):
                out.append(Run(algorithm=alg, seed=s, max_iterations=iterations, max_evaluations=evaluations,
                               options=opts, problem=FUNCTIONS[fname], label=fname))
    return out


def summarize_functions(results: list[RunResult], seconds: float) -> dict:
    """Table 3 as ``{"seconds": s, "functions": {"F1": {"NICA": {mean, median, mean_fitness, hits,
    evaluations}, ...}, ...}}`` (the JSON schema of ``benchmark functions --json``)."""
    from .optimizers.functions import FUNCTIONS

    table: dict = {}
    for (fname, alg), group in _groups(results).items():
        f = FUNCTIONS[fname]
        best = np.array([r.fun for r in group])
        nfev = np.array([r.nfev for r in group])
        table.setdefault(fname, {})[DISPLAY.get(alg, alg.upper())] = {
            "mean": float(best.mean()),
            "median": float(np.median(best)),
            "mean_fitness": float(np.mean([r.final_mean for r in group])),
            "hits": int(np.sum(best - f.true_minimum <= HIT_TOLERANCE)),
            "evaluations": int(nfev[0]) if np.all(nfev == nfev[0]) else float(nfev.mean()),
        }
    return {"seconds": float(seconds), "functions": table}


def _groups(results):
    groups: dict = {}
    for r in results:
        groups.setdefault((r.label, r.algorithm), []).append(r)
    return groups


def format_table3(summary: dict, runs: int) -> str:
    """The printed Table 3: ours, the paper's (in brackets) and the true minimum; hits and evaluations."""
    from .optimizers.functions import FUNCTIONS, TABLE3_ROWS

    lines = []
    keys = (("mean", 0), ("median", 1), ("mean_fitness", 2))
    for fname, per_alg in summary["functions"].items():
        f = FUNCTIONS[fname]
        algs = [DISPLAY[a] for a in PAPER_ORDER if DISPLAY[a] in per_alg] + \
               [a for a in per_alg if a not in DISPLAY.values()]
        lines.append(f"{fname} = {f.formula}   true minimum {f.true_minimum:g} at {f.argmin}")
        lines.append(f"  {'':22s}" + "".join(f"{a:>22s}" for a in algs))
        for label, (key, i) in zip(TABLE3_ROWS, keys):
            cells = []
            for a in algs:
                paper = f.paper.get(a)
                ref = f" ({paper[i]:.4g})" if paper else ""
                cells.append(f"{per_alg[a][key]:.5g}{ref}")
            lines.append(f"  {label:22s}" + "".join(f"{c:>22s}" for c in cells))
        lines.append(f"  {'hits (1e-3) of ' + str(runs):22s}" + "".join(f"{per_alg[a]['hits']:>22d}" for a in algs))
        lines.append(f"  {'evaluations per run':22s}" + "".join(f"{per_alg[a]['evaluations']:>22g}" for a in algs))
        if f.note:
            lines.append(f"  note: {f.note}")
        lines.append("")
    lines += [
        "Ours first, the paper's Table 3 in brackets. Best-so-far: the best cost of any point evaluated in a run. "
        "Mean fitness: the mean cost of the final population, averaged over the runs.",
        "Why ours differ beyond the notes above:",
        "* Mean fitness: ICA and NICA re-draw 11-30 % of their colonies every generation (revolution: at random, "
        "NICA's from its memory of the best points in the second half), "
        "GA mutates 20 % of the genes, so their population means stay far above their best; the paper's "
        "values, close to its best-so-far, must average something else (its definition is not given).",
        "* NICA: the default is the repaired NICA (a pull proportional to the distance, GSA's shrinking Kbest of "
        "attractors, no velocity memory, no move that raises a colony's constraint violation, revolution from a "
        "memory of the best points once the imperialist alone attracts); the paper's eqs. (3)-(9) as printed "
        "(--option nica.variant=paper) pull "
        "each colony toward all members of its empire with a distance-independent force, so colonies gather at "
        "the empire's weighted median, not at the imperialist, and re-drawn colonies do not come back in time: "
        "that reading finds the right basin but not the exact minimum, unlike the paper's claim (its own F4 "
        "median, -18.23, is 0.32 above the minimum too). Details: nica_mission/optimizers/nica.py.",
        "* ICA is the standard one at Table 2's parameters; PSO (greedy moves, a ring of neighbours) and GA "
        "((mu + lambda) survival) keep Table 2's parameters with operators chosen by measurement (pso.py, ga.py); "
        "ours beat the paper's ICA, PSO and GA rows on F2 and F4, and the paper gives too little detail "
        "(operators, bounds handling) to say why.",
    ]
    return "\n".join(lines)


def convergence_curves(results: list[RunResult], label: str, key: str = "history_best",
                       stat: str = "mean") -> dict:
    """algorithm -> (generations, mean (or median) over runs of ``key`` per generation, mean evaluations per
    generation). Runs that stopped at different generations are cut to the shortest. For ``history_best`` a
    run counts at a generation only once its best-so-far point is feasible (NaN while no run is)."""
    reduce = {"mean": np.nanmean, "median": np.nanmedian}[stat]
    out = {}
    for (lab, alg), group in _groups(results).items():
        if lab != label:
            continue
        n = min(len(getattr(r, key)) for r in group)
        curves = np.array([getattr(r, key)[:n] for r in group], dtype=np.float64)
        if key == "history_best":
            curves[np.array([r.history_maxcv[:n] for r in group]) > 0] = np.nan
        nfev = np.array([r.history_nfev[:n] for r in group]).mean(axis=0)
        with np.errstate(invalid="ignore"), warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)             # all-NaN generations stay NaN
            out[alg] = (np.arange(n), reduce(curves, axis=0), nfev)
    return out


def plot_convergence(curves: dict, path, *, title: str, ylabel: str = "mean best-so-far cost",
                     reference: float | None = None, log: bool = False, dashed: dict | None = None,
                     dashed_label: str = "median") -> None:
    """One line per algorithm over the generations (``dashed``: a second set, e.g. medians, drawn dashed in
    the same colours); written atomically as PNG."""
    import io

    import matplotlib

    from .formats import atomic_write

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6.4, 4.2), dpi=110)
    try:
        for alg in [a for a in PAPER_ORDER if a in curves] + [a for a in curves if a not in PAPER_ORDER]:
            gen, y, _ = curves[alg]
            line, = ax.plot(gen, y, label=DISPLAY.get(alg, alg), linewidth=1.6)
            if dashed and alg in dashed:
                g2, y2, _ = dashed[alg]
                ax.plot(g2, y2, color=line.get_color(), linestyle="--", linewidth=1.0)
        if dashed:
            ax.plot([], [], color="0.3", linestyle="--", linewidth=1.0, label=f"dashed: {dashed_label}")
        if reference is not None:
            ax.axhline(reference, color="0.4", linestyle="--", linewidth=1.0, label=f"true minimum {reference:g}")
        if log:
            ax.set_yscale("log")
        ax.set_xlabel("generation")
        ax.set_ylabel(ylabel)
        ax.set_title(title)
        ax.grid(True, alpha=0.3)
        ax.legend()
        fig.tight_layout()
        buf = io.BytesIO()
        fig.savefig(buf, format="png")
        atomic_write(path, buf.getvalue())   # the one writer: atomic, and readable like any other file
    finally:
        plt.close(fig)


# ----- Fig. 8: the planner ----------------------------------------------------------------------------------
def build_planning_problem(spec_path: str, overrides: tuple = ()):
    """The planning problem of a spec file (used in the worker processes; see :class:`Run`)."""
    from .planner import PlanningProblem, load_terrain_for
    from .spec import load_spec

    spec = load_spec(spec_path)
    for section, values in overrides:
        spec = spec.replace(section, **dict(values))
    return PlanningProblem(spec, load_terrain_for(spec))


def planner_runs(spec_path: str, algorithms=PAPER_ORDER, *, runs: int = 20, evaluations: int,
                 population: int, seed: int = 0, options: dict | None = None, label: str | None = None,
                 overrides: tuple = ()) -> list[Run]:
    """Every algorithm on one planning scenario, ``runs`` seeds each, all at the same evaluation budget."""
    per_alg = split_options(algorithms, options or {})
    label = label or spec_path
    out = []
    for alg in algorithms:
        opts = {"population": population, **per_alg[alg]}
        for s in seeds(seed, runs):
            out.append(Run(algorithm=alg, seed=s, max_iterations=None, max_evaluations=evaluations, options=opts,
                           factory=build_planning_problem, factory_args=(spec_path, overrides), label=label))
    return out


def summarize_planner(results: list[RunResult], seconds: float) -> dict:
    """``{"seconds": s, "scenarios": {label: {"NICA": {mean, median, best, feasible, runs, seconds_per_run,
    evaluations, rank}, ...}}}``. mean, median and best are over the runs that ended feasible (None when none
    did); rank 1 has the most feasible runs, then the lowest median, then the lowest mean."""
    table: dict = {}
    for (label, alg), group in _groups(results).items():
        cost = np.array([r.fun for r in group if r.maxcv == 0])
        table.setdefault(label, {})[DISPLAY.get(alg, alg.upper())] = {
            "mean": float(cost.mean()) if cost.size else None,
            "median": float(np.median(cost)) if cost.size else None,
            "best": float(cost.min()) if cost.size else None,
            "feasible": int(sum(r.maxcv == 0 for r in group)),
            "runs": len(group),
            "seconds_per_run": float(np.mean([r.seconds for r in group])),
            "evaluations": float(np.mean([r.nfev for r in group])),
            "mean_time_s_feasible": _mean_or_none([r.extra["time_s"] for r in group
                                                   if r.extra.get("feasible")]),
        }
    for per_alg in table.values():
        order = sorted(per_alg, key=lambda a: (-per_alg[a]["feasible"], _or_inf(per_alg[a]["median"]),
                                               _or_inf(per_alg[a]["mean"])))
        for rank, a in enumerate(order, start=1):
            per_alg[a]["rank"] = rank
    return {"seconds": float(seconds), "scenarios": table}


def _or_inf(value):
    return math.inf if value is None else value


def _mean_or_none(values):
    return float(np.mean(values)) if values else None


def format_planner(summary: dict) -> str:
    lines = []
    for label, per_alg in summary["scenarios"].items():
        lines.append(f"{label}")
        lines.append(f"  {'algorithm':10s}{'mean cost':>14s}{'median':>14s}{'best':>14s}{'feasible':>10s}"
                     f"{'s/run':>8s}{'evals':>9s}{'rank':>6s}")
        for a in sorted(per_alg, key=lambda a: per_alg[a]["rank"]):
            r = per_alg[a]
            lines.append(f"  {a:10s}{_cell(r['mean'])}{_cell(r['median'])}{_cell(r['best'])}"
                         f"{str(r['feasible']) + '/' + str(r['runs']):>10s}{r['seconds_per_run']:8.2f}"
                         f"{r['evaluations']:9.0f}{r['rank']:6d}")
        lines.append("")
    lines.append("Cost: mission time in seconds, over the runs that ended feasible (every algorithm ranks a "
                 "feasible path before any infeasible one); rank: most feasible runs, then lowest median.")
    return "\n".join(lines)


def _cell(value) -> str:
    return f"{'-':>14s}" if value is None else f"{value:14.6g}"


def elapsed(t0: float) -> float:
    return time.perf_counter() - t0
