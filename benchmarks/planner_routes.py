"""The algorithms on held-out planning problems: random launch/landing pairs on each shipped DTM.

    python benchmarks/planner_routes.py                              # 2 pairs per DTM, 5 runs, 4 algorithms
    python benchmarks/planner_routes.py --pairs 3 --runs 10 --config "e3:nica:kbest_end=0.3"
    python benchmarks/planner_routes.py --shipped --runs 20          # the shipped missions themselves

Each pair keeps its spec's vehicle, constraints and planner settings and draws a new launch and landing on the
same DTM (seeded, so the pairs are the same on every call): a straight distance between 0.5 and 1.5 times the
shipped one, both ends where the spec's takeoff altitude clears the terrain. These are the problems the
optimizers' parameters are checked on, so that nothing is tuned on the shipped missions alone. Every
algorithm gets the same evaluation budget (the population times iterations + 1 of the spec, as ``benchmark
planner``). Per problem it prints each config's median mission time over the runs that ended feasible, its
feasible runs, and its rank by (feasible runs, median); then, for the first config against the best of the
others, whether the difference of the medians is more than the runs' spread (a percentile-bootstrap interval
and a one-sided Mann-Whitney U test, scipy.stats): a lowest median of 20 runs alone can be luck when the runs
of two algorithms split between the same two routes.
"""

from __future__ import annotations

import argparse
import glob
import math
import os
import sys
import time
import zlib

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
REPO = os.path.dirname(HERE)
sys.path.insert(0, REPO)
sys.path.insert(0, HERE)

from nica_study import parse_config  # noqa: E402

from nica_mission import comparison as cmp  # noqa: E402
from nica_mission.errors import NicaError  # noqa: E402

DEFAULT_CONFIGS = ("nica:nica", "ica:ica", "ga:ga", "pso:pso")


