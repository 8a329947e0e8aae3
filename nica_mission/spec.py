"""Mission spec: TOML in, frozen dataclasses out, every value checked with a message naming its key.

Sections and keys (``missions/north_tehran.toml`` is a complete example)::

    [mission]     name, dtm (relative to the spec file; a list of tiles on one grid makes a mosaic),
                  launch = [lat, lon], landing = [lat, lon],
                  search_margin_m (optional: how far around the launch-landing box the path may roam),
                  via (optional: points visited in order, ``[[lat, lon], ...]`` or tables
                  ``{position = [lat, lon], agl_m = 80, loiter_s = 30}``, forms mixed freely)
    [vehicle]     type ("multirotor" | "fixed_wing"), cruise_speed_mps, climb_rate_mps, descent_rate_mps
    [constraints] clearance_m (S_d), max_turn_deg (theta_s), ceiling_amsl_m (A^L), takeoff_agl_m,
                  max_agl_m (optional: the band's upper edge, S_d <= AGL <= max_agl_m along the flown path),
                  max_flight_time_s (optional: the endurance) and reserve_s (seconds of it kept at landing)
    [planner]     algorithm, control_points, population, iterations, seed, max_evaluations (optional),
                  agl_weight_s_per_m (optional: seconds of cost per metre of mean height above terrain),
                  plus the chosen algorithm's own options (e.g. zeta0, alpha for NICA)
    [output]      frame ("terrain" | "amsl" | "relative"), autopilot ("ardupilot" | "px4"),
                  waypoint_tolerance_m
    [airspace]    (optional) buffer_m (lateral, metres), inclusion = [[lat, lon], ...] (the operating area),
                  file = "zones.geojson" (GeoJSON, KML or a .plan's geoFence: nica_mission.airspace)
    [[airspace.exclusion]]  (any number) polygon = [[lat, lon], ...] or center = [lat, lon] + radius_m,
                  optional floor_amsl_m / ceiling_amsl_m (a 3-D volume), optional name

Unknown sections or keys are errors, not ignored: a typo must not silently fall back to a default.

A *network* spec plans many routes at once (``plan-batch``): the same sections without ``mission.launch``
and ``mission.landing``, plus::

    [network]     pattern ("all_pairs" | "hub_and_spoke"), hub (the hub station's name, hub_and_spoke only),
                  one_way (optional, default false: all_pairs plans A->B only for A listed before B,
                  hub_and_spoke only hub->station), stations = [{name = "...", position = [lat, lon]}, ...]

Every route is the mission from one station to another under the rest of the spec, named
``<origin>-to-<destination>`` (station names: letters, digits, underscores).
"""

from __future__ import annotations

import dataclasses
import math
import os
import tomllib
from dataclasses import dataclass, field
from typing import Any

from .airspace import NO_AIRSPACE, Airspace, Zone
from .errors import FormatError, SpecError

#: Bounds of the optimiser's budget. The shipped specs plan with 200 iterations (about 3 s for the default
#: mission on one core here); the longest study in the README runs 2,000. 20,000 iterations (100 times the
#: shipped budget, some minutes) is the most a spec may ask: ``iterations = 1e9`` would run for months and
#: is refused. Evaluations likewise: 50 million curves at most (20,000 iterations of a population of 2,500).
MAX_ITERATIONS = 20_000
MAX_EVALUATIONS = 50_000_000
#: launch and landing closer than this are one place: a mission between them is a loop the planner does not
#: make (it would fly a few tens of metres of waypoints around the launch), so the spec is refused
MIN_ROUTE_M = 1.0

VEHICLE_TYPES = ("multirotor", "fixed_wing")
FRAMES = ("terrain", "amsl", "relative")
AUTOPILOTS = ("ardupilot", "px4")


@dataclass(frozen=True)
class ViaPoint:
    """A point the mission must pass, in order: where, optionally how high (above the terrain, or AMSL; None:
    the planner chooses) and how long the vehicle holds there."""

    position: tuple[float, float]
    agl_m: float | None = None
    alt_amsl_m: float | None = None
    loiter_s: float = 0.0


