"""``nica-mission validate FILE... --dtm DTM``: check missions against a DTM and limits (exit 0 / 1 / 2).

Exit codes: 0 every file is safe, 1 some file has violations (each listed with seq, position and margin),
2 some input is bad (file, DTM, flag). Several files may be given (a pre-commit hook passes all staged plans);
each is reported, and the exit code is the worst.
"""

from __future__ import annotations

import os
import sys

HELP = "check mission files (.plan, .waypoints) against a DTM and the vehicle's limits"
DTM_EXTENSIONS = (".tif", ".tiff")


def register(sub) -> None:
    p = sub.add_parser("validate", help=HELP, description=HELP + ". Limits come from --spec and/or the flags "
                       "(flags win); with neither, only terrain collisions are checked (clearance 0 m).")
    p.add_argument("files", nargs="+", metavar="FILE", help="mission files (.plan, .waypoints, .txt)")
    add_limit_arguments(p)
    p.add_argument("--json", metavar="PATH", help="also write the reports as JSON to PATH")
    p.add_argument("-q", "--quiet", action="store_true", help="print only violations and errors")
    p.set_defaults(func=run)


def add_limit_arguments(p) -> None:
    """The DTM and limit flags, shared with ``show``."""
    p.add_argument("--dtm", help="DTM GeoTIFF, or a folder of them: the finest one covering each mission is used")
    p.add_argument("--spec", help="mission spec (TOML): its DTM, clearance, turn, ceiling and vehicle limits")
    p.add_argument("--clearance", type=float, metavar="M", help="required height above the terrain, metres")
    p.add_argument("--max-turn", type=float, dest="max_turn", metavar="DEG", help="largest turn at a waypoint")
    p.add_argument("--ceiling", type=float, metavar="M", help="highest altitude allowed, metres AMSL")
    p.add_argument("--climb-rate", type=float, dest="climb_rate", metavar="M/S",
                   help="vehicle's climb rate (with --descent-rate: checks leg gradients for any vehicle)")
    p.add_argument("--descent-rate", type=float, dest="descent_rate", metavar="M/S")
    p.add_argument("--speed", type=float, metavar="M/S", help="horizontal speed (default: the plan's)")
    p.add_argument("--max-agl", type=float, dest="max_agl", metavar="M",
                   help="altitude band's top: highest flown height above the lowest terrain (quad corner), metres")
    p.add_argument("--max-flight-time", type=float, dest="max_flight_time", metavar="S",
                   help="endurance: the flight time plus --reserve may not exceed it, seconds")
    p.add_argument("--reserve", type=float, metavar="S", help="seconds of the endurance left at touchdown")
    p.add_argument("--autopilot", choices=["ardupilot", "px4"],
                   help="autopilot of a file that does not record it (QGC WPL); default ardupilot")
    p.add_argument("--vehicle", choices=["multirotor", "fixed_wing", "vtol"],
                   help="vehicle of a file that does not record it (QGC WPL); default multirotor (a .plan's "
                        "vehicleType wins)")


def _limits(args):
    from ..errors import SpecError
    from ..flight import Limits

    for name in ("clearance", "max_turn", "ceiling", "climb_rate", "descent_rate", "speed", "max_agl",
                 "max_flight_time", "reserve"):
        value = getattr(args, name)
        if value is None:
            continue
        flag = "--" + name.replace("_", "-")
        if value != value or value in (float("inf"), float("-inf")):
            raise SpecError(f"{flag}: must be a finite number")
        if name in ("clearance", "reserve") and value < 0:
            raise SpecError(f"{flag}: must be >= 0, got {value:g}")
        from ..flight.checks import MAX_CLEARANCE_M

        if name == "clearance" and value > MAX_CLEARANCE_M:
            raise SpecError(f"{flag}: at most {MAX_CLEARANCE_M:,.0f} m above the terrain, got {value:g}")
        if name in ("max_turn", "climb_rate", "descent_rate", "speed", "max_agl", "max_flight_time") and value <= 0:
            raise SpecError(f"{flag}: must be > 0, got {value:g}")
    flags = dict(clearance_m=args.clearance, max_turn_deg=args.max_turn, ceiling_amsl_m=args.ceiling,
                 climb_rate_mps=args.climb_rate, descent_rate_mps=args.descent_rate, speed_mps=args.speed,
                 max_agl_m=args.max_agl, max_flight_time_s=args.max_flight_time, reserve_s=args.reserve)
    explicit_rates = args.climb_rate is not None or args.descent_rate is not None
    spec = None
    if args.spec:
        from ..spec import load_spec

        spec = load_spec(args.spec)
        limits = Limits.from_spec(spec, **flags)
    else:
        limits = Limits(**{k: v for k, v in flags.items() if v is not None})
    if explicit_rates:
        from dataclasses import replace

        limits = replace(limits, check_gradients=True)
    return limits, spec


