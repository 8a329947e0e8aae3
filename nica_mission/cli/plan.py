"""``nica-mission plan [SPEC]``: optimise a trajectory and write the mission (.plan by default)."""

from __future__ import annotations

import os
import sys

HELP = "plan a terrain-safe mission from a spec (default: the shipped north Tehran mission)"


def register(sub) -> None:
    p = sub.add_parser("plan", help=HELP, description=HELP)
    from ._common import shipped_specs

    p.add_argument("spec", nargs="?", help="mission spec (TOML file), or the name of a shipped one: "
                   f"{', '.join(shipped_specs())}; default north_tehran")
    p.add_argument("-o", "--output", help="output file (.plan); default <mission name>.plan")
    add_override_arguments(p)
    p.add_argument("--json", action="store_true", help="print the summary as one JSON object")
    from .show import image_path

    p.add_argument("--plot", type=image_path, metavar="IMAGE",
                   help="also draw the mission (map, profile, clearance, findings) and the convergence curve "
                        "(.png/.svg/.pdf); with no feasible trajectory, the best curve and where it breaks which "
                        "constraint")
    from .upload import add_plan_upload_arguments

    add_plan_upload_arguments(p)
    p.set_defaults(func=run)


def add_override_arguments(p, *, seed_help: str | None = None) -> None:
    """The flags that override spec values (:func:`apply_overrides`)."""
    p.add_argument("--algorithm", help="optimizer: ica, nica, pso or ga (default: the spec's planner.algorithm, "
                                       "ica in the shipped specs)")
    p.add_argument("--seed", type=int, help=seed_help or "random seed of the optimizer (default: the spec's)")
    p.add_argument("--population", type=int, metavar="N", help="candidate curves per iteration (default: the "
                                                               "spec's)")
    p.add_argument("--iterations", type=int, metavar="N", help="optimizer iterations (default: the spec's)")
    p.add_argument("--max-evaluations", type=int, dest="max_evaluations", metavar="N",
                   help="stop after this many curve evaluations (default: the spec's, else no limit)")
    p.add_argument("--option", action="append", default=[], metavar="KEY=VALUE",
                   help="an option of the algorithm, repeatable: e.g. --option n_imperialists=8 (ica), "
                        "--algorithm nica --option zeta0=10")
    p.add_argument("--clearance", type=float, metavar="M", help="clearance above terrain S_d, metres")
    p.add_argument("--frame", choices=["terrain", "amsl", "relative"],
                   help="altitude frame of the items: terrain (QGC: Terrain Frame, the vehicle follows the "
                        "terrain), amsl (QGC: AMSL), relative (QGC: Relative To Launch); default: the spec's")
    p.add_argument("--autopilot", choices=["ardupilot", "px4"], help="autopilot the mission is written for "
                                                                      "(default: the spec's)")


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
    from .show import check_image
    from ._common import Progress, default_spec_path, resolve_spec

    spec_path = resolve_spec(args.spec) if args.spec else default_spec_path()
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
        if getattr(args, "serve_terrain", None):   # a DTM to serve that cannot be opened: said before planning
            from ..errors import TerrainError
            from ..terrain import open_source

            try:
                open_source(args.serve_terrain).close()
            except TerrainError as exc:
                raise TerrainError(f"--serve-terrain {exc}") from None
    from ..formats import check_mission_target
    from ..output import plain_file_name

    # every output checked before the optimisation: a bad -o or --plot costs a second, not the whole run
    out = args.output or f"{plain_file_name(spec.mission.name, what=f'{spec_path}: mission.name')}.plan"
    check_mission_target(out, flag="-o")
    if getattr(args, "plot", None):
        check_image(args.plot, "--plot")

    from ..formats import write_mission
    from ..pipeline import plan_mission

    bar = Progress(spec.planner.iterations, f"{spec.planner.algorithm}")
    planned = plan_mission(spec, callback=lambda it, best: bar(it, f"best {best:.0f}"))
    bar.close()
    summary, mission = planned.summary, planned.mission
    if planned.refused:
        if getattr(args, "plot", None):
            _plot(args.plot, planned, summary)
        _report(summary, args.json, error=f"{planned.refused}; no mission written")
        return 1
    if getattr(args, "plot", None):   # first: a figure that cannot be written leaves no mission behind
        _plot(args.plot, planned, summary)
    from dataclasses import replace

    # the file remembers its DTM (formats/plan.py's nicaMission record): validate/show need no --dtm
    write_mission(out, replace(mission, metadata={**mission.metadata, "dtm": spec.mission.dtm}))
    summary["output"] = out
    _report(summary, args.json)
    if getattr(args, "upload", None):
        from .upload import upload_after_plan

        return upload_after_plan(args, mission, out, dtm=spec.mission.dtm)
    return 0


def _plot(path: str, planned, summary: dict) -> None:
    from .show import plot_plan

    if sys.stderr.isatty():
        print(f"drawing {path} ...", file=sys.stderr, flush=True)
    plot_plan(path, planned)
    summary["plot"] = path


def _report(summary: dict, as_json: bool, error: str | None = None) -> None:
    from ._common import print_json

    if as_json:
        print_json(summary)
    else:
        from .summary import format_summary

        print(format_summary(summary))
    if error:
        print(f"nica-mission: {error}", file=sys.stderr)