@dataclass(frozen=True)
class MissionSection:
    name: str
    dtm: str | tuple[str, ...]   # a DTM, or the tiles of a mosaic
    launch: tuple[float, float]
    landing: tuple[float, float]
    search_margin_m: float | None = None
    via: tuple[ViaPoint, ...] = ()


@dataclass(frozen=True)
class VehicleSection:
    type: str = "multirotor"
    cruise_speed_mps: float = 15.0
    climb_rate_mps: float = 5.0
    descent_rate_mps: float = 3.0


@dataclass(frozen=True)
class ConstraintsSection:
    clearance_m: float = 100.0
    max_turn_deg: float = 60.0
    ceiling_amsl_m: float = 5000.0
    takeoff_agl_m: float = 120.0
    max_agl_m: float | None = None
    max_flight_time_s: float | None = None
    reserve_s: float = 0.0


@dataclass(frozen=True)
class PlannerSection:
    algorithm: str = "nica"
    control_points: int = 6
    population: int = 100
    iterations: int = 200
    seed: int = 0
    max_evaluations: int | None = None
    agl_weight_s_per_m: float = 0.0
    options: dict = field(default_factory=dict)


@dataclass(frozen=True)
class OutputSection:
    frame: str = "terrain"
    autopilot: str = "ardupilot"
    waypoint_tolerance_m: float = 10.0


@dataclass(frozen=True)
class MissionSpec:
    mission: MissionSection
    vehicle: VehicleSection
    constraints: ConstraintsSection
    planner: PlannerSection
    output: OutputSection
    source: str = ""
    airspace: Airspace = NO_AIRSPACE

    def replace(self, section: str, **changes) -> "MissionSpec":
        """A copy with some keys of one section changed, re-validated (used for CLI overrides)."""
        current = dataclasses.asdict(getattr(self, section))
        current.update(changes)
        raw = {s: dataclasses.asdict(getattr(self, s)) for s in _SECTIONS}
        raw[section] = current
        opts = raw["planner"].pop("options")
        raw["planner"].update(opts)
        for sec in raw.values():
            for k in [k for k, v in sec.items() if v is None]:
                del sec[k]
        return dataclasses.replace(_build(raw, base_dir=None, source=self.source), airspace=self.airspace)


def _number(path: str, value: Any, *, positive=False, non_negative=False, integer=False, low=None, high=None):
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise SpecError(f"{path}: expected a number, got {value!r}")
    if isinstance(value, int) and abs(value) >= 2**64:   # no key takes one; float() of it would overflow
        raise SpecError(f"{path}: a whole number of {len(str(abs(value)))} digits is out of range")
    if integer and (isinstance(value, float) and not value.is_integer()):
        raise SpecError(f"{path}: expected a whole number, got {value!r}")
    if not math.isfinite(value):
        raise SpecError(f"{path}: must be finite, got {value!r}")
    if positive and value <= 0:
        raise SpecError(f"{path}: must be > 0, got {value!r}")
    if non_negative and value < 0:
        raise SpecError(f"{path}: must be >= 0, got {value!r}")
    if low is not None and value < low:
        raise SpecError(f"{path}: must be >= {low}, got {value!r}")
    if high is not None and value > high:
        raise SpecError(f"{path}: must be <= {high}, got {value!r}")
    return int(value) if integer else float(value)


def _choice(path: str, value: Any, choices) -> str:
    if not isinstance(value, str) or value.lower() not in choices:
        raise SpecError(f"{path}: expected one of {', '.join(choices)}, got {value!r}")
    return value.lower()


def _text(path: str, value: Any) -> str:
    if not isinstance(value, str) or not value.strip():
        raise SpecError(f"{path}: expected a non-empty string, got {value!r}")
    return value