def setup(args, command: str):
    """Limits and DTM(s) from the shared flags: ``(Limits, _Terrains)``. A DTM the user names (``--dtm``, else
    ``--spec``'s) serves every file; without one, each file's own record (a .plan we wrote remembers its DTM)."""
    limits, spec = _limits(args)
    dtm = args.dtm or (spec.mission.dtm if spec else None)
    return limits, _Terrains(dtm, command)


class _Terrains:
    """DTMs opened once per run; a folder is searched for the finest DTM covering a mission; with no DTM
    given, the one each mission file records."""

    def __init__(self, dtm, command: str = "validate"):
        from ..errors import TerrainError

        self.dtm = dtm
        self.command = command
        self._open = {}
        self._refused = set()
        if dtm is None:
            self.candidates = None
        elif isinstance(dtm, tuple):  # a spec's mosaic of tiles
            self.candidates = [dtm]
        elif os.path.isdir(dtm):
            self.candidates = sorted(os.path.join(dtm, f) for f in os.listdir(dtm)
                                     if f.lower().endswith(DTM_EXTENSIONS))
            if not self.candidates:
                raise TerrainError(f"{dtm}: the folder holds no GeoTIFF DTM (*.tif)")
        elif not os.path.exists(dtm):
            raise TerrainError(f"{dtm}: no such DTM file")
        else:
            self.candidates = [dtm]

    def for_file(self, mission, file: str):
        """``(terrain, note)``: :meth:`for_mission` with the DTM given, or else the one ``file`` records (the
        note says so); a file that records none is a one-line error asking for --dtm."""
        from ..errors import SpecError
        from ._common import recorded_dtm

        if self.candidates is not None:
            return self.for_mission(mission), None
        found = recorded_dtm(mission, file)
        if found is None:
            raise SpecError(f"{file}: the file records no DTM; give --dtm DTM (or --spec SPEC, whose DTM is used)")
        dtm, note = found
        return self.for_mission(mission, dtm), note

    def for_mission(self, mission, dtm=None):
        """The DTM's window around this mission (in its own local frame): the DTM is opened once per run, and
        only the cells within the reach of the mission's positions, loiter circles included, are read."""
        from ..terrain import open_source, terrain_around

        if dtm is not None:
            path = dtm
        else:
            path = self.candidates[0] if len(self.candidates) == 1 else self._pick(mission)
        if path not in self._open:
            self._open[path] = open_source(path)
        lat, lon = _positions(mission)
        return terrain_around(self._open[path], lat, lon, _reach_m(mission), center_latlon=_center(mission))

    def _pick(self, mission):
        """The finest candidate holding the most of the mission's positions (the first one wins ties)."""
        import rasterio
        from pyproj import Transformer

        from ..errors import TerrainError

        if not _item_positions(mission) and not _has_home(mission):
            return self.candidates[0]   # nothing is flown: any DTM answers as a single one does
        lat, lon = _positions(mission)
        best = None
        for path in self.candidates:
            if path in self._refused:
                continue
            try:
                with rasterio.open(path) as ds:
                    if ds.crs is None:
                        continue
                    from ..terrain import _check_earth_crs

                    try:
                        _check_earth_crs(path, ds.crs)
                    except TerrainError as exc:
                        # one DTM of the folder that cannot serve: said once, and the others still answer
                        self._refused.add(path)
                        print(f"nica-mission: warning: {exc}; skipped", file=sys.stderr)
                        continue
                    X, Y = Transformer.from_crs("EPSG:4326", ds.crs, always_xy=True).transform(lon, lat)
                    b = ds.bounds
                    inside = sum(b.left <= x <= b.right and b.bottom <= y <= b.top for x, y in zip(X, Y))
                    cell = abs(ds.transform.a) * abs(ds.transform.e)
            except rasterio.errors.RasterioIOError:
                continue
            key = (-inside, cell)
            if inside and (best is None or key < best[0]):
                best = (key, path)
        if best is None:
            raise TerrainError(f"{self.dtm}: no DTM in the folder covers the mission (none of its {len(lat)} "
                               f"positions, around {sum(lat) / len(lat):.4f}, {sum(lon) / len(lon):.4f})")
        return best[1]


