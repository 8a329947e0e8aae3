"""``nica-mission plan-batch SPEC|FOLDER...``: plan many routes at once, one mission file per route.

Inputs are mission specs, folders of them (every ``*.toml``), or network specs (stations with an
``all_pairs`` or ``hub_and_spoke`` pattern, see :mod:`nica_mission.spec`). Every route goes through the same
planning and validate gate as ``plan``; the folder ``-o`` receives ``<route>.plan`` for every route that passed,
``summary.csv`` and ``summary.json`` (one line per route: feasible, length, flight time, minimum flown
clearance, waypoints, seconds, why refused) and ``overview.png`` (every route over the terrain; one map per
DTM, ``overview_<dtm>.png``, when the routes use several). Exit 0 when every route was planned, 1 when some
were refused (the others are written), 2 for bad input (nothing planned).
"""

from __future__ import annotations

import os
import sys

HELP = "plan many routes at once (specs, folders of specs, or a network of stations), serially or in parallel"


def register(sub) -> None:
    p = sub.add_parser("plan-batch", help=HELP, description=HELP)
    p.add_argument("inputs", nargs="+", metavar="SPEC|FOLDER",
                   help="mission specs, folders of *.toml specs, or network specs ([network] stations)")
    p.add_argument("-o", "--output-dir", dest="output_dir",
                   help="folder for the missions, summary.csv/json and overview.png (created; default: the "
                        "network's name, or plan-batch)")
    p.add_argument("--format", choices=["plan", "waypoints"], default="plan",
                   help="mission file format (default plan)")
    p.add_argument("--workers", type=int, default=1, help="local processes (default 1)")
    p.add_argument("--dask", metavar="ADDRESS", help="plan on this Dask scheduler (tcp://host:8786)")
    p.add_argument("--no-map", action="store_true", dest="no_map", help="draw no overview map")
    p.add_argument("--json", action="store_true", help="print the summary as JSON instead of a table")
    from .plan import add_override_arguments

    add_override_arguments(p, seed_help="the seed of every route")  # as plan's, applied to every route
    p.set_defaults(func=run)


def collect_routes(inputs, args=None) -> list:
    """Every route of the inputs, with the command line's overrides; names checked as file names."""
    from dataclasses import replace

    from ..errors import SpecError
    from ..output import plain_file_name
    from ..spec import load_routes
    from .plan import apply_overrides

    files = []
    for item in inputs:
        if os.path.isdir(item):
            found = sorted(os.path.join(item, f) for f in os.listdir(item) if f.lower().endswith(".toml"))
            if not found:
                raise SpecError(f"{item}: the folder holds no *.toml spec")
            files += found
        else:
            files.append(item)
    routes, seen = [], {}
    for path in files:
        for route in load_routes(path):
            if args is not None:
                try:
                    route = replace(route, spec=apply_overrides(route.spec, args))
                except SpecError as exc:
                    raise SpecError(f"{path}: {exc}") from None
            name = plain_file_name(route.name, what=f"{path}: mission.name",
                                   why="a route's name must be a plain file name: it names the route's file")
            if name.lower() in seen:
                raise SpecError(f"{path}: route {name!r} is also in {seen[name.lower()]}; names must differ")
            seen[name.lower()] = path
            routes.append(route)
    return routes


def _output_dir(args, routes) -> str:
    from ..errors import SpecError

    groups = {r.group for r in routes}
    out = args.output_dir or (groups.pop() if len(groups) == 1 and len(routes) > 1 else "plan-batch")
    parent = os.path.dirname(os.path.abspath(out))
    if not os.path.isdir(parent):
        raise SpecError(f"-o {out}: folder {parent} does not exist")
    if os.path.exists(out) and not os.path.isdir(out):
        raise SpecError(f"-o {out}: exists and is not a folder")
    try:
        os.makedirs(out, exist_ok=True)
    except OSError as exc:
        raise SpecError(f"-o {out}: cannot create the folder: {exc.strerror or exc}") from None
    from ..output import check_target

    check_target(os.path.join(out, "summary.json"), flag="-o")   # a writable folder, before any planning
    return out