def _latlon(path: str, value: Any) -> tuple[float, float]:
    if not isinstance(value, (list, tuple)) or len(value) != 2:
        raise SpecError(f"{path}: expected [lat, lon] in degrees, got {value!r}")
    lat = _number(f"{path}[0] (lat)", value[0], low=-90, high=90)
    lon = _number(f"{path}[1] (lon)", value[1], low=-180, high=180)
    return (lat, lon)


_VIA_KEYS = ("position", "agl_m", "alt_amsl_m", "loiter_s")


def _via(value: Any) -> tuple[ViaPoint, ...]:
    """``via``: a list whose entries are ``[lat, lon]`` or ``{position = [lat, lon], agl_m | alt_amsl_m,
    loiter_s}``; the plain pair is the table with only a position."""
    if not isinstance(value, (list, tuple)):
        raise SpecError(f"mission.via: expected a list of [lat, lon] or {{position = [lat, lon], ...}}, got {value!r}")
    out = []
    for i, v in enumerate(value):
        key = f"mission.via[{i}]"
        if isinstance(v, dict):
            _check_keys(key, v, _VIA_KEYS)
            if "position" not in v:
                raise SpecError(f"{key}.position: missing")
            agl, amsl = v.get("agl_m"), v.get("alt_amsl_m")
            if agl is not None and amsl is not None:
                raise SpecError(f"{key}: give agl_m or alt_amsl_m, not both")
            out.append(ViaPoint(
                _latlon(f"{key}.position", v["position"]),
                None if agl is None else _number(f"{key}.agl_m", agl, positive=True),
                None if amsl is None else _number(f"{key}.alt_amsl_m", amsl, low=-500, high=20000),
                _number(f"{key}.loiter_s", v.get("loiter_s", 0.0), non_negative=True, high=86400)))
        else:
            out.append(ViaPoint(_latlon(key, v)))
    return tuple(out)


def _check_via(mission: MissionSection, vehicle: "VehicleSection", c: "ConstraintsSection") -> None:
    stops = [mission.launch, *(v.position for v in mission.via), mission.landing]
    for i, v in enumerate(mission.via):
        key = f"mission.via[{i}]"
        if v.position in (stops[i], stops[i + 2]):
            raise SpecError(f"{key}.position: {list(v.position)} is also the stop before or after it; a via "
                            "point must be a new place")
        if v.agl_m is not None:
            if v.agl_m < c.clearance_m:
                raise SpecError(f"{key}.agl_m: {v.agl_m:g} m is below constraints.clearance_m {c.clearance_m:g}")
            if c.max_agl_m is not None and v.agl_m > c.max_agl_m:
                raise SpecError(f"{key}.agl_m: {v.agl_m:g} m is above constraints.max_agl_m {c.max_agl_m:g}")
        if v.alt_amsl_m is not None and v.alt_amsl_m > c.ceiling_amsl_m:
            raise SpecError(f"{key}.alt_amsl_m: {v.alt_amsl_m:g} m is above constraints.ceiling_amsl_m "
                            f"{c.ceiling_amsl_m:g}")
        if v.loiter_s > 0 and vehicle.type == "fixed_wing":
            raise SpecError(f"{key}.loiter_s: a fixed wing cannot hold over a point (its loiter circle is not "
                            "planned); leave loiter_s out")


def _dtm(value: Any, base_dir: str | None):
    """A DTM path, or a list of tile paths (a mosaic), each relative to the spec's folder."""
    def resolve(path: str) -> str:
        return path if base_dir is None or os.path.isabs(path) else os.path.normpath(os.path.join(base_dir, path))

    if isinstance(value, (list, tuple)):
        if not value:
            raise SpecError("mission.dtm: expected a DTM path or a non-empty list of tile paths, got []")
        return tuple(resolve(_text(f"mission.dtm[{i}]", v)) for i, v in enumerate(value))
    return resolve(_text("mission.dtm", value))


_SECTIONS = ("mission", "vehicle", "constraints", "planner", "output")
PATTERNS = ("all_pairs", "hub_and_spoke")