#: metres read around a mission's positions beyond its largest loiter radius (legs stay in their hull)
_REACH_SLACK_M = 1000.0


def _reach_m(mission) -> float:
    """How far from its positions a mission can fly: its largest loiter radius (param2/param3 of positioned
    items, ArduPlane's default when 0) plus a slack."""
    import math

    from ..flight.model import PLANE_LOITER_RADIUS_M
    from ..mavlink import POSITIONED

    radii = [abs(v) for it in mission.mission_items if it.command in POSITIONED for v in (it.param2, it.param3)
             if math.isfinite(v)]
    return max(radii + [PLANE_LOITER_RADIUS_M]) + _REACH_SLACK_M


def _item_positions(mission):
    from ..mavlink import POSITIONED

    return [(it.lat_deg, it.lon_deg) for it in mission.mission_items
            if it.command in POSITIONED and not (it.x == 0 and it.y == 0)]


def _has_home(mission) -> bool:
    return not (mission.home[0] == 0 and mission.home[1] == 0)


def _positions(mission):
    pts = _item_positions(mission) + ([tuple(mission.home[:2])] if _has_home(mission) else [])
    return [p[0] for p in pts] or [0.0], [p[1] for p in pts] or [0.0]


def _center(mission):
    """The middle of launch and landing: the planner's own choice of local frame for its missions."""
    pts = _item_positions(mission)
    first = tuple(mission.home[:2]) if _has_home(mission) or not pts else pts[0]
    from ..terrain import frame_centre

    return frame_centre(first, pts[-1] if pts else first)


def run(args) -> int:
    from ..errors import NicaError, SpecError
    from ..formats import read_mission
    from ..flight import validate
    from ..wire import capacity_notes

    if args.json:
        from ..output import check_target

        check_target(args.json, flag="--json")
    limits, terrains = setup(args, "validate")
    reports, worst = [], 0
    for path in args.files:
        entry = {"file": path}
        try:
            mission = read_mission(path, autopilot=args.autopilot, vehicle=args.vehicle)
            terrain, dtm_note = terrains.for_file(mission, path)
            report = validate(mission, terrain, limits)
        except NicaError as exc:
            if args.debug:
                raise
            msg = str(exc)
            # every line names the mission file (a DTM problem too: several files may share the DTM)
            msg = msg if msg.startswith(path) else f"{path}: {msg}"
            print(f"nica-mission: error: {msg}", file=sys.stderr)
            entry.update(status="error", error=msg)
            reports.append(entry)
            worst = 2
            continue
        capacity = capacity_notes(mission)   # not a violation: boards differ, so said, not refused
        entry.update(status="ok" if report.ok else "violations", dtm=terrain.path, **report.to_dict())
        if capacity:
            entry["notes"] = list(entry.get("notes") or []) + capacity
        reports.append(entry)
        if not report.ok:
            worst = max(worst, 1)
        _print(path, report, args.quiet, [dtm_note] if dtm_note else [])
        if not args.quiet:
            for note in capacity:
                print(f"  note: {note}")
    if args.json:
        import json

        from ..output import write_file

        write_file(args.json, json.dumps({"exit_code": worst, "files": reports}, indent=2, allow_nan=False)
                   + "\n", flag="--json")
    return worst


def _print(path: str, report, quiet: bool, notes=()) -> None:
    import math

    lim = report.limits
    if report.ok:
        if quiet:
            return
        parts = [f"{report.n_items} items, {report.n_legs} legs"]
        if math.isfinite(report.min_clearance_m):
            parts.append(f"min clearance {report.min_clearance_m:.1f} m above the conservative terrain "
                         f"(limit {lim.clearance_m:g})")
        if lim.max_turn_deg is not None and report.n_legs > 1:
            parts.append(f"max turn {report.max_turn_deg:.1f} deg (limit {lim.max_turn_deg:g})")
        if math.isfinite(report.max_amsl_m):
            ceiling = f" (ceiling {lim.ceiling_amsl_m:g})" if lim.ceiling_amsl_m is not None else ""
            parts.append(f"highest {report.max_amsl_m:.0f} m AMSL{ceiling}")
        if report.flight_time_s is not None:
            parts.append(f"flight time {report.flight_time_s:.0f} s")
        print(f"{path}: OK: " + ", ".join(parts))
    else:
        n = len(report.violations)
        print(f"{path}: {n} violation{'s' if n != 1 else ''}")
        for v in report.violations:
            print(f"  {v.describe()}")
    if not quiet:
        for note in (*notes, *report.notes):
            print(f"  note: {note}")
