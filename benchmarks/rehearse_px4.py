"""Rehearse the shipped PX4 mission on the real PX4 1.15 SITL (SIH): plan it, start PX4 at its home, upload and
verify, fly it in AUTO.MISSION and judge the flown track: samples below S_d over the conservative terrain and
the flown time against the plan's.

    PYTHONPATH=$PWD /work/venv/bin/python benchmarks/rehearse_px4.py [SPEC] [--speedup 10] [--json out.json]

Needs the PX4 SITL (NICA_PX4_SITL or ../shared/sitl/px4); one PX4 at a time.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, os.path.join(REPO, "tests"))


def main(argv=None) -> int:
    import px4_sitl
    from nica_mission.link import LinkOptions, PymavlinkSession, upload
    from nica_mission.mission import MAV_CMD_NAV_LAND, MAV_CMD_NAV_TAKEOFF, build_mission, summarize
    from nica_mission.planner import plan
    from nica_mission.rehearse_px4 import Px4Vehicle, check_home, configure, fly, rehearsal, sih_home
    from nica_mission.spec import load_spec

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("spec", nargs="?", default=os.path.join(REPO, "missions", "white_mountains.toml"))
    ap.add_argument("--speedup", type=float, default=10.0)
    ap.add_argument("--json", help="write the figures here too")
    ap.add_argument("--track", help="save the flown track (.npz)")
    args = ap.parse_args(argv)

    spec = load_spec(args.spec)
    result = plan(spec)
    mission = build_mission(result)
    planned_s = summarize(mission, spec)["flight_time_s"]
    if px4_sitl.px4_root() is None:
        print(px4_sitl.MISSING, file=sys.stderr)
        return 2
    t0 = time.monotonic()
    sitl = px4_sitl.start_px4(mission.home, speedup=args.speedup)
    try:
        options = LinkOptions(heartbeat_timeout_s=20.0)
        with PymavlinkSession(sitl.url, options) as session:
            rep = upload(sitl.url, mission, options, session=session, clear=True)
            if not rep.verified:
                print("read-back differs:", *rep.differences, sep="\n  ", file=sys.stderr)
                return 1
            v = Px4Vehicle(session.link, session.vehicle.system, session.vehicle.component)
            check_home(sih_home(v), mission.home)
            notes = configure(v, cruise_speed_mps=spec.vehicle.cruise_speed_mps,
                              climb_rate_mps=spec.vehicle.climb_rate_mps,
                              descent_rate_mps=spec.vehicle.descent_rate_mps)
            commands = [it.command for it in rep.items]
            takeoff_seq, land_seq = commands.index(MAV_CMD_NAV_TAKEOFF), commands.index(MAV_CMD_NAV_LAND)
            track = fly(v, land_seq=land_seq, timeout_s=3.0 * planned_s / args.speedup + 120.0)
    finally:
        sitl.stop()
    landing_ground = float(result.terrain.height_at_latlon(*spec.mission.landing))
    r = rehearsal(track, result.terrain, clearance_m=spec.constraints.clearance_m, planned_s=planned_s,
                  takeoff_seq=takeoff_seq, land_seq=land_seq, landing_ground_m=landing_ground)
    out = {"mission": spec.mission.name, "speedup": args.speedup, "items": len(rep.items), "verified": rep.verified,
           "completed": r.completed, "samples": r.samples, "samples_below_clearance": r.samples_below,
           "min_clearance_m": round(r.min_clearance_m, 1), "clearance_m": r.clearance_m,
           "flown_s": None if r.flown_s is None else round(r.flown_s, 1), "planned_s": planned_s,
           "time_error_pct": None if r.time_error is None else round(100 * r.time_error, 1),
           "flown_to_sih_ground_s": None if r.flown_to_sih_ground_s is None else round(r.flown_to_sih_ground_s, 1),
           "configured": notes + track.notes, "wall_s": round(time.monotonic() - t0, 1)}
    print(json.dumps(out, indent=2))
    if args.track:
        import numpy as np

        np.savez(args.track, t_s=track.t_s, lat=track.lat_deg, lon=track.lon_deg, alt=track.alt_amsl_m, seq=track.seq)
    if args.json:
        with open(args.json, "w") as f:
            json.dump(out, f, indent=2)
    ok = r.completed and r.samples_below == 0 and r.time_error is not None and abs(r.time_error) <= 0.10
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
