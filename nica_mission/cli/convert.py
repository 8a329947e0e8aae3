"""``nica-mission convert A B``: convert a mission file between formats (.plan, .waypoints/.txt, ...)."""

from __future__ import annotations

HELP = ("convert a mission file between formats, chosen by extension: reads .plan, .waypoints, .txt; writes "
        "those and .kml (Google Earth), .geojson (QGIS)")


def register(sub) -> None:
    p = sub.add_parser("convert", help=HELP, description=HELP + ". A QGC WPL file records no autopilot: "
                       "its line 0 is read as ArduPilot's home item unless --autopilot px4 is given.")
    p.add_argument("source", help="input mission file (.plan, .waypoints, .txt)")
    p.add_argument("target", help="output file (.plan, .waypoints, .txt, .kml, .geojson; written atomically)")
    p.add_argument("--autopilot", choices=["ardupilot", "px4"],
                   help="autopilot of an input that does not record it (QGC WPL); default ardupilot")
    p.add_argument("--vehicle", choices=["multirotor", "fixed_wing", "vtol"],
                   help="vehicle of a file that does not record it (QGC WPL); default multirotor (a .plan's "
                        "vehicleType wins)")
    p.set_defaults(func=run)


def run(args) -> int:
    import math
    import os

    from ..errors import FormatError
    from ..formats import read_mission, write_mission

    if os.path.abspath(args.source) == os.path.abspath(args.target):
        raise FormatError(f"{args.target}: the output would overwrite the input")
    from ..formats import check_mission_target

    check_mission_target(args.target, flag=None)
    mission = read_mission(args.source, autopilot=args.autopilot, vehicle=args.vehicle)
    try:
        write_mission(args.target, mission)   # the one writer: one line and nothing written on failure
    except ValueError as exc:  # a value the target format cannot hold (e.g. Inf)
        if isinstance(exc, FormatError):
            raise
        raise FormatError(f"{args.target}: {exc}") from None
    extra = []
    if not mission.fence.empty:
        extra.append(f"fence: {len(mission.fence.polygons)} polygons, {len(mission.fence.circles)} circles")
    if mission.rally:
        extra.append(f"{len(mission.rally)} rally points")
    line = f"{args.source} -> {args.target}: {len(mission.mission_items)} items ({mission.autopilot}), " \
           f"{mission.vehicle_type}"
    print(line + (f"; {', '.join(extra)}" if extra else ""))
    from ..formats.wpl import companion_paths

    if os.path.splitext(args.target)[1].lower() in (".waypoints", ".txt") and mission.items:
        for path in companion_paths(args.target):
            if os.path.exists(path):
                print(f"  beside it: {path}")
        nans = sum(math.isnan(v) for it in mission.items for v in (*it.params, it.z))
        if nans and mission.autopilot == "ardupilot":
            print(f"  note: {nans} NaN parameters written as 0 (Mission Planner rejects NaN; ArduPilot stores an "
                  "unused NaN as 0)")
    return 0
