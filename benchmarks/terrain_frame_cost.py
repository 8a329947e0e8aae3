"""What the terrain-frame proof over the conservative terrain costs in mission time, per shipped spec.

Plans every spec whose autopilot takes the terrain frame (white_mountains as an ArduPilot mission) in the
terrain frame, seeds 0..N-1, with this tree and with a baseline revision of the project (default: the one
before the flight model, whose terrain-frame proof only kept the waypoints' AGL >= S_d), and judges both
missions with *this* tree's flight model: flight time (median over the seeds) and the minimum clearance over
the conservative terrain along the flown path (the worst seed, and how many missions fall below S_d).

    python benchmarks/terrain_frame_cost.py [--seeds 5] [--baseline-rev 3856124]
"""

from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import tempfile

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, REPO)

from nica_mission.flight import Limits, validate  # noqa: E402
from nica_mission.formats import read_mission  # noqa: E402
from nica_mission.planner import load_terrain_for  # noqa: E402
from nica_mission.spec import load_spec  # noqa: E402

SPECS = [("north_tehran.toml", []), ("damavand.toml", []),
         ("white_mountains.toml", ["--autopilot", "ardupilot"]), ("n44w072.toml", [])]


def plan(pythonpath: str, spec: str, seed: int, extra: list[str], out: str) -> bool:
    env = dict(os.environ, PYTHONPATH=pythonpath)
    r = subprocess.run([sys.executable, "-m", "nica_mission", "plan", spec, "--seed", str(seed), "--frame",
                        "terrain", "-o", out, *extra], env=env, cwd=os.path.dirname(out), capture_output=True,
                       text=True)   # not from the repository: its own nica_mission would shadow PYTHONPATH
    return r.returncode == 0 and os.path.exists(out)


def judge(path: str, spec) -> tuple[float, float]:
    mission = read_mission(path)
    terrain = load_terrain_for(spec)
    report = validate(mission, terrain, Limits.from_spec(spec, clearance_m=0.0))
    return report.flight_time_s, report.min_clearance_m


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=5)
    ap.add_argument("--baseline-rev", default="3856124")
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        base = os.path.join(tmp, "baseline")
        os.makedirs(base)
        archive = subprocess.run(["git", "-C", REPO, "archive", args.baseline_rev, "nica_mission"],
                                 capture_output=True, check=True).stdout
        subprocess.run(["tar", "-x", "-C", base], input=archive, check=True)
        print(f"terrain frame, seeds 0-{args.seeds - 1}; both missions judged by this tree's flight model "
              f"(baseline: {args.baseline_rev}); medians")
        print(f"{'spec':<22}{'S_d':>6}{'baseline time':>15}{'time now':>11}{'added':>9}"
              f"{'baseline worst clr':>20}{'worst clr now':>15}{'below S_d':>11}{'emitted':>10}")
        for name, extra in SPECS:
            path = os.path.join(REPO, "missions", name)
            spec = load_spec(path)
            rows = {"base": [], "now": []}
            counts = {"base": 0, "now": 0}
            for seed in range(args.seeds):
                for key, pp in (("base", base), ("now", REPO)):
                    out = os.path.join(tmp, f"{key}-{name}-{seed}.plan")
                    if plan(pp, path, seed, extra, out):
                        counts[key] += 1
                        rows[key].append(judge(out, spec))
            if not rows["base"] or not rows["now"]:
                print(f"{name:<22}{spec.constraints.clearance_m:>6g}  emitted: baseline {counts['base']}, "
                      f"now {counts['now']} of {args.seeds} (the plan gate refuses the others)")
                continue
            tb = statistics.median(r[0] for r in rows["base"])
            tn = statistics.median(r[0] for r in rows["now"])
            cb = min(r[1] for r in rows["base"])
            cn = min(r[1] for r in rows["now"])
            sd = spec.constraints.clearance_m
            below = f"{sum(r[1] < sd for r in rows['base'])}/{sum(r[1] < sd for r in rows['now'])}"
            print(f"{name:<22}{sd:>6g}{tb:>13.0f} s{tn:>9.0f} s{100 * (tn / tb - 1):>+8.1f}%"
                  f"{cb:>18.1f} m{cn:>13.1f} m{below:>11}{counts['base']:>6}/{counts['now']}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
