"""``nica-mission show FILE --dtm DTM -o fig.png``: draw a mission over its DTM (map, profile, clearance).

The mission is validated first (same flags as ``validate``), so the picture marks every violation and the
clearance band; the exit code is validate's (0 safe, 1 violations, 2 bad input) and the figure is written
either way: a picture of a bad mission is what a reviewer needs.
"""

from __future__ import annotations

import os
import sys

HELP = ("draw a mission over its DTM: hillshaded map, altitude profile, clearance along the path, findings "
        "(PNG, SVG or PDF)")


def register(sub) -> None:
    from .validate import add_limit_arguments

    p = sub.add_parser("show", help=HELP, description=HELP + ". Violations found by validate are marked and "
                       "listed as validate prints them.")
    p.add_argument("file", metavar="FILE", help="mission file (.plan, .waypoints, .txt)")
    p.add_argument("-o", "--output", help="image file (.png, .svg, .pdf); default FILE with .png")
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


def check_image(path: str, flag: str) -> None:
    """Before the work: an image of a known type (:data:`IMAGE_TYPES`) that can be written there
    (:func:`nica_mission.output.check_target`)."""
    from ..errors import SpecError
    from ..output import check_target

    if os.path.splitext(path)[1].lower() not in IMAGE_TYPES:
        raise SpecError(f"{flag} {path}: the image type must be one of {', '.join(IMAGE_TYPES)}")
    check_target(path, flag=flag)


def plot_plan(path: str, planned) -> None:
    """``plan --plot``: the figure a planned mission needs.

    A mission (written, or refused by the validate gate): the mission as validate sees it under the spec's
    limits, plus the convergence. No mission (no feasible curve, or a curve the conversion could not make
    safe): the planner's best curve with its binding constraints, plus the convergence."""
    from ..flight import Limits, validate
    from ..plots import curve_figure, save_figure, save_mission_figure

    result = planned.plan
    opt = result.optimize
    mission = planned.mission
    if mission is None and result.feasible:
        from ..errors import MissionError
        from ..mission import build_mission

        try:  # refused by the validate gate: the same conversion again gives the mission it refused
            mission = build_mission(result)
        except MissionError:
            mission = None
    if mission is not None:
        report = validate(mission, result.terrain, Limits.from_spec(result.spec))
        save_mission_figure(path, mission, result.terrain, report, history=(opt["history_best"], opt["history_mean"],
                                                                        opt["history_maxcv"]),
                            algorithm=result.spec.planner.algorithm, planned_time_s=result.time_s,
                            agl_weight_s_per_m=result.spec.planner.agl_weight_s_per_m)
        return
    from ..infeasible import binding_constraints

    save_figure(curve_figure(result, binding_constraints(result.problem, opt.x),
                             algorithm=result.spec.planner.algorithm), path)


def run(args) -> int:
    from ..formats import read_mission
    from ..flight import validate
    from .validate import setup

    out = args.output or os.path.splitext(args.file)[0] + ".png"
    check_image(out, "-o")   # before the DTM is read and the mission flown
    if sys.stderr.isatty():   # reading, the DTM window and the check take seconds before the drawing does
        print(f"reading and validating {args.file} ...", file=sys.stderr, flush=True)
    limits, terrains = setup(args, "show")
    mission = read_mission(args.file, autopilot=args.autopilot, vehicle=args.vehicle)
    terrain, dtm_note = terrains.for_file(mission, args.file)
    report = validate(mission, terrain, limits)
    if sys.stderr.isatty():
        print(f"drawing {out} ...", file=sys.stderr, flush=True)

    from ..plots import save_mission_figure  # matplotlib only now: the other commands start fast

    save_mission_figure(out, mission, terrain, report)
    status = "OK" if report.ok else f"{len(report.violations)} violation(s)"
    print(f"{args.file}: {status}; figure written to {out}")
    if dtm_note:
        print(f"  note: {dtm_note}")
    for v in report.violations:
        print(f"  {v.describe()}")
    return 0 if report.ok else 1
