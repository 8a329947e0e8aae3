"""Re-check any mission (ours, QGC's, Mission Planner's) against a DTM and the vehicle's limits.

:func:`validate` walks the items as an autopilot flies them and returns a :class:`ValidationReport` whose
violations each carry the item seq, a position and a margin (negative = short by that much).

How a mission is flown here
---------------------------
* The vehicle starts on the ground at the plan's home. ``NAV_TAKEOFF`` (or ``NAV_VTOL_TAKEOFF``) climbs
  vertically there to the takeoff altitude; ArduPilot ignores the takeoff's latitude and longitude, PX4 (and
  a generic autopilot) then flies level to them. A mission whose first navigation item is not a takeoff
  climbs vertically at home to that item's altitude, and for ArduCopter it is a violation: Copter refuses to
  start AUTO on the ground without one ("Missing Takeoff Cmd", MAVLINK.md).
* Every leg is flown under the frame of the item it flies *to* (ArduPilot converts the leg's origin into the
  destination's frame): terrain frame = the AGL target interpolated between the leg's ends over the terrain;
  AMSL and relative frames = the straight 3-D line, checked against the conservative terrain query
  (:meth:`Terrain.leg_clearance`). Both through :func:`nica_mission.mission.flown_legs`, the planner's own
  check. Relative altitudes are above the plan's home altitude (``plannedHomePosition``, WPL line 0).
* ``NAV_LAND`` / ``NAV_VTOL_LAND`` fly level at the current altitude to the landing point (lat = lon = 0:
  land here), then descend vertically (Copter's and PX4's behaviour; a fixed wing's glide slope and flare
  are not modelled, which the report says).
* Loiters with a radius are checked over the whole circle: the highest terrain within the radius.
* ``DO_JUMP`` adds the leg from the jump back to its target; ``DO_CHANGE_SPEED`` sets the speed of the
  following legs. Commands that do not move the vehicle (camera, servo, ROI, conditions, ...) are skipped.
  Commands that move it in ways this model cannot follow (RTL, which flies at the autopilot's RTL altitude
  parameter; spline waypoints; DO_SET_HOME; guided or reposition commands) are ``unsupported`` violations:
  a gate must not pass what it did not check. A command number MAVLink does not define is a bad input.

Checks (``Violation.kind``)
---------------------------
``clearance`` (height above the conservative terrain below the limit; below 0 = into the terrain),
``outside`` (an item or a leg off the DTM or over nodata), ``ceiling``, ``turn`` (degrees, at interior
waypoints, as the planner measures it), ``climb`` / ``descent`` (the altitude change of a leg against
``rate / speed`` times its horizontal length: the margin is the metres the vehicle falls short), ``takeoff``,
``unsupported`` (command or frame the autopilot or this model cannot fly, e.g. the terrain frame on PX4).

Gradients are checked for fixed wings (which cannot slow down to keep a steep path) and, for any vehicle,
when the limits ask for it (``Limits.check_gradients``: the CLI sets it when a rate is given explicitly). A
multirotor slows its horizontal motion to hold a steep path, as the planner's objective assumes.

Tolerances
----------
Item altitudes are stored to the millimetre (rounded up by the mission writer), so the ceiling allows 1 mm
and turn angles 0.01 degree; clearance has no tolerance beyond float rounding.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from .errors import FormatError, TerrainError
from .mission import (MAV_FRAME_GLOBAL, MAV_FRAME_GLOBAL_RELATIVE_ALT, MAV_FRAME_GLOBAL_TERRAIN_ALT, Mission,
                      flown_legs)
from .terrain import Terrain

# The superseded _INT frames mean the same as their twins (MAVLINK.md).
_FRAME_KIND = {MAV_FRAME_GLOBAL: "amsl", 5: "amsl", MAV_FRAME_GLOBAL_RELATIVE_ALT: "relative", 6: "relative",
               MAV_FRAME_GLOBAL_TERRAIN_ALT: "terrain", 11: "terrain"}

CMD_WAYPOINT, CMD_LOITER_UNLIM, CMD_LOITER_TURNS, CMD_LOITER_TIME = 16, 17, 18, 19
CMD_LAND, CMD_TAKEOFF, CMD_LOITER_TO_ALT = 21, 22, 31
CMD_VTOL_TAKEOFF, CMD_VTOL_LAND, CMD_PAYLOAD_PLACE = 84, 85, 94
CMD_DO_JUMP, CMD_DO_CHANGE_SPEED = 177, 178
TAKEOFFS = {CMD_TAKEOFF, CMD_VTOL_TAKEOFF}
LANDINGS = {CMD_LAND, CMD_VTOL_LAND}
LOITERS = {CMD_LOITER_UNLIM, CMD_LOITER_TURNS, CMD_LOITER_TIME, CMD_LOITER_TO_ALT}
POSITIONED = {CMD_WAYPOINT, *LOITERS, *TAKEOFFS, *LANDINGS, CMD_PAYLOAD_PLACE}
# Commands that leave the flight path alone: waits, camera and gimbal, servos and relays, ROI, markers.
STILL = {
    93,                                  # NAV_DELAY (waits in place)
    112, 113, 114, 115,                  # CONDITION_DELAY / CHANGE_ALT / DISTANCE / YAW
    80, 181, 182, 183, 184, 187, 189,    # NAV_ROI, relays, servos, actuator, DO_LAND_START (a marker)
    195, 196, 197, 198, 200, 201, 202, 203, 204, 205, 206, 207, 211, 212, 214, 215, 216, 217, 218, 220,
    1000, 1001, 2000, 2001, 2003, 2500, 2501, 2510, 2511, 3000, 530, 531, 532, 42600,
}
# Commands that move the vehicle along a path this model does not follow.
UNSUPPORTED = {
    20: "RTL flies home at the autopilot's RTL altitude parameter, which the plan does not hold",
    82: "a spline waypoint's curve is not a straight leg",
    30: "NAV_CONTINUE_AND_CHANGE_ALT flies on an unmodelled heading",
    179: "DO_SET_HOME moves the reference of relative altitudes",
    186: "DO_CHANGE_ALTITUDE changes the altitude outside the items",
    192: "DO_REPOSITION moves the vehicle outside the items",
    92: "NAV_GUIDED_ENABLE hands the path to an external controller",
    176: "DO_SET_MODE may leave the mission",
}

_CEILING_TOL_M = 1e-3
_TURN_TOL_DEG = 1e-2
_CLEARANCE_TOL_M = 1e-6
_SAME_POINT_M = 0.01
# ArduPlane's default loiter radius (WP_LOITER_RAD) when an item leaves the radius at 0.
_PLANE_LOITER_RADIUS_M = 60.0


@dataclass(frozen=True)
class Limits:
    """What a mission must respect. ``None`` = not checked."""

    clearance_m: float = 0.0
    max_turn_deg: float | None = None
    ceiling_amsl_m: float | None = None
    climb_rate_mps: float | None = None
    descent_rate_mps: float | None = None
    speed_mps: float | None = None           # None: the plan's cruise (fixed wing) or hover speed
    vehicle_type: str | None = None          # None: the plan's
    check_gradients: bool | None = None      # None: fixed wings only

    @classmethod
    def from_spec(cls, spec, **overrides) -> "Limits":
        """The limits a mission spec plans for (what the planner's output must pass)."""
        c, v = spec.constraints, spec.vehicle
        base = dict(clearance_m=c.clearance_m, max_turn_deg=c.max_turn_deg, ceiling_amsl_m=c.ceiling_amsl_m,
                    climb_rate_mps=v.climb_rate_mps, descent_rate_mps=v.descent_rate_mps,
                    speed_mps=v.cruise_speed_mps, vehicle_type=v.type)
        base.update({k: val for k, val in overrides.items() if val is not None})
        return cls(**base)

    def to_dict(self) -> dict:
        return {k: getattr(self, k) for k in self.__dataclass_fields__}


@dataclass(frozen=True)
class Violation:
    """One problem: where (item ``seq``, position), what (``kind``) and by how much (``margin``, in ``unit``).

    ``margin`` is the slack to the limit, negative when violated (``None`` for yes/no problems). ``leg`` is the
    (from, to) item seqs when the problem lies on a leg; ``seq`` is then the end nearer to its worst point.
    """

    kind: str
    seq: int
    lat_deg: float | None
    lon_deg: float | None
    alt_amsl_m: float | None
    margin: float | None
    unit: str
    message: str
    leg: tuple[int, int] | None = None

    def to_dict(self) -> dict:
        d = {"kind": self.kind, "seq": self.seq, "lat_deg": _r(self.lat_deg, 7), "lon_deg": _r(self.lon_deg, 7),
             "alt_amsl_m": _r(self.alt_amsl_m, 2), "margin": _r(self.margin, 3), "unit": self.unit,
             "message": self.message}
        if self.leg is not None:
            d["leg"] = list(self.leg)
        return d

    def describe(self) -> str:
        where = ""
        if self.lat_deg is not None:
            where = f" at {self.lat_deg:.6f}, {self.lon_deg:.6f}"
            if self.alt_amsl_m is not None and math.isfinite(self.alt_amsl_m):
                where += f", {self.alt_amsl_m:.1f} m AMSL"
        margin = "" if self.margin is None else f" (margin {self.margin:+.{2 if self.unit == 'deg' else 1}f} " \
                                                  f"{self.unit})"
        return f"seq {self.seq}{where}: {self.kind}: {self.message}{margin}"


@dataclass(frozen=True)
class FlownPoint:
    """A point of the flown path: the vehicle is here at ``alt_amsl_m`` (``alt_agl_m`` above the DTM)."""

    seq: int
    lat_deg: float
    lon_deg: float
    alt_amsl_m: float
    alt_agl_m: float
    frame: str        # how the leg *into* this point is flown: "terrain", "amsl" or "relative"
    role: str         # "takeoff", "waypoint", "loiter", "land", "climb" (top of an implicit climb)


@dataclass(frozen=True)
class ValidationReport:
    """Result of :func:`validate`; ``ok`` when there is no violation."""

    violations: tuple[Violation, ...]
    notes: tuple[str, ...]
    limits: Limits
    home: tuple[float, float, float]
    paths: tuple[tuple[FlownPoint, ...], ...]     # the flown polylines (a new one after each landing)
    leg_clearance_m: tuple[np.ndarray, ...]       # per polyline, per leg
    touchdowns: tuple[FlownPoint, ...]
    n_items: int
    n_skipped: int
    min_clearance_m: float
    max_amsl_m: float
    max_turn_deg: float
    length_m: float
    autopilot: str = ""
    vehicle_type: str = ""
    extra: dict = field(default_factory=dict, compare=False)

    @property
    def ok(self) -> bool:
        return not self.violations

    @property
    def n_legs(self) -> int:
        return sum(max(0, len(p) - 1) for p in self.paths)

    def to_dict(self) -> dict:
        return {
            "ok": self.ok, "violations": [v.to_dict() for v in self.violations], "notes": list(self.notes),
            "limits": self.limits.to_dict(), "autopilot": self.autopilot, "vehicle_type": self.vehicle_type,
            "home": [_r(self.home[0], 7), _r(self.home[1], 7), _r(self.home[2], 3)],
            "items": self.n_items, "skipped_items": self.n_skipped, "legs": self.n_legs,
            "length_m": _r(self.length_m, 1), "min_clearance_m": _r(self.min_clearance_m, 2),
            "max_alt_amsl_m": _r(self.max_amsl_m, 2), "max_turn_deg": _r(self.max_turn_deg, 2),
        }


def _r(value, digits):
    if value is None:
        return None
    value = float(value)
    if not math.isfinite(value):
        return None
    return round(value, digits)


# ----- the walk ---------------------------------------------------------------------------------------------
class _Walk:
    """Turns items into flown points, collecting item-level violations and notes on the way."""

    def __init__(self, mission: Mission, terrain: Terrain, limits: Limits):
        self.m = mission
        self.t = terrain
        self.limits = limits
        self.vehicle = limits.vehicle_type or mission.vehicle_type
        self.violations: list[Violation] = []
        self.notes: list[str] = []
        self.paths: list[list[FlownPoint]] = []
        self.touchdowns: list[FlownPoint] = []
        self.jumps: list[tuple[FlownPoint, int, int]] = []   # (from point, target seq, jump item seq)
        self.first_point_of_seq: dict[int, tuple[int, int]] = {}
        self.loiters: list[tuple[FlownPoint, float, float]] = []   # (point, radius, lowest AMSL on it)
        self.speeds: dict[int, float] = {}   # path index of a point -> speed in force on the leg into it
        self.skipped = 0
        self.cur: FlownPoint | None = None   # None: on the ground
        self.speed = None

    def ground(self, lat, lon) -> float:
        return float(self.t.height_at_latlon(lat, lon))

    def add(self, p: FlownPoint) -> None:
        if self.cur is None or not self.paths or self.paths[-1] is None:
            self.paths.append([])
        path = self.paths[-1]
        self.first_point_of_seq.setdefault(p.seq, (len(self.paths) - 1, len(path)))
        path.append(p)
        self.speeds[id(p)] = self.speed
        self.cur = p

    def point(self, seq, lat, lon, frame_kind, z, role, *, frame_for_leg=None) -> FlownPoint:
        g = self.ground(lat, lon)
        home_alt = self.m.home[2]
        if frame_kind == "terrain":
            agl, amsl = z, g + z
        elif frame_kind == "relative":
            amsl = home_alt + z
            agl = amsl - g
        else:
            amsl = z
            agl = z - g
        return FlownPoint(seq, lat, lon, float(amsl), float(agl), frame_for_leg or frame_kind, role)

    def level_point(self, seq, lat, lon, role) -> FlownPoint:
        """A point flown to at the current altitude (landing transit): a constant-AMSL straight leg."""
        amsl = self.cur.alt_amsl_m
        return FlownPoint(seq, lat, lon, amsl, amsl - self.ground(lat, lon), "amsl", role)

    def violation(self, kind, seq, p: FlownPoint | None, margin, unit, message) -> None:
        if p is None:
            self.violations.append(Violation(kind, seq, None, None, None, margin, unit, message))
        else:
            self.violations.append(Violation(kind, seq, p.lat_deg, p.lon_deg, p.alt_amsl_m, margin, unit,
                                             message))

    def run(self) -> None:
        m = self.m
        items = m.mission_items
        home_lat, home_lon, _ = m.home
        copter_ardupilot = m.autopilot == "ardupilot" and self.vehicle == "multirotor"
        self.speed = self.limits.speed_mps or (m.cruise_speed_mps if self.vehicle == "fixed_wing"
                                               else m.hover_speed_mps)
        seen_nav = False
        for it in items:
            cmd = it.command
            if cmd == CMD_DO_CHANGE_SPEED:
                # speed types 0/1 are horizontal; 2/3 (climb, descent) leave the horizontal speed alone
                if it.param2 > 0 and it.param1 in (0.0, 1.0) and self.limits.speed_mps is None:
                    self.speed = float(it.param2)
                continue
            if cmd == CMD_DO_JUMP:
                if it.param2 != 0 and self.cur is not None:
                    self.jumps.append((self.cur, int(it.param1), it.seq))
                    if it.param2 < 0:
                        self.notes.append(f"seq {it.seq}: DO_JUMP repeats forever; the mission never ends")
                continue
            if cmd in STILL:
                self.skipped += 1
                continue
            if cmd not in POSITIONED:
                reason = UNSUPPORTED.get(cmd)
                if reason is None:
                    name = _command_name(cmd)
                    if name is None:
                        raise FormatError(f"item seq {it.seq}: unknown command {cmd} (not a MAVLink MAV_CMD)")
                    reason = f"{name} is not modelled: its effect on the flight path is unknown"
                self.violation("unsupported", it.seq, self.cur, None, "", reason)
                continue
            kind = _FRAME_KIND.get(it.frame)
            if kind is None:
                self.violation("unsupported", it.seq, None, None, "",
                               f"frame {it.frame} is not a global frame: its position cannot be placed")
                continue
            if kind == "relative" and home_lat == 0 and home_lon == 0:
                raise FormatError(f"item seq {it.seq}: relative-frame altitudes need the plan's home altitude, "
                                  "and the plan has no home position (0, 0)")
            if kind == "terrain" and m.autopilot == "px4":
                self.violation("unsupported", it.seq, None, None, "",
                               "PX4 rejects terrain-frame items (MAV_MISSION_UNSUPPORTED_FRAME)")
            here = it.x == 0 and it.y == 0   # lat = lon = 0: ArduPilot's "at the current position"
            lat, lon = (it.lat_deg, it.lon_deg)
            if cmd in TAKEOFFS:
                self._takeoff(it, kind, lat, lon, here)
                seen_nav = True
                continue
            if self.cur is None:
                if not seen_nav and copter_ardupilot:
                    self.violation("takeoff", it.seq, None, None, "",
                                   "the first navigation item is not NAV_TAKEOFF: ArduCopter refuses to start "
                                   "the mission on the ground (\"Missing Takeoff Cmd\")")
                elif seen_nav:
                    self.notes.append(f"seq {it.seq}: flies on after a landing without a new takeoff")
                # Climb vertically at home (or where the vehicle landed) to the item's altitude.
                base = self.touchdowns[-1] if self.touchdowns else None
                blat, blon = (base.lat_deg, base.lon_deg) if base else (home_lat, home_lon)
                self.add(self.point(it.seq, blat, blon, kind, it.z, "climb"))
            seen_nav = True
            if here:
                lat, lon = self.cur.lat_deg, self.cur.lon_deg
            if cmd in LANDINGS or cmd == CMD_PAYLOAD_PLACE:
                p = self.level_point(it.seq, lat, lon, "land" if cmd in LANDINGS else "waypoint")
                self.add(p)
                if cmd in LANDINGS:
                    g = self.ground(lat, lon)
                    self.touchdowns.append(FlownPoint(it.seq, lat, lon, g, 0.0, "amsl", "touchdown"))
                    self.cur = None
                continue
            p = self.point(it.seq, lat, lon, kind, it.z, "loiter" if cmd in LOITERS else "waypoint")
            prev = self.cur
            self.add(p)
            if cmd in LOITERS:
                self._loiter(it, p, prev)
        if self.cur is not None:
            self.notes.append("the mission ends in flight (no NAV_LAND): what the vehicle does next is not checked")
        if self.vehicle == "fixed_wing" and self.touchdowns:
            self.notes.append("fixed-wing landing approach (glide slope, flare) is not modelled: the descent is "
                              "checked as vertical at the landing point")

    def _takeoff(self, it, kind, lat, lon, here) -> None:
        m = self.m
        if self.cur is not None:  # already flying: a climb (or descent) where it is
            self.add(self.point(it.seq, self.cur.lat_deg, self.cur.lon_deg, kind, it.z, "takeoff"))
            return
        base = self.touchdowns[-1] if self.touchdowns else None
        blat, blon = (base.lat_deg, base.lon_deg) if base else (m.home[0], m.home[1])
        top = self.point(it.seq, blat, blon, kind, it.z, "takeoff")
        if math.isfinite(top.alt_agl_m) and top.alt_agl_m <= 0:
            self.violation("takeoff", it.seq, top, top.alt_agl_m, "m",
                           f"the takeoff altitude is {-top.alt_agl_m:.1f} m below the ground at the launch")
        self.add(top)
        moves = m.autopilot != "ardupilot" and not here and (abs(lat - blat) > 1e-7 or abs(lon - blon) > 1e-7)
        if moves:  # PX4 flies level to the takeoff position once up
            self.add(self.point(it.seq, lat, lon, kind, it.z, "takeoff"))

    def _loiter(self, it, p: FlownPoint, prev: FlownPoint | None) -> None:
        if it.command == CMD_LOITER_TURNS:
            radius = abs(it.param3)
        elif it.command == CMD_LOITER_TO_ALT:
            radius = abs(it.param2)
        else:
            radius = abs(it.param3)
        if self.vehicle != "fixed_wing" and it.command != CMD_LOITER_TURNS:
            radius = 0.0  # a multirotor holds position for LOITER_UNLIM / TIME / TO_ALT
        if self.vehicle == "fixed_wing" and radius == 0:
            radius = _PLANE_LOITER_RADIUS_M
            self.notes.append(f"seq {it.seq}: loiter radius 0 read as ArduPlane's default WP_LOITER_RAD "
                              f"{_PLANE_LOITER_RADIUS_M:g} m")
        if radius > 0:
            low = p.alt_amsl_m if prev is None or it.command != CMD_LOITER_TO_ALT else \
                min(p.alt_amsl_m, prev.alt_amsl_m)
            self.loiters.append((p, radius, low))


_COMMAND_NAMES = None


def _command_name(cmd: int) -> str | None:
    """MAVLink's name of a command (ArduPilot's dialect, a superset of common), or None if it has none."""
    global _COMMAND_NAMES
    if _COMMAND_NAMES is None:
        try:  # only reached for commands outside the tables above: keep pymavlink off the fast path
            from pymavlink.dialects.v20 import ardupilotmega
            _COMMAND_NAMES = {k: v.name.replace("MAV_CMD_", "") for k, v in ardupilotmega.enums["MAV_CMD"].items()
                              if not v.name.endswith("ENUM_END")}
        except Exception:  # pragma: no cover - pymavlink is a dependency
            _COMMAND_NAMES = {}
    return _COMMAND_NAMES.get(cmd)


# ----- the checks -------------------------------------------------------------------------------------------
def validate(mission: Mission, terrain: Terrain, limits: Limits | None = None) -> ValidationReport:
    """Check every flown leg, takeoff, landing, turn, ceiling and gradient of ``mission`` over ``terrain``.

    Raises :class:`FormatError` for a mission that cannot be flown at all (no items, an unknown command,
    relative altitudes without a home) and :class:`TerrainError` when the DTM covers none of the mission.
    """
    limits = limits or Limits()
    items = mission.mission_items
    if not items:
        raise FormatError("the mission has no items (besides the home position)")
    _check_coverage(mission, terrain)
    walk = _Walk(mission, terrain, limits)
    walk.run()
    viol = walk.violations
    notes = walk.notes
    home_lat, home_lon, home_alt = mission.home
    if not (home_lat == 0 and home_lon == 0):
        g = walk.ground(home_lat, home_lon)
        if not math.isfinite(g):
            viol.append(Violation("outside", 0, home_lat, home_lon, home_alt, None, "",
                                  "the home position is outside the DTM"))
        elif abs(g - home_alt) > 10.0:
            notes.append(f"the plan's home altitude {home_alt:.1f} m AMSL differs from the DTM there "
                         f"({g:.1f} m) by {home_alt - g:+.1f} m; relative altitudes are taken from the plan's")

    paths = [tuple(p) for p in walk.paths if p]
    clear_all: list[np.ndarray] = []
    min_clear, max_amsl, max_turn, length = math.inf, -math.inf, 0.0, 0.0
    for path in paths:
        for p in path:
            if not math.isfinite(p.alt_agl_m):
                viol.append(Violation("outside", p.seq, p.lat_deg, p.lon_deg, None, None, "",
                                      "the position is outside the DTM (or over nodata)"))
        res = _check_path(path, terrain, limits, walk, viol)
        clear_all.append(res["clearance"])
        min_clear = min(min_clear, res["min_clearance"])
        max_amsl = max(max_amsl, res["max_amsl"])
        max_turn = max(max_turn, res["max_turn"])
        length += res["length"]
    for src, target, jseq in walk.jumps:
        loc = walk.first_point_of_seq.get(target)
        if loc is None:
            following = [s for s in walk.first_point_of_seq if s >= target]
            loc = walk.first_point_of_seq[min(following)] if following else None
        if loc is None:
            viol.append(Violation("unsupported", jseq, src.lat_deg, src.lon_deg, src.alt_amsl_m, None, "",
                                  f"DO_JUMP to seq {target}, which is not a positioned item of the mission"))
            continue
        dst = walk.paths[loc[0]][loc[1]]
        res = _check_path((src, dst), terrain, limits, walk, viol, turns=False)
        min_clear = min(min_clear, res["min_clearance"])
        max_amsl = max(max_amsl, res["max_amsl"])
    for p, radius, low in walk.loiters:
        _check_loiter(p, radius, low, terrain, limits, viol)
    for p in walk.touchdowns:
        if not math.isfinite(p.alt_amsl_m):
            viol.append(Violation("outside", p.seq, p.lat_deg, p.lon_deg, None, None, "",
                                  "the landing point is outside the DTM"))
    if not paths:
        notes.append("the mission has no navigation item with a position: nothing is flown")
    viol.sort(key=lambda v: (v.seq, v.kind))
    return ValidationReport(
        violations=tuple(_dedupe(viol)), notes=tuple(notes), limits=limits, home=tuple(mission.home),
        paths=tuple(paths), leg_clearance_m=tuple(clear_all), touchdowns=tuple(walk.touchdowns),
        n_items=len(items), n_skipped=walk.skipped, min_clearance_m=min_clear, max_amsl_m=max_amsl,
        max_turn_deg=max_turn, length_m=length, autopilot=mission.autopilot, vehicle_type=walk.vehicle)


def _dedupe(viol):
    seen, out = set(), []
    for v in viol:
        key = (v.kind, v.seq, v.leg, v.message)
        if key not in seen:
            seen.add(key)
            out.append(v)
    return out


def _check_coverage(mission: Mission, terrain: Terrain) -> None:
    """A DTM that holds none of the mission's positions is the wrong DTM: a bad input, not a violation."""
    lat = [it.lat_deg for it in mission.mission_items if it.command in POSITIONED and it.frame in _FRAME_KIND
           and not (it.x == 0 and it.y == 0)]
    lon = [it.lon_deg for it in mission.mission_items if it.command in POSITIONED and it.frame in _FRAME_KIND
           and not (it.x == 0 and it.y == 0)]
    if not (mission.home[0] == 0 and mission.home[1] == 0):
        lat.append(mission.home[0])
        lon.append(mission.home[1])
    if not lat:
        return
    g = terrain.height_at_latlon(np.array(lat), np.array(lon))
    if not np.any(np.isfinite(g)):
        raise TerrainError(f"{terrain.path or 'the DTM'}: does not cover the mission (none of its {len(lat)} "
                           f"positions, around {np.mean(lat):.4f}, {np.mean(lon):.4f}, lies on the DTM)")


def _drop_repeats(path):
    """Consecutive points closer than 1 cm: one point (a zero-length leg would hide the turn around it)."""
    out = [path[0]]
    for p in path[1:]:
        q = out[-1]
        if _dist_m(q, p) < _SAME_POINT_M and abs(q.alt_amsl_m - p.alt_amsl_m) < _SAME_POINT_M:
            continue
        out.append(p)
    return out


def _dist_m(a: FlownPoint, b: FlownPoint) -> float:
    # Legs are short next to the Earth: an equirectangular distance is exact enough to find repeats.
    k = math.cos(math.radians((a.lat_deg + b.lat_deg) / 2))
    return 111_320.0 * math.hypot(a.lat_deg - b.lat_deg, (a.lon_deg - b.lon_deg) * k)


def _leg_class(frame: str) -> str:
    return "terrain" if frame == "terrain" else "amsl"


def _check_path(path, terrain: Terrain, limits: Limits, walk: _Walk, viol: list, *, turns: bool = True) -> dict:
    pts = _drop_repeats(list(path))
    out = {"clearance": np.zeros(0), "min_clearance": math.inf, "max_amsl": -math.inf, "max_turn": 0.0,
           "length": 0.0}
    if len(pts) < 2:
        if not pts:
            return out
        # Everything flown at one spot (take off, hover, land): a zero-length leg checks the spot itself.
        pts = [pts[0], pts[0]]
    lat = np.array([p.lat_deg for p in pts])
    lon = np.array([p.lon_deg for p in pts])
    amsl = np.array([p.alt_amsl_m for p in pts])
    agl = np.array([p.alt_agl_m for p in pts])
    cls = [_leg_class(p.frame) for p in pts[1:]]
    n_legs = len(pts) - 1
    clearance = np.empty(n_legs)
    max_leg_amsl = np.empty(n_legs)
    turn = np.zeros(max(0, len(pts) - 2))
    # Runs of legs flown the same way go through flown_legs together (its turns are per frame).
    start = 0
    while start < n_legs:
        end = start
        while end + 1 < n_legs and cls[end + 1] == cls[start]:
            end += 1
        sl = slice(start, end + 2)
        rep = flown_legs(terrain, lat[sl], lon[sl], np.nan_to_num(amsl[sl], nan=-1e9),
                         np.nan_to_num(agl[sl], nan=-1e9), cls[start])
        clearance[start:end + 1] = rep.clearance_m
        max_leg_amsl[start:end + 1] = rep.max_amsl_m
        if rep.turn_deg.size:
            turn[start:end] = rep.turn_deg
        start = end + 1
    x, y = terrain.local_from_latlon(lat, lon)
    xyz = np.column_stack([x, y, amsl])
    # Turns where the way of flying changes: in 3-D (flown_legs covers the turns inside each run).
    from .trajectory import turn_angles_deg

    for k in range(1, len(pts) - 1):
        if cls[k - 1] != cls[k]:
            turn[k - 1] = float(turn_angles_deg(xyz[k - 1:k + 2])[0])
    horiz = np.hypot(np.diff(x), np.diff(y))
    out["length"] = float(np.hypot(horiz, np.diff(amsl)).sum())
    finite = np.isfinite(clearance)
    out["clearance"] = clearance
    out["min_clearance"] = float(clearance[finite].min()) if finite.any() else -math.inf
    out["max_amsl"] = float(np.nanmax(max_leg_amsl[finite])) if finite.any() else -math.inf

    for k in range(n_legs):
        a, b = pts[k], pts[k + 1]
        leg = (a.seq, b.seq)
        if not finite[k]:
            p = b if not math.isfinite(b.alt_agl_m) else a
            viol.append(Violation("outside", b.seq, p.lat_deg, p.lon_deg, None, None, "",
                                  f"the leg from seq {a.seq} to seq {b.seq} leaves the DTM", leg))
            continue
        if clearance[k] < limits.clearance_m - _CLEARANCE_TOL_M:
            t = _worst_t(terrain, a, b, cls[k])
            under = clearance[k] < 0
            msg = (f"{-clearance[k]:.1f} m into the terrain" if under else
                   f"clearance {clearance[k]:.1f} m is below the {limits.clearance_m:g} m limit")
            msg += f" on the leg {a.seq}->{b.seq} ({'terrain-following' if cls[k] == 'terrain' else 'straight'})"
            viol.append(_at(terrain, a, b, t, "clearance", clearance[k] - limits.clearance_m, "m", msg, leg))
        if limits.ceiling_amsl_m is not None and max_leg_amsl[k] > limits.ceiling_amsl_m + _CEILING_TOL_M:
            t = _highest_t(terrain, a, b, cls[k])
            viol.append(_at(terrain, a, b, t, "ceiling", limits.ceiling_amsl_m - max_leg_amsl[k], "m",
                            f"reaches {max_leg_amsl[k]:.1f} m AMSL on the leg {a.seq}->{b.seq}, above the "
                            f"ceiling {limits.ceiling_amsl_m:g} m", leg))
    if turns and limits.max_turn_deg is not None:
        for k, ang in enumerate(turn):
            if ang > limits.max_turn_deg + _TURN_TOL_DEG:
                p = pts[k + 1]
                viol.append(Violation("turn", p.seq, p.lat_deg, p.lon_deg, p.alt_amsl_m,
                                      limits.max_turn_deg - float(ang), "deg",
                                      f"turns {ang:.1f} deg, more than the {limits.max_turn_deg:g} deg limit",
                                      (pts[k].seq, pts[k + 2].seq)))
    out["max_turn"] = float(turn.max()) if turn.size else 0.0
    _check_gradients(pts, cls, horiz, terrain, limits, walk, viol)
    return out


def _at(terrain: Terrain, a: FlownPoint, b: FlownPoint, t: float, kind, margin, unit, message, leg) -> Violation:
    lat = a.lat_deg + (b.lat_deg - a.lat_deg) * t
    lon = a.lon_deg + (b.lon_deg - a.lon_deg) * t
    if _leg_class(b.frame) == "terrain":
        alt = float(terrain.height_at_latlon(lat, lon)) + a.alt_agl_m + (b.alt_agl_m - a.alt_agl_m) * t
        alt = alt if math.isfinite(alt) else None
    else:
        alt = a.alt_amsl_m + (b.alt_amsl_m - a.alt_amsl_m) * t
    seq = a.seq if t < 0.5 else b.seq
    return Violation(kind, seq, float(lat), float(lon), None if alt is None else float(alt), float(margin), unit,
                     message, leg)


def _worst_t(terrain: Terrain, a: FlownPoint, b: FlownPoint, cls: str) -> float:
    """Where on a failing leg the clearance is smallest (flown_legs gives only the figure)."""
    if cls == "terrain":
        return 0.0 if a.alt_agl_m <= b.alt_agl_m else 1.0
    u, v = terrain.pixel_from_latlon(np.array([a.lat_deg, b.lat_deg]), np.array([a.lon_deg, b.lon_deg]))
    _, t, _ = terrain.leg_clearance(u[0], v[0], a.alt_amsl_m, u[1], v[1], b.alt_amsl_m)
    return float(t[0])


def _highest_t(terrain: Terrain, a: FlownPoint, b: FlownPoint, cls: str) -> float:
    if cls != "terrain":
        return 0.0 if a.alt_amsl_m >= b.alt_amsl_m else 1.0
    u, v = terrain.pixel_from_latlon(np.array([a.lat_deg, b.lat_deg]), np.array([a.lon_deg, b.lon_deg]))
    _, t, _ = terrain.leg_clearance(u[0], v[0], 0.0, u[1], v[1], 0.0)
    return float(t[0])


def _check_gradients(pts, cls, horiz, terrain: Terrain, limits: Limits, walk: _Walk, viol: list) -> None:
    check = limits.check_gradients
    if check is None:
        check = walk.vehicle == "fixed_wing"
    if not check or (limits.climb_rate_mps is None and limits.descent_rate_mps is None):
        return
    for k in range(len(pts) - 1):
        a, b = pts[k], pts[k + 1]
        if b.role in ("takeoff", "climb", "land") and horiz[k] < _SAME_POINT_M:
            continue  # the vertical climb of a takeoff and the descent of a landing are vertical by design
        speed = walk.speeds.get(id(b)) or limits.speed_mps
        if not speed or not (math.isfinite(a.alt_agl_m) and math.isfinite(b.alt_agl_m)):
            continue
        rise, fall = _leg_rise_fall(terrain, a, b, cls[k], horiz[k])
        for rate, change, kind in ((limits.climb_rate_mps, rise, "climb"), (limits.descent_rate_mps, fall, "descent")):
            if rate is None or change <= 0:
                continue
            can = horiz[k] * rate / speed
            if change > can + _CEILING_TOL_M:
                word = "climbs" if kind == "climb" else "descends"
                viol.append(_at(terrain, a, b, 0.5, kind, can - change, "m",
                                f"{word} {change:.1f} m over {horiz[k]:.0f} m on the leg {a.seq}->{b.seq}; at "
                                f"{speed:g} m/s and {rate:g} m/s the vehicle manages {can:.1f} m", (a.seq, b.seq)))


def _leg_rise_fall(terrain: Terrain, a: FlownPoint, b: FlownPoint, cls: str, horiz: float) -> tuple[float, float]:
    """Largest altitude gain and loss the vehicle must make along the leg, each at the steepest stretch,
    expressed over the whole leg (metres over ``horiz``)."""
    dz = b.alt_amsl_m - a.alt_amsl_m
    if cls != "terrain" or horiz <= 0:
        return max(dz, 0.0), max(-dz, 0.0)
    # Terrain following: the flown altitude is terrain + interpolated AGL; its steepest slope over the leg,
    # sampled at half a DTM cell, times the leg's length.
    n = max(2, int(math.ceil(horiz / (0.5 * terrain.cell_size_m))) + 1)
    s = np.linspace(0.0, 1.0, n)
    lat = a.lat_deg + (b.lat_deg - a.lat_deg) * s
    lon = a.lon_deg + (b.lon_deg - a.lon_deg) * s
    z = terrain.height_at_latlon(lat, lon) + a.alt_agl_m + (b.alt_agl_m - a.alt_agl_m) * s
    slope = np.diff(z) / (horiz / (n - 1))
    return max(float(slope.max()) * horiz, 0.0), max(float(-slope.min()) * horiz, 0.0)


def _check_loiter(p: FlownPoint, radius: float, low_amsl: float, terrain: Terrain, limits: Limits,
                  viol: list) -> None:
    """The highest terrain anywhere within the loiter radius, against the loiter's lowest altitude."""
    top = disc_max_terrain(terrain, p.lat_deg, p.lon_deg, radius)
    if not math.isfinite(top):
        viol.append(Violation("outside", p.seq, p.lat_deg, p.lon_deg, p.alt_amsl_m, None, "",
                              f"the loiter circle (radius {radius:g} m) leaves the DTM"))
        return
    if p.frame == "terrain":
        clearance = p.alt_agl_m
        highest = top + p.alt_agl_m
    else:
        clearance = low_amsl - top
        highest = p.alt_amsl_m
    if clearance < limits.clearance_m - _CLEARANCE_TOL_M:
        viol.append(Violation("clearance", p.seq, p.lat_deg, p.lon_deg, low_amsl, clearance - limits.clearance_m,
                              "m", f"clearance {clearance:.1f} m over the loiter circle (radius {radius:g} m) is "
                                   f"below the {limits.clearance_m:g} m limit"))
    if limits.ceiling_amsl_m is not None and highest > limits.ceiling_amsl_m + _CEILING_TOL_M:
        viol.append(Violation("ceiling", p.seq, p.lat_deg, p.lon_deg, highest, limits.ceiling_amsl_m - highest,
                              "m", f"the loiter circle reaches {highest:.1f} m AMSL, above the ceiling "
                                   f"{limits.ceiling_amsl_m:g} m"))


def disc_max_terrain(terrain: Terrain, lat_deg: float, lon_deg: float, radius_m: float) -> float:
    """Conservative highest terrain within ``radius_m`` of a point: every quad of the disc's bounding box,
    scanned with the conservative leg query along rows half a pixel apart."""
    x, y = terrain.local_from_latlon(lat_deg, lon_deg)
    ang = np.linspace(0.0, 2 * np.pi, 33)
    r = radius_m + terrain.cell_size_m  # a cell more: the box is drawn through sampled rim points
    u, v = terrain.pixel_from_local(float(x) + r * np.cos(ang), float(y) + r * np.sin(ang))
    u0, u1, v0, v1 = float(np.min(u)), float(np.max(u)), float(np.min(v)), float(np.max(v))
    rows = np.arange(v0, v1 + 0.5, 0.5)
    clearance, _, _ = terrain.leg_clearance(u0, rows, 0.0, u1, rows, 0.0)
    return float(-clearance.min())
