"""The measurements behind the NICA docstring: variants of an algorithm on F1-F4 and on held-out functions.

    python benchmarks/nica_study.py                                  # shipped NICA vs the paper's vs ICA
    python benchmarks/nica_study.py --config "gl:nica:greedy='late'" --config "k2:nica:kbest_min=2"
    python benchmarks/nica_study.py --suite held-out --runs 10 --iterations 300

A config is ``LABEL:ALGORITHM[:KEY=VALUE,...]`` (values parsed as Python literals). Per function it prints the
runs ending within 1e-3 of the true minimum (hits) and the median gap above it; per config the totals.
F1-F4 run at the paper's budget (population 100, 100 generations, 20 runs) unless told otherwise; the
held-out suite (Rastrigin, Ackley, Griewank, Schwefel in 2 and 10 dimensions, optimizers/functions.py) is the
check that a change tuned on F1-F4 is not tuned to them alone.
"""

from __future__ import annotations

import argparse
import ast
import os
import sys
import time

import numpy as np

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), ".."))

from nica_mission import comparison as cmp  # noqa: E402
from nica_mission.optimizers.functions import FUNCTIONS, HELD_OUT  # noqa: E402

DEFAULT_CONFIGS = ("nica:nica", "paper:nica:variant='paper'", "ica:ica")


def parse_config(text: str):
    parts = text.split(":", 2)
    if len(parts) < 2:
        raise SystemExit(f"--config {text!r}: expected LABEL:ALGORITHM[:KEY=VALUE,...]")
    options = {}
    if len(parts) == 3 and parts[2]:
        for item in parts[2].split(","):
            key, value = item.split("=", 1)
            options[key.strip()] = ast.literal_eval(value.strip())
    return parts[0], parts[1], options


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--config", action="append", help="LABEL:ALGORITHM[:KEY=VALUE,...] (repeatable)")
    ap.add_argument("--suite", choices=["paper", "held-out", "both"], default="paper")
    ap.add_argument("--runs", type=int, default=20)
    ap.add_argument("--iterations", type=int, default=100)
    ap.add_argument("--evaluations", type=int, help="a budget of evaluations instead of generations")
    ap.add_argument("--population", type=int, default=100)
    ap.add_argument("--workers", type=int, default=1)
    args = ap.parse_args(argv)
    configs = [parse_config(c) for c in (args.config or DEFAULT_CONFIGS)]
    suite = {}
    if args.suite in ("paper", "both"):
        suite.update(FUNCTIONS)
    if args.suite in ("held-out", "both"):
        suite.update(HELD_OUT)
    runs = []
    for label, alg, options in configs:
        for name, f in suite.items():
            for s in cmp.seeds(0, args.runs):
                runs.append(cmp.Run(algorithm=alg, seed=s, max_iterations=None if args.evaluations else args.iterations,
                                    max_evaluations=args.evaluations, options={
                    "population": args.population, **options}, problem=f, label=f"{label}|{name}"))
    t0 = time.perf_counter()
    results = cmp.run_all(runs, workers=args.workers)
    budget = f"{args.evaluations} evaluations" if args.evaluations else f"{args.iterations} generations"
    print(f"{len(runs)} runs, population {args.population}, {budget}, "
          f"{time.perf_counter() - t0:.1f} s")
    by = {}
    for r in results:
        by.setdefault(r.label, []).append(r)
    names = list(suite)
    print(f"{'config':12s}" + "".join(f"{n:>24s}" for n in names) + f"{'hits':>7s}")
    for label, _, _ in configs:
        cells, total = [], 0
        for n in names:
            group = by[f"{label}|{n}"]
            gap = np.array([r.fun for r in group]) - suite[n].true_minimum
            hits = int(np.sum(gap <= cmp.HIT_TOLERANCE))
            total += hits
            cells.append(f"{hits:3d} {np.median(gap):9.3g} {np.mean(gap):9.3g} ")
        secs = np.mean([r.seconds for r in results if r.label.startswith(label + "|")])
        print(f"{label:12s}" + "".join(f"{c:>24s}" for c in cells) + f"{total:7d}   {secs * 1e3:.1f} ms/run")
    print("cells: runs within 1e-3 of the true minimum, median and mean gap above it")
    return 0


if __name__ == "__main__":
    sys.exit(main())
