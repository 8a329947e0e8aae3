"""Rehearse the shipped PX4 mission on the real PX4 1.15 SITL (SIH): start PX4 at the mission's home (its
launch, SIH_LOC_H0 = the launch's terrain height), then run what a user runs,
``nica-mission rehearse missions/white_mountains.toml --connect udp:127.0.0.1:14550 --json``: plan, upload and
verify, configure the simulated vehicle, fly AUTO.MISSION, judge the track against the conservative terrain
and the flown time against the plan's. Prints the command's JSON and exits with its code.

    PYTHONPATH=$PWD /work/venv/bin/python benchmarks/rehearse_px4.py [SPEC] [--speedup 10] [-o track.csv]

Needs the PX4 SITL (NICA_PX4_SITL or ../shared/sitl/px4); one PX4 at a time. About 2.5 minutes of wall time
at speed-up 10 for the shipped mission's 19 simulated minutes.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, REPO)
sys.path.insert(0, os.path.join(REPO, "tests"))


def main(argv=None) -> int:
    import px4_sitl
    from nica_mission.mission import build_mission
    from nica_mission.planner import plan
    from nica_mission.spec import load_spec

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("spec", nargs="?", default=os.path.join(REPO, "missions", "white_mountains.toml"))
    ap.add_argument("--speedup", type=float, default=10.0, help="PX4_SIM_SPEED_FACTOR (above 10 PX4's "
                    "mission-protocol timeouts, on its clock, can drop an upload)")
    ap.add_argument("-o", "--output", help="flown track (.csv or .kml)")
    args = ap.parse_args(argv)
    if px4_sitl.px4_root() is None:
        print(px4_sitl.MISSING, file=sys.stderr)
        return 2
    home = build_mission(plan(load_spec(args.spec))).home
    sitl = px4_sitl.start_px4(home, speedup=args.speedup)
    try:
        cmd = [sys.executable, "-m", "nica_mission", "rehearse", args.spec, "--connect", sitl.url, "--json",
               "--heartbeat-timeout", "20", "--speedup", f"{args.speedup:g}"]
        if args.output:
            cmd += ["-o", args.output]
        r = subprocess.run(cmd, env={**os.environ, "PYTHONPATH": REPO}, timeout=1800)
        return r.returncode
    finally:
        sitl.stop()


if __name__ == "__main__":
    sys.exit(main())