def _check_keys(section: str, table: dict, allowed) -> None:
    for key in table:
        if key not in allowed:
            raise SpecError(f"{section}.{key}: unknown key (allowed: {', '.join(allowed)})")


def _build(raw: dict, *, base_dir: str | None, source: str) -> MissionSpec:
    if "network" in raw:
        raise SpecError("[network]: a network of routes; plan it with plan-batch")
    for name in raw:
        if name not in _SECTIONS and name != "airspace":
            raise SpecError(f"[{name}]: unknown section (allowed: {', '.join(_SECTIONS + ('airspace',))})")
        if not isinstance(raw[name], dict):
            raise SpecError(f"{name}: expected a table, got {raw[name]!r}")
    if "mission" not in raw:
        raise SpecError("[mission]: missing section")
    m = dict(raw["mission"])
    _check_keys("mission", m, [f.name for f in dataclasses.fields(MissionSection)])
    for key in ("name", "dtm", "launch", "landing"):
        if key not in m:
            raise SpecError(f"mission.{key}: missing")
    dtm = _dtm(m["dtm"], base_dir)
    margin = m.get("search_margin_m")
    mission = MissionSection(
        name=_text("mission.name", m["name"]), dtm=dtm,
        launch=_latlon("mission.launch", m["launch"]), landing=_latlon("mission.landing", m["landing"]),
        search_margin_m=None if margin is None else _number("mission.search_margin_m", margin, positive=True),
        via=_via(m.get("via", ())))

    _distinct_ends(mission)
    v = dict(raw.get("vehicle", {}))
    _check_keys("vehicle", v, [f.name for f in dataclasses.fields(VehicleSection)])
    d = VehicleSection()
    vehicle = VehicleSection(
        type=_choice("vehicle.type", v.get("type", d.type), VEHICLE_TYPES),
        cruise_speed_mps=_number("vehicle.cruise_speed_mps", v.get("cruise_speed_mps", d.cruise_speed_mps),
                                 positive=True, high=150),
        climb_rate_mps=_number("vehicle.climb_rate_mps", v.get("climb_rate_mps", d.climb_rate_mps),
                               positive=True, high=50),
        descent_rate_mps=_number("vehicle.descent_rate_mps", v.get("descent_rate_mps", d.descent_rate_mps),
                                 positive=True, high=50))

    c = dict(raw.get("constraints", {}))
    _check_keys("constraints", c, [f.name for f in dataclasses.fields(ConstraintsSection)])
    d = ConstraintsSection()
    constraints = ConstraintsSection(
        clearance_m=_number("constraints.clearance_m", c.get("clearance_m", d.clearance_m), non_negative=True,
                            high=_max_clearance_m()),
        max_turn_deg=_number("constraints.max_turn_deg", c.get("max_turn_deg", d.max_turn_deg),
                             positive=True, high=180),
        ceiling_amsl_m=_number("constraints.ceiling_amsl_m", c.get("ceiling_amsl_m", d.ceiling_amsl_m),
                               low=-500, high=20000),
        takeoff_agl_m=_number("constraints.takeoff_agl_m", c.get("takeoff_agl_m", d.takeoff_agl_m),
                              positive=True),
        max_agl_m=None if c.get("max_agl_m") is None else _number("constraints.max_agl_m", c["max_agl_m"],
                                                                  positive=True),
        max_flight_time_s=None if c.get("max_flight_time_s") is None else _number(
            "constraints.max_flight_time_s", c["max_flight_time_s"], positive=True),
        reserve_s=_number("constraints.reserve_s", c.get("reserve_s", d.reserve_s), non_negative=True))

    p = dict(raw.get("planner", {}))
    d = PlannerSection()
    known = [f.name for f in dataclasses.fields(PlannerSection) if f.name != "options"]
    algorithm = _choice("planner.algorithm", p.get("algorithm", d.algorithm), _algorithm_names())
    options = {k: p[k] for k in p if k not in known}
    _check_options(algorithm, options)
    max_eval = p.get("max_evaluations")
    planner = PlannerSection(
        algorithm=algorithm,
        control_points=_number("planner.control_points", p.get("control_points", d.control_points),
                               integer=True, low=1, high=40),
        population=_number("planner.population", p.get("population", d.population), integer=True, low=4,
                           high=100000),
        iterations=_number("planner.iterations", p.get("iterations", d.iterations), integer=True, low=0,
                           high=MAX_ITERATIONS),
        seed=_number("planner.seed", p.get("seed", d.seed), integer=True, low=0),
        max_evaluations=None if max_eval is None else _number("planner.max_evaluations", max_eval,
                                                              integer=True, low=1, high=MAX_EVALUATIONS),
        agl_weight_s_per_m=_number("planner.agl_weight_s_per_m", p.get("agl_weight_s_per_m",
                                                                        d.agl_weight_s_per_m), non_negative=True),
        options=options)

    o = dict(raw.get("output", {}))
    _check_keys("output", o, [f.name for f in dataclasses.fields(OutputSection)])
    d = OutputSection()
    output = OutputSection(
        frame=_choice("output.frame", o.get("frame", d.frame), FRAMES),
        autopilot=_choice("output.autopilot", o.get("autopilot", d.autopilot), AUTOPILOTS),
        waypoint_tolerance_m=_number("output.waypoint_tolerance_m",
                                     o.get("waypoint_tolerance_m", d.waypoint_tolerance_m), positive=True))

    if constraints.ceiling_amsl_m <= constraints.clearance_m:
        raise SpecError("constraints.ceiling_amsl_m: must be above constraints.clearance_m")
    if constraints.takeoff_agl_m < constraints.clearance_m:
        raise SpecError(f"constraints.takeoff_agl_m: {constraints.takeoff_agl_m:g} m is below clearance_m "
                        f"{constraints.clearance_m:g} m; the path starts and ends at the takeoff altitude")
    _check_band(constraints)
    _check_via(mission, vehicle, constraints)
    from .mavlink import frame_refusal, rules_for

    if output.frame == "terrain" and not rules_for(output.autopilot).terrain_frame:
        raise SpecError(f"output.frame: {frame_refusal(output.autopilot)}; use frame = \"amsl\" (or --frame amsl)")
    airspace = _airspace(raw.get("airspace"), base_dir)
    return MissionSpec(mission, vehicle, constraints, planner, output, source=source, airspace=airspace)


