"""Wall time of ``nica-mission validate`` on the default mission: the whole process, median of 5 runs.

    python benchmarks/validate_speed.py [--runs 5] [--json]

Plans the default mission once (not timed), writes it as a .plan in a temporary folder, then runs
``nica-mission validate PLAN --spec missions/north_tehran.toml`` as a fresh process ``--runs`` times: start-up,
imports, reading the DTM and the plan, the checks and the report all count. Target: median < 0.5 s wall. The
CPU time and the load average are printed too: on a shared machine the wall time follows the load. Then the
checks alone: ``validate()`` on the plan read back, in this process, ``--calls`` times (median CPU time: what
the flight model's proof costs, without start-up and imports, and far less sensitive to the load).
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import statistics
import subprocess
import sys
import tempfile
import time

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
SPEC = os.path.join(REPO, "missions", "north_tehran.toml")
TARGET_S = 0.5


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=5)
    ap.add_argument("--calls", type=int, default=15, help="in-process validate() calls timed (CPU)")
    ap.add_argument("--json", action="store_true", help="print the figures as one JSON object")
    args = ap.parse_args(argv)

    sys.path.insert(0, REPO)
    from nica_mission.formats import write_mission
    from nica_mission.flight import Limits, validate
    from nica_mission.formats import read_mission
    from nica_mission.mission import build_mission
    from nica_mission.planner import plan
    from nica_mission.spec import load_spec

    with tempfile.TemporaryDirectory() as tmp:
        path = os.path.join(tmp, "north_tehran.plan")
        spec = load_spec(SPEC)
        planned = plan(spec)
        write_mission(path, build_mission(planned))
        cmd = [sys.executable, "-m", "nica_mission", "validate", path, "--spec", SPEC]
        subprocess.run(cmd, check=True, capture_output=True, cwd=REPO)   # warm the file cache
        times, cpu = [], []
        for _ in range(args.runs):
            r0 = resource.getrusage(resource.RUSAGE_CHILDREN)
            t0 = time.perf_counter()
            done = subprocess.run(cmd, capture_output=True, text=True, cwd=REPO)
            times.append(time.perf_counter() - t0)
            r1 = resource.getrusage(resource.RUSAGE_CHILDREN)
            cpu.append((r1.ru_utime - r0.ru_utime) + (r1.ru_stime - r0.ru_stime))
            if done.returncode != 0:
                print(done.stdout + done.stderr, file=sys.stderr)
                return 1
        mission, limits = read_mission(path), Limits.from_spec(spec)
        validate(mission, planned.terrain, limits)
        calls = []
        for _ in range(args.calls):
            c0 = time.process_time()
            validate(mission, planned.terrain, limits)
            calls.append(time.process_time() - c0)
    median = statistics.median(times)
    load = os.getloadavg()[0]
    # CPU time (user + system) barely depends on what else runs; wall time does: report the load with it.
    result = {"command": "nica-mission validate north_tehran.plan --spec missions/north_tehran.toml",
              "runs": args.runs, "median_s": round(median, 3), "min_s": round(min(times), 3),
              "max_s": round(max(times), 3), "cpu_median_s": round(statistics.median(cpu), 3),
              "load_average_1min": round(load, 2), "cpus": os.cpu_count(), "target_s": TARGET_S,
              "ok": median < TARGET_S, "validate_call_cpu_median_s": round(statistics.median(calls), 4),
              "validate_calls": args.calls}
    if args.json:
        print(json.dumps(result))
    else:
        print(f"validate, whole process: median {median:.3f} s wall of {args.runs} (min {min(times):.3f}, "
              f"max {max(times):.3f}), {result['cpu_median_s']:.3f} s CPU; load average {load:.2f} on "
              f"{os.cpu_count()} CPUs; target < {TARGET_S} s wall: {'met' if result['ok'] else 'NOT met'}")
        print(f"validate() alone, in process (the plan read back, the planner's terrain): median "
              f"{1000 * result['validate_call_cpu_median_s']:.1f} ms CPU of {args.calls} calls")
    return 0 if result["ok"] else 1


if __name__ == "__main__":
    sys.exit(main())
