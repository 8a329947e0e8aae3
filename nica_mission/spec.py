"""Mission spec: TOML in, frozen dataclasses out, every value checked with a message naming its key.

Sections and keys (``missions/north_tehran.toml`` is a complete example)::

    [mission]     name, dtm (relative to the spec file), launch = [lat, lon], landing = [lat, lon],
                  search_margin_m (optional: how far around the launch-landing box the path may roam)
    [vehicle]     type ("multirotor" | "fixed_wing"), cruise_speed_mps, climb_rate_mps, descent_rate_mps
    [constraints] clearance_m (S_d), max_turn_deg (theta_s), ceiling_amsl_m (A^L), takeoff_agl_m
    [planner]     algorithm, control_points, population, iterations, seed, max_evaluations (optional),
                  plus the chosen algorithm's own options (e.g. zeta0, alpha for NICA)
    [output]      frame ("terrain" | "amsl" | "relative"), autopilot ("ardupilot" | "px4"),
                  waypoint_tolerance_m

Unknown sections or keys are errors, not ignored: a typo must not silently fall back to a default.
"""

from __future__ import annotations

import dataclasses
import math
import os
import tomllib
from dataclasses import dataclass, field
from typing import Any

from .errors import SpecError

VEHICLE_TYPES = ("multirotor", "fixed_wing")
FRAMES = ("terrain", "amsl", "relative")
AUTOPILOTS = ("ardupilot", "px4")


@dataclass(frozen=True)
class MissionSection:
    name: str
    dtm: str
    launch: tuple[float, float]
    landing: tuple[float, float]
    search_margin_m: float | None = None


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


@dataclass(frozen=True)
class PlannerSection:
    algorithm: str = "nica"
    control_points: int = 6
    population: int = 100
    iterations: int = 200
    seed: int = 0
    max_evaluations: int | None = None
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
        return _build(raw, base_dir=None, source=self.source)


def _number(path: str, value: Any, *, positive=False, non_negative=False, integer=False, low=None, high=None):
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise SpecError(f"{path}: expected a number, got {value!r}")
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


_SECTIONS = ("mission", "vehicle", "constraints", "planner", "output")


def _check_keys(section: str, table: dict, allowed) -> None:
    for key in table:
        if key not in allowed:
            raise SpecError(f"{section}.{key}: unknown key (allowed: {', '.join(allowed)})")


def _build(raw: dict, *, base_dir: str | None, source: str) -> MissionSpec:
    for name in raw:
        if name not in _SECTIONS:
            raise SpecError(f"[{name}]: unknown section (allowed: {', '.join(_SECTIONS)})")
        if not isinstance(raw[name], dict):
            raise SpecError(f"{name}: expected a table, got {raw[name]!r}")
    if "mission" not in raw:
        raise SpecError("[mission]: missing section")
    m = dict(raw["mission"])
    _check_keys("mission", m, [f.name for f in dataclasses.fields(MissionSection)])
    for key in ("name", "dtm", "launch", "landing"):
        if key not in m:
            raise SpecError(f"mission.{key}: missing")
    dtm = _text("mission.dtm", m["dtm"])
    if base_dir is not None and not os.path.isabs(dtm):
        dtm = os.path.normpath(os.path.join(base_dir, dtm))
    margin = m.get("search_margin_m")
    mission = MissionSection(
        name=_text("mission.name", m["name"]), dtm=dtm,
        launch=_latlon("mission.launch", m["launch"]), landing=_latlon("mission.landing", m["landing"]),
        search_margin_m=None if margin is None else _number("mission.search_margin_m", margin, positive=True))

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
        clearance_m=_number("constraints.clearance_m", c.get("clearance_m", d.clearance_m), non_negative=True),
        max_turn_deg=_number("constraints.max_turn_deg", c.get("max_turn_deg", d.max_turn_deg),
                             positive=True, high=180),
        ceiling_amsl_m=_number("constraints.ceiling_amsl_m", c.get("ceiling_amsl_m", d.ceiling_amsl_m),
                               low=-500, high=20000),
        takeoff_agl_m=_number("constraints.takeoff_agl_m", c.get("takeoff_agl_m", d.takeoff_agl_m),
                              positive=True))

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
        iterations=_number("planner.iterations", p.get("iterations", d.iterations), integer=True, low=0),
        seed=_number("planner.seed", p.get("seed", d.seed), integer=True, low=0),
        max_evaluations=None if max_eval is None else _number("planner.max_evaluations", max_eval,
                                                              integer=True, low=1),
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
    if output.autopilot == "px4" and output.frame == "terrain":
        raise SpecError("output.frame: PX4 rejects terrain-frame items; use frame = \"amsl\" (or --frame amsl)")
    return MissionSpec(mission, vehicle, constraints, planner, output, source=source)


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
    return base + list(ALGORITHMS[algorithm].option_names())


def load_spec(path) -> MissionSpec:
    """Read and validate a mission spec; paths inside it are relative to the spec file."""
    path = os.fspath(path)
    try:
        with open(path, "rb") as fh:
            raw = tomllib.load(fh)
    except FileNotFoundError:
        raise SpecError(f"{path}: no such spec file") from None
    except IsADirectoryError:
        raise SpecError(f"{path}: is a directory, not a spec file") from None
    except tomllib.TOMLDecodeError as exc:
        raise SpecError(f"{path}: not valid TOML ({exc})") from None
    except UnicodeDecodeError:
        raise SpecError(f"{path}: not valid TOML (not UTF-8 text)") from None
    try:
        return _build(raw, base_dir=os.path.dirname(os.path.abspath(path)), source=path)
    except SpecError as exc:
        raise SpecError(f"{path}: {exc}") from None
