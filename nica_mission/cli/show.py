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


def run(args) -> int:
    from ..errors import SpecError
    from ..formats import read_mission
    from ..validate import validate
    from .validate import setup

    out = args.output or os.path.splitext(args.file)[0] + ".png"
    if os.path.splitext(out)[1].lower() not in (".png", ".svg", ".pdf"):
        raise SpecError(f"-o {out}: the image type must be .png, .svg or .pdf")
    folder = os.path.dirname(os.path.abspath(out))
    if not os.path.isdir(folder):
        raise SpecError(f"-o {out}: folder {folder} does not exist")
    limits, terrains = setup(args, "show")
    mission = read_mission(args.file, autopilot=args.autopilot)
    terrain = terrains.for_mission(mission)
    report = validate(mission, terrain, limits)

    from ..plots import save_mission_figure  # matplotlib only now: the other commands start fast

    save_mission_figure(out, mission, terrain, report, three_d=not args.no_3d)
    status = "OK" if report.ok else f"{len(report.violations)} violation(s)"
    print(f"{args.file}: {status}; figure written to {out}")
    return 0 if report.ok else 1
