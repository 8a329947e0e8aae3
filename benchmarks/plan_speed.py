"""Time `nica-mission plan` end to end for each shipped spec (whole process, median of N runs).

    python benchmarks/plan_speed.py [--runs 5] [SPEC ...]

Prints, per spec: median / min / max wall seconds of the whole process (interpreter start, imports, DTM
reading, optimisation, conversion, writing), the optimizer's own seconds and cost-function evaluations per
second (points of the population evaluated, divided by the optimizer's seconds).
"""

from __future__ import annotations

import argparse
import glob
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("specs", nargs="*")
    ap.add_argument("--runs", type=int, default=5)
    args = ap.parse_args()
    specs = args.specs or sorted(glob.glob(os.path.join(ROOT, "missions", "*.toml")))
    exe = [sys.executable, "-m", "nica_mission"]
    print(f"{'spec':<22} {'median s':>9} {'min s':>7} {'max s':>7} {'optimizer s':>12} {'evals':>8} "
          f"{'evals/s':>10}  feasible")
    with tempfile.TemporaryDirectory() as tmp:
        for spec in specs:
            walls, summaries = [], []
            for _ in range(args.runs):
                t0 = time.perf_counter()
                r = subprocess.run(exe + ["plan", spec, "--json", "-o", os.path.join(tmp, "out.plan")],
                                   capture_output=True, text=True, cwd=tmp)
                walls.append(time.perf_counter() - t0)
                summaries.append(json.loads(r.stdout))
            s = summaries[0]
            opt_s = statistics.median(x["optimizer_seconds"] for x in summaries)
            print(f"{os.path.basename(spec):<22} {statistics.median(walls):9.3f} {min(walls):7.3f} "
                  f"{max(walls):7.3f} {opt_s:12.3f} {s['evaluations']:8d} {s['evaluations'] / opt_s:10,.0f}  "
                  f"{s['feasible']}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
