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
    p.set_defaults(func=run)


def run(args) -> int:
    import os

    from ..errors import FormatError
    from ..formats import read_mission, write_mission

    if os.path.abspath(args.source) == os.path.abspath(args.target):
        raise FormatError(f"{args.target}: the output would overwrite the input")
    mission = read_mission(args.source, autopilot=args.autopilot)
    out_dir = os.path.dirname(os.path.abspath(args.target))
    if not os.path.isdir(out_dir):
        raise FormatError(f"{args.target}: folder {out_dir} does not exist")
    try:
        write_mission(args.target, mission)
    except FormatError:
        raise
    except ValueError as exc:  # a value the target format cannot hold (e.g. Inf)
        raise FormatError(f"{args.target}: {exc}") from None
    except OSError as exc:
        raise FormatError(f"{args.target}: cannot write: {exc.strerror or exc}") from None
    print(f"{args.source} -> {args.target}: {len(mission.mission_items)} items ({mission.autopilot})")
    return 0
