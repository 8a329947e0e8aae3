"""``nica-mission plan [SPEC]``: optimise a trajectory and write the mission (.plan by default)."""

from __future__ import annotations

import os
import sys

HELP = "plan a terrain-safe mission from a spec (default: the shipped north Tehran mission)"


def register(sub) -> None:
    p = sub.add_parser("plan", help=HELP, description=HELP)
    p.add_argument("spec", nargs="?", help="mission spec (TOML); default missions/north_tehran.toml")
    p.add_argument("-o", "--output", help="output file (.plan); default <mission name>.plan")
    p.add_argument("--algorithm", help="optimizer: nica, ica, ...")
    p.add_argument("--seed", type=int)
    p.add_argument("--population", type=int)
    p.add_argument("--iterations", type=int)
    p.add_argument("--max-evaluations", type=int, dest="max_evaluations")
    p.add_argument("--option", action="append", default=[], metavar="KEY=VALUE",
                   help="an algorithm option, e.g. --option zeta0=10 (repeatable)")
    p.add_argument("--clearance", type=float, help="clearance above terrain S_d, metres")
    p.add_argument("--frame", choices=["terrain", "amsl", "relative"])
    p.add_argument("--autopilot", choices=["ardupilot", "px4"])
    p.add_argument("--json", action="store_true", help="print the summary as one JSON object")
    from .show import image_path

    p.add_argument("--plot", type=image_path, metavar="IMAGE",
                   help="also draw the mission (map, profile, 3-D) and the convergence curve (.png/.svg/.pdf)")
    from .upload import add_plan_upload_arguments

    add_plan_upload_arguments(p)
    p.set_defaults(func=run)


def apply_overrides(spec, args):
    """CLI flags over spec values; the result is validated like a spec file."""
    from ._common import parse_option

    planner = {k: getattr(args, k) for k in ("algorithm", "seed", "population", "iterations", "max_evaluations")
               if getattr(args, k, None) is not None}
    options = dict(parse_option(o) for o in getattr(args, "option", []) or [])
    if planner or options:
        if "algorithm" in planner and planner["algorithm"] != spec.planner.algorithm:
            # Another algorithm's options do not carry over.
            spec = spec.replace("planner", options={}, **planner)
        else:
            spec = spec.replace("planner", **planner)
        if options:
            spec = spec.replace("planner", options={**spec.planner.options, **options})
    if getattr(args, "clearance", None) is not None:
        spec = spec.replace("constraints", clearance_m=args.clearance)
    output = {k: getattr(args, k) for k in ("frame", "autopilot") if getattr(args, k, None) is not None}
    if output:
        spec = spec.replace("output", **output)
    return spec


def run(args) -> int:
    from ..errors import SpecError
    from ..spec import load_spec
    from ._common import Progress, default_spec_path

    spec_path = args.spec or default_spec_path()
    try:
        spec = apply_overrides(load_spec(spec_path), args)
    except SpecError as exc:
        msg = str(exc)
        raise SpecError(msg if msg.startswith(spec_path) else f"{spec_path}: {msg}") from None
    if getattr(args, "upload", None):
        from ..errors import LinkError
        from ..link import parse_connection

        try:  # a malformed URL is a bad input now, not after the planning
            parse_connection(args.upload)
        except LinkError as exc:
            raise LinkError(str(exc).replace("--connect", "--upload", 1)) from None
    out = args.output or f"{spec.mission.name}.plan"
    out_dir = os.path.dirname(os.path.abspath(out))
    if not os.path.isdir(out_dir):
        raise SpecError(f"-o {out}: folder {out_dir} does not exist")

    from ..planner import plan

    bar = Progress(spec.planner.iterations, f"{spec.planner.algorithm}")
    result = plan(spec, callback=lambda it, best: bar(it, f"best {best:.0f}"))
    bar.close()
    summary = {"mission": spec.mission.name, "algorithm": spec.planner.algorithm, "seed": spec.planner.seed,
               "evaluations": int(result.optimize.nfev), "iterations": int(result.optimize.nit),
               "optimizer_seconds": round(float(result.optimize.seconds), 4)}
    if not result.feasible:
        summary.update(feasible=False, output=None, violations=result.violations,
                       seconds=round(result.seconds, 3))
        _report(summary, args.json, error="no feasible trajectory found; nothing written")
        return 1

    from ..errors import MissionError
    from ..formats import write_mission
    from ..mission import build_mission
    from ..mission import assumed_parameters
    from ..mission import summarize as mission_summary

    try:
        mission = build_mission(result)
    except MissionError as exc:
        summary.update(feasible=False, output=None, violations={"conversion": str(exc)},
                       seconds=round(result.seconds, 3))
        _report(summary, args.json, error=f"mission conversion failed: {exc}; nothing written")
        return 1
    figures = mission_summary(mission, spec)
    summary.update(figures)
    v = spec.vehicle
    summary["vehicle_parameters"] = assumed_parameters(v.type, mission.autopilot, v.cruise_speed_mps,
                                                       v.climb_rate_mps, v.descent_rate_mps)
    summary["seconds"] = round(result.seconds, 3)
    if not figures["feasible"]:
        summary["output"] = None
        _report(summary, args.json, error="the emitted mission fails its own check; nothing written")
        return 1
    # The same gate users run on any plan: what the planner writes must pass it (e.g. the flown gradients of
    # a terrain-following fixed wing, which depend on the terrain and not only on the plan).
    from ..validate import Limits, validate

    report = validate(mission, result.terrain, Limits.from_spec(spec))
    summary["validated"] = report.ok
    if not report.ok:
        summary["feasible"] = False
        summary["output"] = None
        summary["violations"] = {f"validate {i + 1}": v.describe() for i, v in enumerate(report.violations[:5])}
        _report(summary, args.json, error=f"the mission fails validate ({len(report.violations)} violations); "
                                          "nothing written")
        return 1
    write_mission(out, mission)
    summary["output"] = out
    if getattr(args, "plot", None):
        from .show import plot_plan

        plot_plan(args.plot, result, mission)
        summary["plot"] = args.plot
    _report(summary, args.json)
    if getattr(args, "upload", None):
        from .upload import upload_after_plan

        return upload_after_plan(args, mission, out, dtm=spec.mission.dtm)
    return 0


def _report(summary: dict, as_json: bool, error: str | None = None) -> None:
    from ._common import print_json

    if as_json:
        print_json(summary)
    else:
        from .summary import format_summary

        print(format_summary(summary))
    if error:
        print(f"nica-mission: {error}", file=sys.stderr)