_AIRSPACE_KEYS = ("buffer_m", "inclusion", "file", "exclusion")
_ZONE_KEYS = ("name", "polygon", "center", "radius_m", "floor_amsl_m", "ceiling_amsl_m")


def _polygon(path: str, value: Any) -> tuple[tuple[float, float], ...]:
    if not isinstance(value, list) or len(value) < 3:
        raise SpecError(f"{path}: expected a polygon [[lat, lon], ...] of at least 3 vertices, got {value!r}")
    verts = [_latlon(f"{path}[{i}]", v) for i, v in enumerate(value)]
    if len(verts) > 3 and verts[0] == verts[-1]:
        verts = verts[:-1]          # a closed ring: the closing vertex is the first again
    if len(set(verts)) < 3:
        raise SpecError(f"{path}: a polygon needs at least 3 distinct vertices")
    return tuple(verts)


def _airspace(raw: Any, base_dir: str | None) -> Airspace:
    """The ``[airspace]`` section (nica_mission.airspace): every key checked, zones named for messages."""
    if raw is None:
        return NO_AIRSPACE
    if not isinstance(raw, dict):
        raise SpecError(f"airspace: expected a table, got {raw!r}")
    _check_keys("airspace", raw, _AIRSPACE_KEYS)
    buffer_m = _number("airspace.buffer_m", raw.get("buffer_m", 0.0), non_negative=True, high=100_000)
    table = raw.get("exclusion", [])
    if not isinstance(table, list) or not all(isinstance(z, dict) for z in table):
        raise SpecError(f"airspace.exclusion: expected [[airspace.exclusion]] tables, got {table!r}")
    exclusions, inclusions = [], []
    for i, z in enumerate(table):
        key = f"airspace.exclusion[{i}]"
        _check_keys(key, z, _ZONE_KEYS)
        name = _text(f"{key}.name", z["name"]) if "name" in z else key
        band = {k: None if k not in z else _number(f"{key}.{k}", z[k], low=-500, high=20000)
                for k in ("floor_amsl_m", "ceiling_amsl_m")}
        if None not in band.values() and band["floor_amsl_m"] >= band["ceiling_amsl_m"]:
            raise SpecError(f"{key}.floor_amsl_m: {band['floor_amsl_m']:g} m must be below ceiling_amsl_m "
                            f"{band['ceiling_amsl_m']:g} m")
        if ("polygon" in z) == ("center" in z):
            raise SpecError(f"{key}: give either polygon = [[lat, lon], ...] or center = [lat, lon] with radius_m")
        if "polygon" in z:
            if "radius_m" in z:
                raise SpecError(f"{key}.radius_m: only for a circle (center = [lat, lon]), not a polygon")
            exclusions.append(Zone(name, vertices=_polygon(f"{key}.polygon", z["polygon"]), **band))
        else:
            if "radius_m" not in z:
                raise SpecError(f"{key}.radius_m: missing (the circle's radius in metres)")
            exclusions.append(Zone(name, center=_latlon(f"{key}.center", z["center"]),
                                   radius_m=_number(f"{key}.radius_m", z["radius_m"], positive=True, high=1e6),
                                   **band))
    if "inclusion" in raw:
        inclusions.append(Zone("airspace.inclusion", vertices=_polygon("airspace.inclusion", raw["inclusion"])))
    if "file" in raw:
        path = _text("airspace.file", raw["file"])
        if base_dir is not None and not os.path.isabs(path):
            path = os.path.normpath(os.path.join(base_dir, path))
        try:
            from .airspace import read_zone_file

            exc_zones, inc_zones = read_zone_file(path)
        except FormatError as exc:
            raise SpecError(f"airspace.file: {exc}") from None
        exclusions += exc_zones
        inclusions += inc_zones
    names = [z.name for z in exclusions + inclusions]
    dup = next((n for n in names if names.count(n) > 1), None)
    if dup is not None:
        raise SpecError(f"airspace: two zones are named {dup!r}; every zone needs its own name")
    return Airspace(tuple(exclusions), tuple(inclusions), buffer_m)


