"""``nica-mission download --connect URL -o FILE``: save the vehicle's mission (.plan, .waypoints, .txt)."""

from __future__ import annotations

HELP = "download the vehicle's mission over MAVLink to a .plan or .waypoints file"


def register(sub) -> None:
    from .upload import add_link_arguments

    p = sub.add_parser("download", help=HELP, description=HELP + ". For ArduPilot, item 0 is the vehicle's home "
                       "and becomes the plan's planned home position. Exit 1, writing nothing, when the vehicle "
                       "holds no mission.")
    p.add_argument("-o", "--output", required=True, help="output file; the extension picks the format")
    p.add_argument("--fence", action="store_true",
                   help="also download the geofence and rally points (MAV_MISSION_TYPE_FENCE and _RALLY)")
    add_link_arguments(p)
    p.set_defaults(func=run)


def run(args) -> int:
    import os
    import sys

    from ..errors import FormatError
    from ..formats import _writers
    from ..link import download
    from .upload import Reporter, link_options

    ext = os.path.splitext(args.output)[1].lower()
    if ext not in _writers():  # fail before talking to the vehicle
        raise FormatError(f"-o {args.output}: cannot write a {ext or 'file without extension'} mission file "
                          f"(known: {', '.join(_writers())})")
    folder = os.path.dirname(os.path.abspath(args.output))
    if not os.path.isdir(folder):
        raise FormatError(f"-o {args.output}: folder {folder} does not exist")
    rep = Reporter()
    mission = download(args.connect, link_options(args), backend=args.backend, progress=rep.progress,
                       notify=rep.note, fence_and_rally=args.fence)
    rep.close()
    if not mission.mission_items:
        # PX4 answers MISSION_COUNT 0 (ArduPilot: its home alone); a file without items could not be read back.
        print(f"nica-mission: the vehicle holds no mission ({mission.autopilot}): nothing written to "
              f"{args.output}", file=sys.stderr)
        return 1

    from ..formats import write_mission

    write_mission(args.output, mission)
    extra = ""
    if args.fence:
        extra = (f", geofence of {len(mission.fence.polygons)} polygons and {len(mission.fence.circles)} circles, "
                 f"{len(mission.rally)} rally points")
    print(f"downloaded {len(mission.items)} items ({mission.autopilot}){extra} to {args.output}")
    return 0
