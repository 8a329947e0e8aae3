"""Our optimizers against mealpy's in the same run, on the same objective, at the same evaluation budget.

    pip install '.[bench]'          # mealpy 3.0.x (it pins numpy <= 1.26: use a separate venv if need be)
    python benchmarks/peers.py --runs 5 --json peers.json
    python benchmarks/peers.py --objective planner --runs 3        # the default mission instead of F1-F4

Pairs: our ICA vs mealpy ``OriginalICA``, our PSO vs mealpy ``LDW_PSO`` (the linearly decreasing inertia
weight of ours), our GA vs mealpy ``BaseGA``; mealpy has no NICA. Both sides get the paper's Table 2
parameters where the two libraries share them, the same population, and the same number of objective
evaluations (mealpy: ``termination={"max_fe": N}``, ours: ``max_evaluations=N``; the objective calls mealpy
really makes are counted and printed: OriginalICA overshoots the budget slightly because its population grows).
mealpy's LDW_PSO validator refuses w_max < 0.5, so Table 2's 0.2 is set on the model after construction.

Per pair it prints our time / their time and our cost / their cost (medians over the runs and objectives):

* time: wall seconds of one whole run (initialisation included);
* cost: on F1-F4 the gap above the true minimum (the functions' values are negative, so a plain ratio has no
  meaning), ``(ours - f*) / (theirs - f*)`` of the mean over runs; on the planner the mission cost itself.

mealpy's OriginalICA has known defects (../shared/paper/NOTES.md): its power normalisation crashes on many
seeds with negative costs, and its colonies grow every epoch. Crashes are counted and reported, and a crashed
run is left out of the ratios.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import statistics
import sys
import time
import warnings

import numpy as np

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), ".."))

from nica_mission.optimizers import minimize  # noqa: E402
from nica_mission.optimizers.functions import FUNCTIONS  # noqa: E402

PAIRS = (("ica", "mealpy OriginalICA"), ("pso", "mealpy LDW_PSO"), ("ga", "mealpy BaseGA"))


def mealpy_model(peer: str, population: int, epochs: int):
    from mealpy.evolutionary_based.GA import BaseGA
    from mealpy.human_based.ICA import OriginalICA
    from mealpy.swarm_based.PSO import LDW_PSO

    if peer == "mealpy OriginalICA":
        return OriginalICA(epoch=epochs, pop_size=population, empire_count=6, assimilation_coeff=2.0,
                           revolution_prob=0.3, revolution_rate=0.3, zeta=0.2)
    if peer == "mealpy LDW_PSO":
        model = LDW_PSO(epoch=epochs, pop_size=population, c1=1.0, c2=1.0, w_min=0.1, w_max=0.5)
        model.w_max = 0.2   # Table 2's w_max; mealpy's validator insists on w_max >= 0.5
        return model
    if peer == "mealpy BaseGA":
        return BaseGA(epoch=epochs, pop_size=population, pc=0.7, pm=0.2, selection="tournament")
    raise ValueError(peer)


def run_mealpy(peer: str, problem, budget: int, population: int, seed: int):
    from mealpy import FloatVar

    calls = [0]

    def objective(x):
        calls[0] += 1
        return _scalar(problem, np.asarray(x, dtype=np.float64)[None, :])

    spec = {"bounds": FloatVar(lb=problem.lower.tolist(), ub=problem.upper.tolist()), "obj_func": objective,
            "minmax": "min", "log_to": None}
    # Epochs as many as the budget allows at one population per epoch (LDW_PSO's inertia schedule uses it);
    # the evaluation budget stops every model.
    model = mealpy_model(peer, population, epochs=max(1, math.ceil((budget - population) / population)))
    t0 = time.perf_counter()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        best = model.solve(spec, termination={"max_fe": budget}, seed=seed)
    return time.perf_counter() - t0, float(best.target.fitness), calls[0]


def _scalar(problem, X) -> float:
    """One number for mealpy, which has no constraint handling: the cost when feasible, else the static penalty
    ``1e6 + cost + 100 cv`` (above every feasible mission time). Ours keep cost and violation apart."""
    f, cv = problem.evaluate(X)
    return float(f[0]) if cv[0] == 0 else 1.0e6 + float(f[0]) + 100.0 * float(cv[0])


def run_ours(alg: str, problem, budget: int, population: int, seed: int):
    t0 = time.perf_counter()
    res = minimize(problem, alg, rng=seed, max_iterations=None, max_evaluations=budget, population=population)
    cost = float(res.fun) if res.maxcv == 0 else 1.0e6 + float(res.fun) + 100.0 * float(res.maxcv)
    return time.perf_counter() - t0, cost, int(res.nfev)


def objectives(kind: str):
    if kind == "functions":
        return [(name, f, f.true_minimum) for name, f in FUNCTIONS.items()]
    from nica_mission.comparison import build_planning_problem

    spec = os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "missions", "north_tehran.toml")
    return [("north_tehran", build_planning_problem(os.path.abspath(spec)), None)]


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--runs", type=int, default=5, help="runs per pair and objective (default 5)")
    ap.add_argument("--population", type=int, default=100)
    ap.add_argument("--evaluations", type=int, default=10_000, help="budget per run (default 10000)")
    ap.add_argument("--objective", choices=["functions", "planner"], default="functions")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--json", metavar="PATH")
    args = ap.parse_args(argv)
    try:
        import mealpy
    except ImportError:
        print("peers.py needs mealpy: pip install '.[bench]'", file=sys.stderr)
        return 2

    print(f"mealpy {mealpy.__version__}, numpy {np.__version__}; {args.runs} runs x {args.evaluations} "
          f"evaluations, population {args.population}, objective: {args.objective}")
    objs = objectives(args.objective)
    pairs = []
    for ours, peer in PAIRS:
        time_ratios, cost_ours, cost_theirs, crashes, done = [], [], [], 0, 0
        rows = []
        for name, problem, fstar in objs:
            t_o, c_o, t_t, c_t, n_t = [], [], [], [], []
            for r in range(args.runs):
                seed = args.seed * 1000 + r
                to, co, nfev = run_ours(ours, problem, args.evaluations, args.population, seed)
                assert nfev == args.evaluations, (ours, nfev)
                try:
                    tt, ct, nt = run_mealpy(peer, problem, args.evaluations, args.population, seed)
                except Exception as exc:  # noqa: BLE001 - a peer's crash is a measurement
                    crashes += 1
                    rows.append(f"    {name} run {r}: {peer} crashed: {type(exc).__name__}: {exc}"[:160])
                    continue
                t_o.append(to), c_o.append(co), t_t.append(tt), c_t.append(ct), n_t.append(nt)
                done += 1
            if not t_o:
                continue
            ratio = statistics.median(t_o) / statistics.median(t_t)
            time_ratios.append(ratio)
            shift = fstar if fstar is not None else 0.0
            cost_ours.append(float(np.mean(c_o)) - shift)
            cost_theirs.append(float(np.mean(c_t)) - shift)
            rows.append(f"    {name:13s} ours {statistics.median(t_o) * 1e3:8.1f} ms  theirs "
                        f"{statistics.median(t_t) * 1e3:9.1f} ms  time x{ratio:.4f}   mean cost ours "
                        f"{np.mean(c_o):.6g} theirs {np.mean(c_t):.6g}   their evaluations {np.mean(n_t):.0f}")
        time_ratio = statistics.median(time_ratios) if time_ratios else math.nan
        cost_ratio = _cost_ratio(cost_ours, cost_theirs)
        print(f"{ours:4s} vs {peer:20s} time ratio {time_ratio:.4f} ({1 / time_ratio:.0f}x faster)   "
              f"cost ratio {cost_ratio:.4g}   runs {done}, {peer} crashes {crashes}")
        print("\n".join(rows))
        pairs.append({"ours": ours, "peer": peer, "time_ratio": time_ratio, "cost_ratio": cost_ratio,
                      "runs": done, "crashes": crashes})
    if args.json:
        with open(args.json, "w") as fh:
            json.dump({"pairs": pairs, "objective": args.objective, "evaluations": args.evaluations,
                       "population": args.population}, fh, indent=2)
    return 0


def _cost_ratio(ours, theirs) -> float:
    """Sum of our gaps over the sum of theirs (0/0 -> 1: both exact)."""
    a, b = float(np.sum(ours)), float(np.sum(theirs))
    if b == 0.0:
        return 1.0 if a == 0.0 else math.inf
    return a / b


if __name__ == "__main__":
    sys.exit(main())