def _check_band(c: ConstraintsSection) -> None:
    if c.max_agl_m is not None:
        if c.max_agl_m <= c.clearance_m:
            raise SpecError(f"constraints.max_agl_m: {c.max_agl_m:g} m leaves no band above clearance_m "
                            f"{c.clearance_m:g} m")
        if c.takeoff_agl_m > c.max_agl_m:
            raise SpecError(f"constraints.takeoff_agl_m: {c.takeoff_agl_m:g} m is above max_agl_m "
                            f"{c.max_agl_m:g} m; the path starts and ends at the takeoff altitude")
    if c.max_flight_time_s is None and c.reserve_s > 0:
        raise SpecError("constraints.reserve_s: a reserve of the endurance needs constraints.max_flight_time_s")
    if c.max_flight_time_s is not None and c.reserve_s >= c.max_flight_time_s:
        raise SpecError(f"constraints.reserve_s: {c.reserve_s:g} s leaves nothing of max_flight_time_s "
                        f"{c.max_flight_time_s:g} s to fly")


def _max_clearance_m() -> float:
    from .flight.checks import MAX_CLEARANCE_M

    return MAX_CLEARANCE_M


def _distinct_ends(mission: MissionSection) -> None:
    from pyproj import Geod

    _, _, dist_m = Geod(ellps="WGS84").inv(mission.launch[1], mission.launch[0], mission.landing[1],
                                           mission.landing[0])
    if dist_m < MIN_ROUTE_M:
        raise SpecError(f"mission.landing: {list(mission.landing)} is {dist_m:.2f} m from mission.launch: launch "
                        "and landing must be two places (a loop from one point is not a route nica-mission plans)")