def random_pairs(spec_path: str, count: int, seed: int):
    """``count`` (launch, landing) lat/lon pairs on the spec's DTM that make a valid planning problem."""
    from nica_mission.planner import PlanningProblem, load_terrain_for
    from nica_mission.spec import load_spec

    spec = load_spec(spec_path)
    terrain = load_terrain_for(spec)
    a = np.array(terrain.local_from_latlon(*spec.mission.launch), float)
    b = np.array(terrain.local_from_latlon(*spec.mission.landing), float)
    shipped = float(np.hypot(*(b - a)))
    box = terrain.bounds_local
    inset = 0.1 * min(box.x_max_m - box.x_min_m, box.y_max_m - box.y_min_m)
    # Seeded by the spec's file name, not its path: the same pairs from any checkout.
    rng = np.random.default_rng([seed, zlib.crc32(os.path.basename(spec_path).encode())])
    pairs = []
    for _ in range(2000):
        if len(pairs) == count:
            break
        p = rng.uniform([box.x_min_m + inset, box.y_min_m + inset], [box.x_max_m - inset, box.y_max_m - inset])
        r, t = rng.uniform(0.5, 1.5) * shipped, rng.uniform(0, 2 * math.pi)
        q = p + r * np.array([math.cos(t), math.sin(t)])
        ends = [tuple(float(v) for v in terrain.latlon_from_local(*xy)) for xy in (p, q)]
        try:
            PlanningProblem(spec.replace("mission", launch=list(ends[0]), landing=list(ends[1])), terrain)
        except NicaError:
            continue
        pairs.append(ends)
    return pairs, spec


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--config", action="append", help="LABEL:ALGORITHM[:KEY=VALUE,...] (repeatable)")
    ap.add_argument("--pairs", type=int, default=2, help="random pairs per DTM (default 2)")
    ap.add_argument("--shipped", action="store_true", help="the shipped missions instead of random pairs")
    ap.add_argument("--runs", type=int, default=5)
    ap.add_argument("--seed", type=int, default=0, help="seed of the pairs (default 0)")
    ap.add_argument("--workers", type=int, default=1)
    ap.add_argument("--iterations", type=int, help="generations the budget is sized for (default: the spec's)")
    ap.add_argument("--specs", nargs="*", default=sorted(glob.glob(os.path.join(REPO, "missions", "*.toml"))))
    args = ap.parse_args(argv)
    configs = [parse_config(c) for c in (args.config or DEFAULT_CONFIGS)]
    runs, problems = [], []
    for path in args.specs:
        path = os.path.abspath(path)
        if args.shipped:
            from nica_mission.spec import load_spec

            spec = load_spec(path)
            cases = [(os.path.basename(path)[:-5], ())]
        else:
            pairs, spec = random_pairs(path, args.pairs, args.seed)
            cases = [(f"{os.path.basename(path)[:-5]} #{i}", (("mission", (("launch", ends[0]),
                                                                           ("landing", ends[1]))),))
                     for i, ends in enumerate(pairs)]
        budget = spec.planner.population * ((args.iterations or spec.planner.iterations) + 1)
        for label, overrides in cases:
            problems.append(label)
            for name, alg, options in configs:
                for s in cmp.seeds(0, args.runs):
                    runs.append(cmp.Run(algorithm=alg, seed=s, max_iterations=None, max_evaluations=budget,
                                        options={"population": spec.planner.population, **options},
                                        factory=cmp.build_planning_problem, factory_args=(path, overrides),
                                        label=f"{name}|{label}"))
    t0 = time.perf_counter()
    results = cmp.run_all(runs, workers=args.workers)
    print(f"{len(runs)} runs, {args.runs} per config and problem, {time.perf_counter() - t0:.0f} s")
    by = {}
    for r in results:
        by.setdefault(r.label, []).append(r)
    print(f"{'problem':30s}" + "".join(f"{c[0]:>18s}" for c in configs))
    wins = {c[0]: 0 for c in configs}
    for label in problems:
        cells, keys = [], {}
        for name, _, _ in configs:
            group = by[f"{name}|{label}"]
            ok = [r.fun for r in group if r.maxcv == 0]
            med = float(np.median(ok)) if ok else math.inf
            keys[name] = (-len(ok), med)
            cells.append(f"{med:10.1f} {len(ok):2d}/{len(group):<2d}")
        best = min(keys.values())
        for name, key in keys.items():
            wins[name] += key == best
        print(f"{label:30s}" + "".join(f"{c:>18s}" for c in cells))
    print("cells: median mission time (s) over the feasible runs, feasible runs; "
          "first place (most feasible, then lowest median): "
          + ", ".join(f"{k} {v}" for k, v in wins.items()))
    first = configs[0][0]
    print(f"\n{first} against the best of the others (most feasible runs, then the lowest median) where they differ: "
          f"{first}'s median less the rival's (s) with its 95 % bootstrap interval, and the one-sided "
          f"Mann-Whitney p of {first}'s times not being lower (near 0: {first} is faster; near 1: the rival is)")
    for label in problems:
        costs = {name: np.array([r.fun for r in by[f"{name}|{label}"] if r.maxcv == 0]) for name, _, _ in configs}
        rival = min((n for n in costs if n != first),
                    key=lambda n: (-costs[n].size, np.median(costs[n]) if costs[n].size else math.inf))
        if costs[first].size < 2 or costs[rival].size < 2:
            print(f"{label:30s} vs {rival:6s} feasible runs {costs[first].size} against {costs[rival].size}")
            continue
        diff, low, high, p = compare_medians(costs[first], costs[rival])
        if abs(high - low) < 1e-9 and abs(diff) < 1e-9:
            continue                                 # every run of both ends on the same route
        more = "" if costs[first].size == costs[rival].size else \
            f"  (feasible runs {costs[first].size} against {costs[rival].size})"
        print(f"{label:30s} vs {rival:6s} {diff:+8.1f} s [{low:+7.1f}, {high:+7.1f}]  p = {p:.3f}{more}")
    return 0


def compare_medians(a: np.ndarray, b: np.ndarray, seed: int = 0):
    """``median(a) - median(b)``, its 95 % percentile-bootstrap interval, and the one-sided Mann-Whitney U
    p-value of "a is not stochastically lower than b" (scipy.stats)."""
    from scipy import stats

    diff = float(np.median(a) - np.median(b))
    boot = stats.bootstrap((a, b), lambda x, y, axis=-1: np.median(x, axis=axis) - np.median(y, axis=axis),
                           n_resamples=2000, method="percentile", vectorized=True,
                           random_state=np.random.default_rng(seed))
    p = float(stats.mannwhitneyu(a, b, alternative="less").pvalue)
    return diff, float(boot.confidence_interval.low), float(boot.confidence_interval.high), p


if __name__ == "__main__":
    sys.exit(main())
