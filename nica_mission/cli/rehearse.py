"""``nica-mission rehearse PLAN --connect URL``: fly a mission on a simulator and report how it went."""

from __future__ import annotations

HELP = ("fly a mission on a simulator (ArduPilot SITL, PX4 SITL with SIH): upload, serve terrain, arm in AUTO, "
        "record and judge the track")


def register(sub) -> None:
    from .upload import add_link_arguments

    p = sub.add_parser("rehearse", help=HELP, description=HELP + ". Exit 0 when the mission completed, no "
                       "en-route segment of the flown track is below the clearance over the conservative terrain "
                       "and the flown time is within 10 %% of the planned one; 1 otherwise; 2 on errors (a "
                       "vehicle that is not a simulator is refused).")
    p.add_argument("plan", metavar="PLAN", help="mission file (.plan, .waypoints) or a mission spec (.toml), "
                                                "planned first")
    p.add_argument("--spec", metavar="TOML", help="the spec the mission file was planned from (its DTM and S_d)")
    p.add_argument("--dtm", help="DTM (GeoTIFF, heights AMSL) to serve and to judge against (default: the spec's)")
    p.add_argument("--clearance", type=float, metavar="M", help="clearance limit S_d (default: the spec's)")
    p.add_argument("--speedup", type=float, metavar="N", help="simulation speed-up (ArduPilot SIM_SPEEDUP; PX4 fixes it at start with "
                   "PX4_SIM_SPEED_FACTOR and it is checked)")
    p.add_argument("-o", "--output", metavar="TRACK", help="write the flown track (.csv or .kml)")
    p.add_argument("--plot", metavar="PNG", help="write the profile figure (planned and flown altitude)")
    p.add_argument("--rate", type=float, default=4.0, metavar="HZ",
                   help="position samples per simulated second (default 4)")
    p.add_argument("--json", action="store_true", help="print the result as one JSON object")
    add_link_arguments(p, backend=False)
    p.set_defaults(func=run)


def _inputs(args):
    """(mission, terrain, clearance_m, name, rates, note) from PLAN, --spec, --dtm and --clearance (a .plan we
    wrote gives its own DTM when neither --dtm nor --spec does; the note says so)."""
    import os

    from ..errors import SpecError
    from ..formats import read_mission
    from ..spec import load_spec
    from ..terrain import open_terrain

    spec = None
    if args.plan.lower().endswith(".toml"):
        from ..mission import build_mission
        from ..planner import plan

        spec = load_spec(args.plan)
        result = plan(spec)
        if not result.feasible:
            raise SpecError(f"{args.plan}: no feasible trajectory found; nothing to rehearse")
        mission, terrain = build_mission(result), result.terrain
    else:
        mission = read_mission(args.plan, autopilot=args.autopilot)
        spec = load_spec(args.spec) if args.spec else None
        terrain = None
    dtm_note = None
    if args.dtm:
        terrain = open_terrain(args.dtm)
    elif terrain is None:
        if spec is not None:
            terrain = open_terrain(spec.mission.dtm)
        else:
            from ._common import recorded_dtm

            found = recorded_dtm(mission, args.plan)   # a .plan we wrote remembers its DTM
            if found is None:
                raise SpecError(f"{args.plan}: give --dtm (or --spec): the mission file records no DTM")
            terrain = open_terrain(found[0])
            dtm_note = found[1]
    clearance = args.clearance if args.clearance is not None else (spec.constraints.clearance_m if spec else None)
    if clearance is None:
        raise SpecError(f"{args.plan}: give --clearance (or --spec): a mission file does not carry S_d")
    name = mission.name or os.path.splitext(os.path.basename(args.plan))[0]
    rates = None
    if spec is not None:   # what the plan assumed, for what no mission item sets (PX4's vertical rates)
        from ..rehearse.planned import Speeds

        v = spec.vehicle
        rates = Speeds(v.cruise_speed_mps, v.climb_rate_mps, v.descent_rate_mps)
    return mission, terrain, clearance, name, rates, dtm_note