def run(args) -> int:
    import time

    from ..batch import COLUMNS, plan_routes
    from ..errors import SpecError
    from ..formats import write_mission
    from ._common import Progress

    if args.workers < 1:
        raise SpecError(f"--workers: expected a whole number >= 1, got {args.workers}")
    routes = collect_routes(args.inputs, args)
    out = _output_dir(args, routes)
    files = {i: os.path.join(out, f"{r.name}.{args.format}") for i, r in enumerate(routes)}
    counts = {"ok": 0, "refused": 0}
    bar = Progress(len(routes), "plan-batch")

    def arrived(i, outcome):
        # Written as each route arrives: an interrupted batch keeps every finished mission. A refused route's
        # file from an earlier batch goes, so that every mission file in the folder is one that passed.
        if outcome.mission is not None:
            from dataclasses import replace

            # with the DTM it was planned on (formats/plan.py's nicaMission record)
            write_mission(files[i], replace(outcome.mission, metadata={"dtm": routes[i].spec.mission.dtm}))
            counts["ok"] += 1
        else:
            if os.path.isfile(files[i]):
                os.unlink(files[i])
            counts["refused"] += 1

    t0 = time.perf_counter()
    try:
        outcomes = plan_routes(routes, workers=args.workers, dask=args.dask, on_result=arrived,
                               progress=lambda done, total: bar(done, f"{counts['ok']} planned, "
                                                                      f"{counts['refused']} refused"))
    finally:
        bar.close()
    wall = time.perf_counter() - t0
    rows = []
    for i, o in enumerate(outcomes):
        row = o.row()
        row["file"] = os.path.basename(files[i]) if o.mission is not None else None
        rows.append(row)
    summary = {"routes": len(rows), "planned": counts["ok"], "refused": counts["refused"],
               "seconds": round(wall, 3), "missions_per_second": round(len(rows) / wall, 3) if wall > 0 else None,
               "workers": None if args.dask else args.workers, "dask": args.dask, "output_dir": out,
               "table": rows}
    _write_tables(out, rows, summary, list(COLUMNS) + ["file"])
    maps = [] if args.no_map else _draw_maps(out, routes, outcomes)
    summary["maps"] = maps
    if args.json:
        from ._common import print_json

        print_json(summary)
    else:
        print(format_table(rows))
        print(f"{counts['ok']} of {len(rows)} routes planned in {wall:.1f} s "
              f"({summary['missions_per_second']} missions/s); written to {out}/ "
              f"(summary.csv, summary.json{''.join(', ' + os.path.basename(m) for m in maps)})")
    if counts["refused"]:
        print(f"nica-mission: {counts['refused']} route(s) refused; see {os.path.join(out, 'summary.csv')}",
              file=sys.stderr)
        return 1
    return 0


def _write_tables(out: str, rows: list, summary: dict, columns: list) -> None:
    import csv
    import io
    import json

    from ..formats import atomic_write

    buf = io.StringIO()
    writer = csv.DictWriter(buf, fieldnames=columns, lineterminator="\n")
    writer.writeheader()
    for row in rows:
        writer.writerow({k: "" if row[k] is None else row[k] for k in columns})
    atomic_write(os.path.join(out, "summary.csv"), buf.getvalue())
    atomic_write(os.path.join(out, "summary.json"), json.dumps(summary, indent=2, allow_nan=False) + "\n")


def _draw_maps(out: str, routes, outcomes) -> list[str]:
    from ..overview import save_overview

    by_dtm: dict = {}
    for r, o in zip(routes, outcomes):
        by_dtm.setdefault(r.spec.mission.dtm, []).append((r, o))
    written = []
    for dtm, pairs in by_dtm.items():
        stem = os.path.splitext(os.path.basename(dtm if isinstance(dtm, str) else dtm[0]))[0] + \
            ("" if isinstance(dtm, str) else f"_mosaic{len(dtm)}")
        path = os.path.join(out, "overview.png" if len(by_dtm) == 1 else f"overview_{stem}.png")
        groups = sorted({r.group for r, _ in pairs})
        n_ok = sum(o.feasible for _, o in pairs)
        title = f"{', '.join(groups)}: {n_ok} of {len(pairs)} routes planned ({stem})"
        save_overview(path, [r for r, _ in pairs], [o for _, o in pairs], title=title)
        written.append(path)
    return written


def format_table(rows: list) -> str:
    """The summary table for a terminal."""
    head = f"{'route':<32} {'ok':<3} {'length':>9} {'flight':>8} {'min clr':>8} {'wps':>4} {'s':>6}  refused"
    lines = [head]
    for r in rows:
        if r["feasible"]:
            m, s = divmod(int(round(r["flight_time_s"])), 60)
            lines.append(f"{r['route']:<32} {'yes':<3} {r['length_m'] / 1000:>7.1f}km {m:>5d}:{s:02d} "
                         f"{r['min_clearance_m']:>7.1f}m {r['waypoints']:>4} {r['seconds']:>6.2f}")
        else:
            lines.append(f"{r['route']:<32} {'no':<3} {'':>9} {'':>8} {'':>8} {'':>4} {r['seconds']:>6.2f}  "
                         f"{r['refused']}")
    return "\n".join(lines)
