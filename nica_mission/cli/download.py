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
    p.add_argument("--home", type=_home, metavar="LAT,LON,ALT",
                   help="the vehicle's home (degrees, metres AMSL) for a vehicle that sends no HOME_POSITION "
                   "(e.g. MAV_AUTOPILOT_GENERIC); without it such a download is refused, as a file needs a home")
    add_link_arguments(p)
    p.set_defaults(func=run)


def _home(text: str):
    """``LAT,LON,ALT`` as three finite numbers, the latitude and longitude on the globe."""
    import argparse
    import math

    parts = text.split(",")
    try:
        lat, lon, alt = (float(v) for v in parts)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r}: expected LAT,LON,ALT (degrees, metres AMSL)") from None
    if not all(math.isfinite(v) for v in (lat, lon, alt)) or abs(lat) > 90 or abs(lon) > 180 or abs(alt) > 1e5:
        raise argparse.ArgumentTypeError(f"{text!r}: latitude within +-90, longitude within +-180, altitude "
                                         "within +-100 km, all finite")
    return lat, lon, alt


def unreadable(mission, ext: str) -> str | None:
    """Why ``mission`` would not read back as itself from a file of ``ext`` (None: it does).

    A vehicle can hold what no file should: an altitude of Inf, a latitude of 214.7 degrees (the largest int32),
    frame 99, a positioned item with no altitude. The downloaded items go through the same checks an upload's
    do (:func:`~nica_mission.link.wire_refusal`), then are written to text and read back with the readers
    ``convert`` and ``validate`` use (a .plan always, the WPL reader too for .waypoints): a refusal there, or
    an item that reads back different, is the reason.
    """
    from ..errors import NicaError
    from ..formats import plan, wpl
    from ..link import compare_items, wire_refusal

    why = wire_refusal(mission.items, "the vehicle's mission")
    if why is not None:
        return why
    checks = [("plan", plan.dumps_plan, lambda text: plan.loads_plan(text, where="the .plan"))]
    if ext in (".waypoints", ".txt"):
        checks.append(("waypoints", wpl.dumps_wpl,
                       lambda text: wpl.loads_wpl(text, where="the WPL file", autopilot=mission.autopilot)))
    for label, dumps, loads in checks:
        try:
            back = loads(dumps(mission))
        except (NicaError, ValueError, OverflowError) as exc:
            return str(exc)
        differences = compare_items(mission.items, back.items, "generic")
        if differences:
            return f"the {label} file would read back different ({differences[0]})"
    return None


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
                       notify=rep.note, fence_and_rally=args.fence, home=args.home)
    rep.close()
    if mission.mission_items and mission.metadata.get("home_from") is None:
        # a .plan's plannedHomePosition and a WPL's line 0 need one; 0 m AMSL would shift every relative altitude
        print(f"nica-mission: the vehicle ({mission.autopilot}) sent no HOME_POSITION, and a mission file needs "
              f"its home: give --home LAT,LON,ALT; nothing written to {args.output}", file=sys.stderr)
        return 1
    if not mission.mission_items:
        # PX4 answers MISSION_COUNT 0 (ArduPilot: its home alone); a file without items could not be read back.
        print(f"nica-mission: the vehicle holds no mission ({mission.autopilot}): nothing written to "
              f"{args.output}", file=sys.stderr)
        return 1

    why = unreadable(mission, ext)
    if why is not None:
        print(f"nica-mission: the vehicle's mission cannot be saved as a file our readers take back: {why}; "
              f"nothing written to {args.output}", file=sys.stderr)
        return 1

    from ..formats import write_mission

    write_mission(args.output, mission)
    extra = ""
    if args.fence:
        extra = (f", geofence of {len(mission.fence.polygons)} polygons and {len(mission.fence.circles)} circles, "
                 f"{len(mission.rally)} rally points")
    # what the file holds: ArduPilot's item 0 is its home; a WPL file of another autopilot adds home as line 0
    source = {"item 0": "item 0 is the vehicle's home", "HOME_POSITION": "home from its HOME_POSITION",
              "given": "home from --home"}[mission.metadata["home_from"]]
    line0 = ", written as line 0 of the file" if ext in (".waypoints", ".txt") and not mission.has_home_item else ""
    home = f" ({source}{line0})"
    print(f"downloaded {len(mission.items)} items ({mission.autopilot}){home}{extra} to {args.output}")
    return 0
