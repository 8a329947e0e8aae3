"""``nica-mission show FILE --dtm DTM -o fig.png``: draw a mission over its DTM (map, profile, 3-D view).

The mission is validated first (same flags as ``validate``), so the picture marks every violation and the
clearance band; the exit code is validate's (0 safe, 1 violations, 2 bad input) and the figure is written
either way: a picture of a bad mission is what a reviewer needs.
"""

from __future__ import annotations

import os

HELP = "draw a mission over its DTM: hillshaded map, altitude profile, 3-D view (PNG, SVG or PDF)"


def register(sub) -> None:
    from .validate import add_limit_arguments

    p = sub.add_parser("show", help=HELP, description=HELP + ". Violations found by validate are marked.")
    p.add_argument("file", metavar="FILE", help="mission file (.plan, .waypoints, .txt)")
    p.add_argument("-o", "--output", help="image file (.png, .svg, .pdf); default FILE with .png")
    p.add_argument("--no-3d", action="store_true", dest="no_3d", help="leave out the 3-D view")
    add_limit_arguments(p)
    p.set_defaults(func=run)


IMAGE_TYPES = (".png", ".svg", ".pdf")


def image_path(text: str) -> str:
    """argparse type of an image to write: a known extension, in a folder that exists."""
    import argparse

    if os.path.splitext(text)[1].lower() not in IMAGE_TYPES:
        raise argparse.ArgumentTypeError(f"{text}: the image type must be one of {', '.join(IMAGE_TYPES)}")
    folder = os.path.dirname(os.path.abspath(text))
    if not os.path.isdir(folder):
        raise argparse.ArgumentTypeError(f"{text}: folder {folder} does not exist")
    return text


def plot_plan(path: str, result, mission) -> None:
    """``plan --plot``: the mission as validate sees it under the spec's limits, plus the convergence."""
    from ..plots import save_mission_figure
    from ..flight import Limits, validate

    report = validate(mission, result.terrain, Limits.from_spec(result.spec))
    opt = result.optimize
    save_mission_figure(path, mission, result.terrain, report, history=(opt["history_best"], opt["history_mean"]),
                        algorithm=result.spec.planner.algorithm)


def run(args) -> int:
    from ..errors import SpecError
    from ..formats import read_mission
    from ..flight import validate
    from .validate import setup

    import argparse

    out = args.output or os.path.splitext(args.file)[0] + ".png"
    try:
        image_path(out)
    except argparse.ArgumentTypeError as exc:
        raise SpecError(f"-o {exc}") from None
    limits, terrains = setup(args, "show")
    mission = read_mission(args.file, autopilot=args.autopilot, vehicle=args.vehicle)
    terrain = terrains.for_mission(mission)
    report = validate(mission, terrain, limits)

    from ..plots import save_mission_figure  # matplotlib only now: the other commands start fast

    save_mission_figure(out, mission, terrain, report, three_d=not args.no_3d)
    status = "OK" if report.ok else f"{len(report.violations)} violation(s)"
    print(f"{args.file}: {status}; figure written to {out}")
    return 0 if report.ok else 1