def _algorithm_names():
    from .optimizers import ALGORITHMS

    return tuple(ALGORITHMS)


def _check_options(algorithm: str, options: dict) -> None:
    from .optimizers import ALGORITHMS

    cls = ALGORITHMS[algorithm]
    try:
        cls(**options)
    except TypeError as exc:
        bad = next((k for k in options if k not in cls.option_names()), None)
        if bad is not None:
            raise SpecError(f"planner.{bad}: unknown key for algorithm {algorithm!r} (allowed: "
                            f"{', '.join(known_planner_keys(algorithm))})") from None
        raise SpecError(f"planner: {exc}") from None
    except ValueError as exc:
        raise SpecError(f"planner.{exc}") from None


def known_planner_keys(algorithm: str) -> list[str]:
    from .optimizers import ALGORITHMS

    base = [f.name for f in dataclasses.fields(PlannerSection) if f.name != "options"]
    return list(dict.fromkeys(base + list(ALGORITHMS[algorithm].option_names())))   # population is in both


def _read_toml(path: str) -> dict:
    from .formats import read_input

    if not os.path.lexists(path):
        raise SpecError(f"{path}: no such spec file")
    if os.path.isdir(path):
        raise SpecError(f"{path}: is a directory, not a spec file")
    data = read_input(path, error=SpecError, limit=1 << 20)   # a regular file (a FIFO would block), <= 1 MiB
    try:
        return tomllib.loads(data.decode("utf-8"))
    except UnicodeDecodeError:
        raise SpecError(f"{path}: not valid TOML (not UTF-8 text)") from None
    except tomllib.TOMLDecodeError as exc:
        raise SpecError(f"{path}: not valid TOML ({exc})") from None
    except ValueError as exc:   # tomllib refuses an integer of more than 4,300 digits with a plain ValueError
        raise SpecError(f"{path}: not valid TOML (a number too large: {str(exc).split(';')[0]})") from None


def load_spec(path) -> MissionSpec:
    """Read and validate a mission spec; paths inside it are relative to the spec file."""
    path = os.fspath(path)
    raw = _read_toml(path)
    try:
        return _build(raw, base_dir=os.path.dirname(os.path.abspath(path)), source=path)
    except SpecError as exc:
        raise SpecError(f"{path}: {exc}") from None


# ----- networks of routes (plan-batch) -------------------------------------------------------------------
@dataclass(frozen=True)
class Station:
    name: str
    position: tuple[float, float]


@dataclass(frozen=True)
class Route:
    """One mission of a batch: its name (what its files are called), its end stations and its spec."""

    name: str
    origin: str
    destination: str
    spec: MissionSpec
    group: str = ""          # the network's name (or the mission's, for a spec of one route)


@dataclass(frozen=True)
class NetworkSection:
    pattern: str
    stations: tuple[Station, ...]
    hub: str | None = None
    one_way: bool = False


_NETWORK_KEYS = ("pattern", "hub", "one_way", "stations")
_STATION_KEYS = ("name", "position")


def _station_name(path: str, value: Any) -> str:
    if not isinstance(value, str) or not value or not all(c.isascii() and (c.isalnum() or c == "_")
                                                          for c in value):
        raise SpecError(f"{path}: expected a name of letters, digits and underscores, got {value!r}")
    return value


