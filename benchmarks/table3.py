"""Wall time of the whole Table 3 reproduction: 4 functions x 4 algorithms x 20 runs, population 100,
100 iterations (the paper's budget), median of 3 repeats.

    python benchmarks/table3.py                 # serial and --workers 2
    python benchmarks/table3.py --workers 1 --repeats 5

The target is <= 5 s on a 2-core machine. Each repeat is the library call the CLI makes
(``comparison.run_all`` over ``comparison.function_runs``); process start-up of the CLI itself (about 0.3 s)
is not included, the worker pool's start-up is.
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import time

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), ".."))

from nica_mission import comparison as cmp  # noqa: E402
from nica_mission.optimizers.functions import FUNCTIONS  # noqa: E402


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description="Table 3 wall time, median of repeats")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--workers", type=int, action="append", help="worker counts to time (default 1 and 2)")
    args = ap.parse_args(argv)
    runs = cmp.function_runs(list(FUNCTIONS), runs=20, iterations=100, population=100, seed=0)
    reference = None
    for workers in args.workers or [1, 2]:
        times = []
        for _ in range(args.repeats):
            t0 = time.perf_counter()
            results = cmp.run_all(runs, workers=workers)
            times.append(time.perf_counter() - t0)
        if reference is None:
            reference = results
        same = all(a.same_outcome(b) for a, b in zip(reference, results))
        per_alg = {}
        for r in results:
            per_alg[r.algorithm] = per_alg.get(r.algorithm, 0.0) + r.seconds
        split = ", ".join(f"{cmp.DISPLAY[a]} {s:.2f} s" for a, s in per_alg.items())
        print(f"workers {workers}: median {statistics.median(times):.2f} s of {args.repeats} "
              f"({', '.join(f'{t:.2f}' for t in times)}); {len(runs)} runs; optimizer time {split}; "
              f"identical to the first setting: {same}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