def run(args) -> int:
    from ..errors import SpecError
    from ..rehearse import rehearse
    from .upload import Reporter, link_options

    from ..output import check_target

    for flag, value, exts in (("-o", args.output, (".csv", ".kml")), ("--plot", args.plot, (".png",))):
        if value:   # before the flight: a track that cannot be written must not cost a rehearsal
            check_target(value, flag=flag, extensions=exts)
    if args.speedup is not None and not args.speedup > 0:
        raise SpecError("--speedup must be positive")
    mission, terrain, clearance, name, rates, dtm_note = _inputs(args)
    rep = Reporter(quiet=args.json)
    if dtm_note:
        rep.note(dtm_note)
    options = link_options(args)
    from dataclasses import replace

    options = replace(options, no_space_retry_s=30.0)
    r = rehearse(args.connect, mission, terrain, clearance_m=clearance, speedup=args.speedup, options=options,
                 position_rate_hz=args.rate, notify=rep.note, rates=rates)
    if args.output:
        from ..rehearse.track import write_track

        write_track(args.output, r.track, terrain, r.figures, r.start_ms, name)
    if args.plot:
        from ..rehearse.figure import draw_profile

        draw_profile(args.plot, r, terrain, mission, title=name)
    if args.json:
        from ._common import print_json

        print_json(as_dict(r, name, args))
    else:
        print(format_rehearsal(r, name, args))
    return 0 if r.passed else 1


def as_dict(r, name: str, args) -> dict:
    f = r.figures

    def rnd(v, n=1):
        return None if v != v else round(float(v), n)

    return {"mission": name, "system": r.vehicle.system, "autopilot": r.autopilot, "speedup": r.speedup,
            "completed": r.completed, "passed": r.passed, "safe": r.safe, "within_time": r.within_time,
            "flown_time_s": rnd(r.flown_time_s), "planned_time_s": rnd(r.planned_time_s),
            "time_error": rnd(r.time_error, 4), "clearance_limit_m": r.clearance_limit_m,
            "min_flown_clearance_m": rnd(f.min_clearance_m), "segments_below": f.below,
            "stretches_below": [s.describe() for s in f.stretches],
            "ground_speed_median_mps": rnd(f.ground_speed_median_mps, 2),
            "ground_speed_p90_mps": rnd(f.ground_speed_p90_mps, 2), "climb_median_mps": rnd(f.climb_median_mps, 2),
            "descent_median_mps": rnd(f.descent_median_mps, 2),
            "planned_speeds_mps": {"horizontal": r.planned_speeds.horizontal_mps, "climb": r.planned_speeds.climb_mps,
                                   "descent": r.planned_speeds.descent_mps},
            "upload_seconds": round(r.upload.upload.seconds, 3), "upload_verify_seconds": round(r.upload.seconds, 3),
            "terrain": None if r.terrain is None else {
                "done": r.terrain.done, "blocks_sent": r.terrain.blocks_sent, "loaded": r.terrain.loaded,
                "nothing_pending_seconds": rnd(r.terrain.nothing_pending_s, 2)},
            "configured": r.configured, "samples": len(r.track), "wall_seconds": round(r.wall_s, 1),
            "track": args.output, "plot": args.plot}


def format_rehearsal(r, name: str, args) -> str:
    f, p = r.figures, r.planned_speeds
    state = "completed" if r.completed else "NOT completed (no landing at the planned station)"
    lines = [f"rehearsed {name} on system {r.vehicle.system} ({r.autopilot} simulator, speed-up {r.speedup:g}): "
             f"{state}",
             f"  flown time: {r.flown_time_s:,.0f} s vs planned {r.planned_time_s:,.0f} s ({r.time_error:+.1%}, "
             f"limit +/-{r.time_tolerance:.0%}) in {r.wall_s:,.0f} s of wall time",
             f"  speeds held: ground {f.ground_speed_median_mps:.1f} m/s median en route (90th percentile "
             f"{f.ground_speed_p90_mps:.1f}; planned {p.horizontal_mps:g}), climb {f.climb_median_mps:.1f} m/s "
             f"(planned {p.climb_mps:g}), landing descent {f.descent_median_mps:.1f} m/s (planned {p.descent_mps:g})",
             f"  min flown clearance: {f.min_clearance_m:,.1f} m over the conservative terrain en route (S_d "
             f"{r.clearance_limit_m:g} m); {f.below} segments below S_d"]
    for s in f.stretches[:20]:
        lines.append(f"    below S_d: {s.describe()}")
    if len(f.stretches) > 20:
        lines.append(f"    ... and {len(f.stretches) - 20} more stretches")
    if r.terrain is not None:
        lines.append(f"  terrain: {r.terrain.summary()}")
    lines.append(f"  upload: {len(r.upload.items)} items verified, upload and read-back in {r.upload.seconds:.2f} s")
    for flag, path in (("track", args.output), ("profile", args.plot)):
        if path:
            lines.append(f"  {flag}: {path}")
    verdict = "PASS" if r.passed else "FAIL"
    why = []
    if not r.completed:
        why.append("not completed")
    if f.below:
        why.append(f"{f.below} segments below S_d")
    if not r.within_time:
        why.append(f"flown time {r.time_error:+.1%} off the plan")
    lines.append(f"  {verdict}" + (f": {', '.join(why)}" if why else ""))
    return "\n".join(lines)