def _network(raw: Any) -> NetworkSection:
    if not isinstance(raw, dict):
        raise SpecError(f"network: expected a table, got {raw!r}")
    _check_keys("network", raw, _NETWORK_KEYS)
    if "pattern" not in raw:
        raise SpecError(f"network.pattern: missing (one of {', '.join(PATTERNS)})")
    pattern = _choice("network.pattern", raw["pattern"], PATTERNS)
    one_way = raw.get("one_way", False)
    if not isinstance(one_way, bool):
        raise SpecError(f"network.one_way: expected true or false, got {one_way!r}")
    table = raw.get("stations")
    if not isinstance(table, list) or len(table) < 2:
        raise SpecError(f"network.stations: expected a list of at least 2 stations "
                        f"({{name = \"...\", position = [lat, lon]}}), got {table!r}")
    stations, seen_names, seen_positions = [], {}, {}
    for i, st in enumerate(table):
        key = f"network.stations[{i}]"
        if not isinstance(st, dict):
            raise SpecError(f"{key}: expected a table {{name = \"...\", position = [lat, lon]}}, got {st!r}")
        _check_keys(key, st, _STATION_KEYS)
        for k in _STATION_KEYS:
            if k not in st:
                raise SpecError(f"{key}.{k}: missing")
        name = _station_name(f"{key}.name", st["name"])
        position = _latlon(f"{key}.position", st["position"])
        # File names are case-insensitive on some systems: Pass and pass would write one file.
        if name.lower() in seen_names:
            raise SpecError(f"{key}.name: {name!r} is already network.stations[{seen_names[name.lower()]}]")
        if position in seen_positions:
            raise SpecError(f"{key}.position: {list(position)} is already the position of station "
                            f"{seen_positions[position]!r}; a route needs two places")
        seen_names[name.lower()] = i
        seen_positions[position] = name
        stations.append(Station(name, position))
    hub = raw.get("hub")
    if pattern == "hub_and_spoke":
        if hub is None:
            raise SpecError("network.hub: missing (the name of the hub station)")
        if hub not in {s.name for s in stations}:
            raise SpecError(f"network.hub: {hub!r} is not a station (stations: "
                            f"{', '.join(s.name for s in stations)})")
    elif hub is not None:
        raise SpecError(f"network.hub: only for pattern = \"hub_and_spoke\", not {pattern!r}")
    return NetworkSection(pattern, tuple(stations), hub, one_way)


def network_pairs(net: NetworkSection) -> list[tuple[Station, Station]]:
    """The (origin, destination) station pairs the pattern asks for, in a fixed order."""
    st = net.stations
    if net.pattern == "all_pairs":
        return [(a, b) for i, a in enumerate(st) for j, b in enumerate(st)
                if i != j and (not net.one_way or i < j)]
    hub = next(s for s in st if s.name == net.hub)
    spokes = [s for s in st if s is not hub]
    return [(hub, s) for s in spokes] + ([] if net.one_way else [(s, hub) for s in spokes])


def route_name(origin: str, destination: str) -> str:
    return f"{origin}-to-{destination}"


def load_routes(path) -> tuple[Route, ...]:
    """The routes a spec file asks for: its one mission, or every route of a network spec."""
    path = os.fspath(path)
    raw = _read_toml(path)
    base_dir = os.path.dirname(os.path.abspath(path))
    try:
        if "network" not in raw:
            spec = _build(raw, base_dir=base_dir, source=path)
            return (Route(spec.mission.name, "", "", spec, spec.mission.name),)
        raw = dict(raw)
        net = _network(raw.pop("network"))
        mission = raw.get("mission")
        if not isinstance(mission, dict):
            raise SpecError("[mission]: missing section" if mission is None
                            else f"mission: expected a table, got {mission!r}")
        if "name" not in mission:
            raise SpecError("mission.name: missing (the network's name)")
        group = _text("mission.name", mission["name"])
        for key in ("launch", "landing"):
            if key in mission:
                raise SpecError(f"mission.{key}: a network's routes start and end at its stations; leave it out")
        routes = []
        for a, b in network_pairs(net):
            name = route_name(a.name, b.name)
            one = {**raw, "mission": {**mission, "name": name, "launch": list(a.position),
                                      "landing": list(b.position)}}
            routes.append(Route(name, a.name, b.name, _build(one, base_dir=base_dir, source=path), group))
        return tuple(routes)
    except SpecError as exc:
        raise SpecError(f"{path}: {exc}") from None
