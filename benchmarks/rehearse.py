"""Rehearse every shipped multirotor mission on the real ArduCopter SITL, in the terrain and the AMSL frame.

Per mission and frame: a fresh SITL at the mission's home (tests/sitl.py), then ``nica-mission rehearse``'s
library call: upload and verify, terrain served until nothing is pending, the flight in AUTO to the landing.
Prints the table of the issue's closing note: upload/verify seconds, terrain blocks and seconds to "nothing
pending", flown vs planned time, minimum flown clearance over the conservative terrain (S_d), and the verdict.

    PYTHONPATH=$PWD python benchmarks/rehearse.py [--speedup 20] [--frames terrain amsl] [--json]

Long: the simulated flights add up to about 2.4 hours (about 7-15 minutes of wall time at speed-up 20,
depending on the machine's load). Figures and tracks go to --out (default: a temporary folder).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
import time

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, ROOT)
sys.path.insert(0, os.path.join(ROOT, "tests"))


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--speedup", type=float, default=20.0)
    ap.add_argument("--frames", nargs="+", default=["terrain", "amsl"])
    ap.add_argument("--missions", nargs="+", help="spec names (default: every shipped multirotor spec)")
    ap.add_argument("--out", help="folder for tracks and figures")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()

    import sitl
    from conftest import shipped_specs
    from nica_mission.mission import build_mission
    from nica_mission.planner import plan
    from nica_mission.rehearse import rehearse
    from nica_mission.rehearse.figure import draw_profile
    from nica_mission.rehearse.track import write_track
    from nica_mission.spec import load_spec

    if sitl.arducopter_binary() is None:
        print(sitl.MISSING, file=sys.stderr)
        return 2
    out = args.out or tempfile.mkdtemp(prefix="nica-rehearse-")
    os.makedirs(out, exist_ok=True)
    rows = []
    for path in shipped_specs():
        spec = load_spec(path)
        if args.missions and spec.mission.name not in args.missions:
            continue
        if spec.vehicle.type != "multirotor":
            # ArduCopter cannot fly a fixed wing's mission: upload, verify and terrain only
            for frame in args.frames:
                rows.append(_transfer_only(spec.replace("output", frame=frame, autopilot="ardupilot"), args))
                print(json.dumps(rows[-1]), file=sys.stderr, flush=True)
            continue
        for frame in args.frames:
            s = spec.replace("output", frame=frame, autopilot="ardupilot")
            result = plan(s)
            mission = build_mission(result)
            t0 = time.monotonic()
            vehicle = sitl.start_arducopter(mission.home, speedup=args.speedup)
            try:
                r = rehearse(vehicle.url, mission, result.terrain, clearance_m=s.constraints.clearance_m)
            finally:
                vehicle.stop()
            stem = os.path.join(out, f"{spec.mission.name}_{frame}")
            write_track(stem + ".csv", r.track, result.terrain, r.figures, r.start_ms, spec.mission.name)
            draw_profile(stem + ".png", r, result.terrain, mission, title=f"{spec.mission.name} ({frame})")
            f = r.figures
            rows.append({"mission": spec.mission.name, "frame": frame, "items": len(r.upload.items),
                         "upload_s": round(r.upload.upload.seconds, 2), "upload_verify_s": round(r.upload.seconds, 2),
                         "terrain_blocks": r.terrain.blocks_sent, "terrain_loaded": r.terrain.loaded,
                         "nothing_pending_s": round(r.terrain.nothing_pending_s, 1),
                         "planned_s": round(r.planned_time_s), "flown_s": round(r.flown_time_s),
                         "time_error": round(r.time_error, 4), "min_clearance_m": round(f.min_clearance_m, 1),
                         "clearance_limit_m": s.constraints.clearance_m, "below": f.below,
                         "ground_speed_median_mps": round(f.ground_speed_median_mps, 2),
                         "planned_speed_mps": r.planned_speeds.horizontal_mps,
                         "climb_median_mps": round(f.climb_median_mps, 2),
                         "descent_median_mps": round(f.descent_median_mps, 2),
                         "completed": r.completed, "passed": r.passed, "wall_s": round(time.monotonic() - t0),
                         "configured": r.configured,
                         "figure": stem + ".png"})
            print(json.dumps(rows[-1]), file=sys.stderr, flush=True)
    if args.json:
        print(json.dumps(rows, indent=1))
        return 0
    head = ("| mission | frame | items | upload+verify s | terrain blocks (loaded) | s to nothing pending | "
            "flown / planned s | error | min flown clearance (S_d) | below S_d | ground speed (plan) | verdict |")
    print(head)
    print("|" + "|".join("---" for _ in range(12)) + "|")
    for r in rows:
        if r.get("flown_s") is None:
            print(f"| {r['mission']} | {r['frame']} | {r['items']} | {r['upload_verify_s']:.2f} | "
                  f"{r['terrain_blocks']} ({r['terrain_loaded']}) | {r['nothing_pending_s']:.1f} | not flown "
                  f"(fixed wing) | | | | | |")
            continue
        print(f"| {r['mission']} | {r['frame']} | {r['items']} | {r['upload_verify_s']:.2f} | {r['terrain_blocks']} "
              f"({r['terrain_loaded']}) | {r['nothing_pending_s']:.1f} | {r['flown_s']:,} / {r['planned_s']:,} | "
              f"{r['time_error']:+.1%} | {r['min_clearance_m']:,.1f} m ({r['clearance_limit_m']:g}) | {r['below']} | "
              f"{r['ground_speed_median_mps']:.1f} ({r['planned_speed_mps']:g}) m/s | "
              f"{'PASS' if r['passed'] else 'FAIL'}{'' if r['completed'] else ' (not completed)'} |")
    print(f"\ntracks and profile figures: {out}")
    return 0


def _transfer_only(spec, args) -> dict:
    import sitl
    from nica_mission.link import LinkOptions, PymavlinkSession, upload
    from nica_mission.link.terrain_server import serve_terrain
    from nica_mission.mission import build_mission
    from nica_mission.planner import plan

    result = plan(spec)
    mission = build_mission(result)
    vehicle = sitl.start_arducopter(mission.home, speedup=args.speedup)
    try:
        options = LinkOptions(no_space_retry_s=30.0)
        with PymavlinkSession(vehicle.url, options) as session:
            up = upload(None, mission, options, session=session)
            t = serve_terrain(session.link, result.terrain, timeout_s=120.0, vehicle=session.vehicle,
                              request_rate_hz=50.0, fill_outside=True)
    finally:
        vehicle.stop()
    return {"mission": spec.mission.name, "frame": spec.output.frame, "items": len(up.items),
            "upload_s": round(up.upload.seconds, 2), "upload_verify_s": round(up.seconds, 2), "verified": up.verified,
            "terrain_blocks": t.blocks_sent, "terrain_loaded": t.loaded,
            "nothing_pending_s": round(t.nothing_pending_s, 1) if t.done else float("nan"), "flown_s": None}


if __name__ == "__main__":
    sys.exit(main())
