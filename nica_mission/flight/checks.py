"""The one gate: the flown path of a mission against a DTM and the vehicle's limits.

:func:`validate` flies the mission through :func:`nica_mission.flight.model.fly` and checks every flown leg
with :func:`nica_mission.flight.legs.evaluate`; the planner's output, ``follow``'s output and any user's plan
pass through it alike, and the figures ``plan``, ``validate`` and ``follow`` print come from it.

Checks (``Violation.kind``)
---------------------------
``clearance`` (height above the conservative terrain -- the highest corner of the DTM quad under the vehicle
-- below the limit, along the whole flown path, in every frame; below 0 = into the terrain; an ArduPilot
terrain-frame leg flies over the ground the vehicle holds, its AP_Terrain grid: :func:`.model.ground_grid_m`),
``outside`` (an item or a leg off the DTM or over nodata, or, over ArduPilot's grid, a leg whose grid cell
reaches off it), ``ceiling`` (the highest flown altitude; an ArduCopter's terrain-frame legs at their target
plus the terrain offset's overshoot over falling terrain: :func:`nica_mission.flight.legs.terrain_offset_bounds_m`,
as their clearance is at the target less its lag), ``turn`` (degrees, at
interior points: horizontal between terrain-following legs, 3-D otherwise, as the planner measures it),
``climb`` / ``descent`` (the steepest altitude change of a leg against ``rate / speed`` times its horizontal
length: the margin is the metres the vehicle falls short), ``takeoff``, ``unsupported`` (a command or frame
the autopilot or this model cannot fly), ``max_agl`` (the flown height above the *lowest* corner of the DTM
quad under the vehicle, the lowest plausible terrain, above the band's upper edge ``Limits.max_agl_m``: exact per
quad piece like the clearance, with the overshoot as the ceiling), ``endurance`` (the flight time plus ``reserve_s`` beyond ``max_flight_time_s``),
``via`` (a via point not passed within ``TOLERANCE.via_m``, in order, or held there shorter than asked),
``fence`` (a flown leg or loiter circle leaving an inclusion zone or
entering an exclusion zone of the mission's geofence, or a rally point outside it: :mod:`.geofence`; and,
given ``Limits.airspace`` (a spec's ``[airspace]``), a flown leg, loiter or vertical takeoff/landing within
the buffer of a no-fly zone, through a no-fly volume between its floor and ceiling, or within the buffer of
the operating area's edge: :func:`nica_mission.airspace.airspace_violations`).

Gradients are checked for fixed wings (which cannot slow down to keep a steep path) and, for any vehicle,
when the limits ask for it (``Limits.check_gradients``). A multirotor slows its horizontal motion to hold a
steep path, as the planner's objective assumes and the flight time charges.

Tolerance policy (:data:`TOLERANCE`, the only one)
--------------------------------------------------
Item altitudes are stored to the millimetre, rounded up by the mission writer, so the ceiling and the
gradients allow 1 mm; turn angles 0.01 degree (the 1e-7 degree position grid turns a leg by less); clearance
allows 1e-6 m of float round-off and nothing else.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from ..errors import FormatError, SpecError, TerrainError
from ..terrain import Terrain
from ..trajectory import turn_angles_deg
from . import legs as lg
from .model import FlownPath, FlownPoint, fly, landing_time_s, legs_of, takeoff_time_s


@dataclass(frozen=True)
class Tolerance:
    clearance_m: float = 1e-6
    altitude_m: float = 1e-3
    turn_deg: float = 1e-2
    same_point_m: float = 0.01
    via_m: float = 0.5        # a via point is passed when the flown path comes this close (1e-7 deg is ~1 cm)
    time_s: float = 1e-6


TOLERANCE = Tolerance()


def _positive(name: str, value, *, allow_zero: bool = False) -> None:
    if value is None:
        return
    ok = isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value) and (
        value >= 0 if allow_zero else value > 0)
    if not ok:
        raise SpecError(f"{name}: must be a {'non-negative' if allow_zero else 'positive'} finite number, "
                        f"got {value!r}")


#: The largest clearance S_d any command takes, metres: no vehicle these missions are for flies 10 km above the
#: ground (Everest is 8,849 m; a multirotor's ceiling is a few km), and a larger value is a typo (1e9) that
#: would write waypoints at absurd altitudes.
MAX_CLEARANCE_M = 10_000.0


@dataclass(frozen=True)
class Limits:
    """What a mission must respect, for every command (from a spec or from flags). ``None`` = not checked."""

    clearance_m: float = 0.0
    max_turn_deg: float | None = None
    ceiling_amsl_m: float | None = None
    climb_rate_mps: float | None = None
    descent_rate_mps: float | None = None
    speed_mps: float | None = None           # None: the plan's (DO_CHANGE_SPEED, cruise or hover speed)
    vehicle_type: str | None = None          # None: the plan's
    check_gradients: bool | None = None      # None: fixed wings only
    airspace: object | None = None           # nica_mission.airspace.Airspace: no-fly zones, with buffer
    max_agl_m: float | None = None           # the band's upper edge, over the lowest quad corner
    max_flight_time_s: float | None = None   # the endurance, of which reserve_s must be left at landing
    reserve_s: float = 0.0
    via: tuple = ()                          # ((lat_deg, lon_deg, hold_s), ...) passed in this order

    def __post_init__(self):
        _positive("clearance_m", self.clearance_m, allow_zero=True)
        if self.clearance_m > MAX_CLEARANCE_M:
            raise SpecError(f"clearance_m: at most {MAX_CLEARANCE_M:,.0f} m above the terrain, got {self.clearance_m:g}")
        _positive("reserve_s", self.reserve_s, allow_zero=True)
        for name in ("max_turn_deg", "climb_rate_mps", "descent_rate_mps", "speed_mps", "max_agl_m",
                     "max_flight_time_s"):
            _positive(name, getattr(self, name))
        if self.ceiling_amsl_m is not None and not math.isfinite(self.ceiling_amsl_m):
            raise SpecError(f"ceiling_amsl_m: must be a finite number of metres AMSL, got {self.ceiling_amsl_m!r}")

    @classmethod
    def from_spec(cls, spec, **overrides) -> "Limits":
        """The limits a mission spec plans for (what the planner's output must pass)."""
        c, v = spec.constraints, spec.vehicle
        base = dict(clearance_m=c.clearance_m, max_turn_deg=c.max_turn_deg, ceiling_amsl_m=c.ceiling_amsl_m,
                    climb_rate_mps=v.climb_rate_mps, descent_rate_mps=v.descent_rate_mps,
                    speed_mps=v.cruise_speed_mps, vehicle_type=v.type, max_agl_m=c.max_agl_m,
                    max_flight_time_s=c.max_flight_time_s, reserve_s=c.reserve_s,
                    via=tuple((*p.position, p.loiter_s) for p in spec.mission.via),
                    airspace=None if spec.airspace.empty else spec.airspace)
        base.update({k: val for k, val in overrides.items() if val is not None})
        return cls(**base)

    @property
    def climb_gradient(self) -> float | None:
        """Steepest climb the vehicle holds at its speed (rise over horizontal run)."""
        return None if self.climb_rate_mps is None or not self.speed_mps else self.climb_rate_mps / self.speed_mps

    @property
    def descent_gradient(self) -> float | None:
        return None if self.descent_rate_mps is None or not self.speed_mps else \
            self.descent_rate_mps / self.speed_mps

    def to_dict(self) -> dict:
        out = {k: [list(p) for p in v] if k == "via" else v
               for k, v in ((k, getattr(self, k)) for k in self.__dataclass_fields__)}
        if self.airspace is not None:
            out["airspace"] = {"buffer_m": self.airspace.buffer_m,
                               "exclusions": [z.describe() for z in self.airspace.exclusions],
                               "inclusions": [z.describe() for z in self.airspace.inclusions]}
        return out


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
class ValidationReport:
    """Result of :func:`validate`; ``ok`` when there is no violation. Figures are over the flown path."""

    violations: tuple[Violation, ...]
    notes: tuple[str, ...]
    limits: Limits
    flown: FlownPath
    leg_clearance_m: tuple[np.ndarray, ...]       # per polyline, per leg: over the conservative terrain
    min_clearance_m: float
    max_amsl_m: float
    max_turn_deg: float
    length_m: float
    flight_time_s: float | None
    extra: dict = field(default_factory=dict, compare=False)
    #: the highest flown height above the lowest quad corner (what ``Limits.max_agl_m`` bounds)
    max_agl_m: float = -math.inf

    @property
    def ok(self) -> bool:
        return not self.violations

    @property
    def paths(self):
        return self.flown.paths

    @property
    def touchdowns(self):
        return self.flown.touchdowns

    @property
    def home(self):
        return self.flown.home

    @property
    def n_items(self) -> int:
        return self.flown.n_items

    @property
    def n_skipped(self) -> int:
        return self.flown.n_skipped

    @property
    def autopilot(self) -> str:
        return self.flown.autopilot

    @property
    def vehicle_type(self) -> str:
        return self.flown.vehicle_type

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
            "clearance_reference": "conservative terrain (highest corner of the DTM quad under the flown path)",
            "max_alt_amsl_m": _r(self.max_amsl_m, 2), "max_turn_deg": _r(self.max_turn_deg, 2),
            "flight_time_s": _r(self.flight_time_s, 1), "max_agl_m": _r(self.max_agl_m, 2),
            "max_agl_reference": "lowest terrain (lowest corner of the DTM quad under the flown path)",
        }


def _r(value, digits):
    if value is None:
        return None
    value = float(value)
    if not math.isfinite(value):
        return None
    return round(value, digits)


def _violation(kind, seq, p: FlownPoint | None, margin, unit, message, leg=None) -> Violation:
    if p is None:
        return Violation(kind, seq, None, None, None, margin, unit, message, leg)
    return Violation(kind, seq, p.lat_deg, p.lon_deg, p.alt_amsl_m, margin, unit, message, leg)


# ----- the checks -------------------------------------------------------------------------------------------
def validate(mission, terrain: Terrain, limits: Limits | None = None, *,
             starts_in_flight: bool = False) -> ValidationReport:
    """Check every flown leg, takeoff, landing, turn, ceiling and gradient of ``mission`` over ``terrain``.

    ``starts_in_flight``: see :func:`~nica_mission.flight.model.fly`. Raises :class:`FormatError` for a
    mission that cannot be flown at all (no items, an unknown command,
    relative altitudes without a home) and :class:`TerrainError` when the DTM covers none of the mission.
    """
    limits = limits or Limits()
    if not mission.mission_items:
        only = not getattr(mission, "fence", None) or mission.fence.empty
        raise FormatError("the mission has no items (besides the home position)" if only and not
                          getattr(mission, "rally", ()) else "no mission items: this is a geofence or rally-point "
                          "file (convert it with the mission into one .plan to check the mission against it)")
    _check_coverage(mission, terrain)
    flown = fly(mission, terrain, vehicle_type=limits.vehicle_type, speed_mps=limits.speed_mps,
                climb_rate_mps=limits.climb_rate_mps, descent_rate_mps=limits.descent_rate_mps,
                starts_in_flight=starts_in_flight)
    viol = [_violation(p.kind, p.seq, p.point, p.margin, p.unit, p.message) for p in flown.problems]
    notes = list(flown.notes)
    home_lat, home_lon, home_alt = mission.home
    if not (home_lat == 0 and home_lon == 0):
        g = float(terrain.height_at_latlon(home_lat, home_lon))
        if not math.isfinite(g):
            viol.append(Violation("outside", 0, home_lat, home_lon, home_alt, None, "",
                                  "the home position is outside the DTM"))
        elif abs(g - home_alt) > 10.0:
            notes.append(f"the plan's home altitude {home_alt:.1f} m AMSL differs from the DTM there "
                         f"({g:.1f} m) by {home_alt - g:+.1f} m; relative altitudes are taken from the plan's")

    clear_all: list[np.ndarray] = []
    min_clear, max_amsl, max_turn, length, max_agl = math.inf, -math.inf, 0.0, 0.0, -math.inf
    for path in flown.paths:
        for p in path:
            if not math.isfinite(p.alt_agl_m):
                viol.append(_violation("outside", p.seq, p, None, "", "the position is outside the DTM (or over "
                                                                    "nodata)"))
        res = _check_path(path, terrain, limits, flown.vehicle_type, viol, ground_grid_m=flown.ground_grid_m,
                          follower=flown.follower)
        clear_all.append(res["clearance"])
        min_clear = min(min_clear, res["min_clearance"])
        max_amsl = max(max_amsl, res["max_amsl"])
        max_turn = max(max_turn, res["max_turn"])
        max_agl = max(max_agl, res["max_agl"])
        length += res["length"]
    for src, dst, target, jseq in flown.jumps:
        if dst is None:
            viol.append(_violation("unsupported", jseq, src, None, "",
                                   f"DO_JUMP to seq {target}, which is not a positioned item of the mission"))
            continue
        res = _check_path((src, dst), terrain, limits, flown.vehicle_type, viol, turns=False,
                          ground_grid_m=flown.ground_grid_m, follower=flown.follower)
        min_clear = min(min_clear, res["min_clearance"])
        max_amsl = max(max_amsl, res["max_amsl"])
        max_agl = max(max_agl, res["max_agl"])
    for loiter in flown.loiters:
        c, above_low = _check_loiter(loiter, terrain, limits, viol, flown.ground_grid_m)
        min_clear = min(min_clear, c)
        max_agl = max(max_agl, above_low)
    for p in flown.touchdowns:
        if not math.isfinite(p.alt_amsl_m):
            viol.append(_violation("outside", p.seq, p, None, "", "the landing point is outside the DTM"))
    if not flown.paths:
        notes.append("the mission has no navigation item with a position: nothing is flown")
    fence = getattr(mission, "fence", None)
    if fence is not None and not fence.empty:
        viol += fence_violations(flown, fence, getattr(mission, "rally", ()), terrain)
        notes.append(f"geofence: {len(fence.polygons)} polygons and {len(fence.circles)} circles checked "
                     "horizontally on every flown leg and loiter circle (an altitude fence is a vehicle "
                     "parameter, FENCE_ALT_MAX, not part of the plan)")
    if limits.airspace is not None:
        from ..airspace import airspace_violations

        viol += airspace_violations(flown, limits.airspace, terrain)
        a = limits.airspace
        notes.append(f"airspace: {len(a.exclusions)} no-fly zone(s) ({len(a.volumes)} with floor or ceiling) and "
                     f"{len(a.inclusions)} operating area(s) checked on every flown leg with a {a.buffer_m:g} m "
                     "buffer")
    if limits.via:
        viol += via_violations(flown, terrain, limits.via)
    time_s = flight_time_s(flown, terrain)
    if limits.max_flight_time_s is not None:
        viol += endurance_violations(flown, time_s, limits)
    viol.sort(key=lambda v: (v.seq, v.kind))
    return ValidationReport(
        violations=tuple(_dedupe(viol)), notes=tuple(notes), limits=limits, flown=flown,
        leg_clearance_m=tuple(clear_all), min_clearance_m=min_clear, max_amsl_m=max_amsl, max_turn_deg=max_turn,
        length_m=length, flight_time_s=time_s, max_agl_m=max_agl)


def endurance_violations(flown: FlownPath, time_s: float | None, limits: Limits) -> list[Violation]:
    """``endurance``: the flight time (:func:`flight_time_s`, what the summary prints) plus the reserve beyond
    ``max_flight_time_s``; placed at the last touchdown, where the reserve must still be in the battery."""
    end = flown.touchdowns[-1] if flown.touchdowns else (flown.paths[-1][-1] if flown.paths else None)
    seq = end.seq if end is not None else 0
    budget = limits.max_flight_time_s - limits.reserve_s
    if time_s is None:
        return [_violation("endurance", seq, end, None, "", "the flight time is unknown (a speed or rate is "
                                                           "missing), so the endurance cannot be checked")]
    if time_s <= budget + TOLERANCE.time_s:
        return []
    reserve = f" + reserve {limits.reserve_s:g} s" if limits.reserve_s else ""
    return [_violation("endurance", seq, end, budget - time_s, "s",
                       f"flight time {time_s:.1f} s{reserve} exceeds max_flight_time_s "
                       f"{limits.max_flight_time_s:g} s by {time_s - budget:.1f} s")]


def via_violations(flown: FlownPath, terrain: Terrain, via) -> list[Violation]:
    """``via``: each via point (lat, lon, hold_s) must be passed in order -- the flown path (legs and points, in
    flying order) within ``TOLERANCE.via_m`` of it, after the previous one -- and, when a hold is asked, at a
    point of the path held at least that long."""
    pts = [p for path in flown.paths for p in path]
    if not pts:
        return []
    x, y = (np.asarray(a, float) for a in terrain.local_from_latlon(np.array([p.lat_deg for p in pts]),
                                                                    np.array([p.lon_deg for p in pts])))
    hold = np.array([p.hold_s for p in pts])
    # spans k: from point k to point k + 1 (none across a landing: the vehicle is on the ground between paths)
    starts = {id(path[0]) for path in flown.paths}
    cross = np.array([id(pts[k + 1]) not in starts for k in range(len(pts) - 1)], bool)
    out, cursor = [], 0.0   # position along the flown path, as point index + fraction of the next leg
    for i, (lat, lon, hold_s) in enumerate(via):
        vx, vy = (float(a) for a in terrain.local_from_latlon(lat, lon))
        dp = np.hypot(x - vx, y - vy)
        ax, ay = x[:-1], y[:-1]
        bx, by = x[1:] - ax, y[1:] - ay
        n2 = bx * bx + by * by
        with np.errstate(invalid="ignore", divide="ignore"):
            t = np.clip(np.where(n2 > 0, ((vx - ax) * bx + (vy - ay) * by) / n2, 0.0), 0.0, 1.0)
        dl = np.where(cross, np.hypot(ax + t * bx - vx, ay + t * by - vy), np.inf)
        # candidates in flying order: point k at position k, leg k at k + t
        pos = np.concatenate([np.arange(len(pts), dtype=float), np.arange(len(pts) - 1) + t])
        dist = np.concatenate([dp, dl])
        held = np.concatenate([hold, np.zeros(len(pts) - 1)])
        ok = (pos >= cursor) & (dist <= TOLERANCE.via_m) & (held >= hold_s - TOLERANCE.time_s)
        where = f"via point {i + 1} ({lat:.7f}, {lon:.7f})"
        if ok.any():
            cursor = float(pos[ok].min())
            continue
        later = pos >= cursor
        near = later & (dist <= TOLERANCE.via_m)
        k = int(np.argmin(np.where(later, dist, np.inf))) if later.any() else int(np.argmin(dist))
        p = pts[min(int(pos[k]) + (1 if pos[k] % 1 >= 0.5 else 0), len(pts) - 1)]
        if near.any():
            j = int(np.flatnonzero(near)[np.argmax(held[near])])
            q = pts[min(int(pos[j]), len(pts) - 1)]
            out.append(Violation("via", q.seq, lat, lon, None, float(held[j] - hold_s), "s",
                                 f"{where} is passed but held {held[j]:g} s, not the {hold_s:g} s asked"))
        else:
            out.append(Violation("via", p.seq, lat, lon, None, TOLERANCE.via_m - float(dist[k]), "m",
                                 f"{where} is not visited in order: the flown path passes {dist[k]:.1f} m from it "
                                 "at the nearest"))
    return out


def fence_violations(flown: FlownPath, fence, rally, terrain: Terrain) -> list[Violation]:
    """``fence`` violations of the flown legs, the jump legs, the loiter circles and the rally points
    (:func:`.geofence.fence_hits` in the terrain's local metric frame)."""
    from .geofence import fence_hits

    pairs = [(a, b) for path in flown.paths for a, b in zip(path[:-1], path[1:])]
    pairs += [(src, dst) for src, dst, _, _ in flown.jumps if dst is not None]
    spans = [(a, b, 0.0, "leg") for a, b in pairs]
    spans += [(lo.point, lo.point, lo.radius_m, "loiter") for lo in flown.loiters]
    spans += [(path[0], path[0], 0.0, "point") for path in flown.paths if len(path) == 1]
    if not spans and not rally:
        return []

    def xy(lat, lon):
        x, y = terrain.local_from_latlon(np.asarray(lat, float), np.asarray(lon, float))
        return np.asarray(x, float), np.asarray(y, float)

    polys = []
    for poly in fence.polygons:
        lat, lon = zip(*poly.vertices)
        polys.append((*xy(lat, lon), poly.inclusion))
    circles = []
    for c in fence.circles:
        cx, cy = xy([c.center[0]], [c.center[1]])
        circles.append((float(cx[0]), float(cy[0]), c.radius_m, c.inclusion))
    lat0 = [a.lat_deg for a, _, _, _ in spans] + [r.lat_deg for r in rally]
    lon0 = [a.lon_deg for a, _, _, _ in spans] + [r.lon_deg for r in rally]
    lat1 = [b.lat_deg for _, b, _, _ in spans] + [r.lat_deg for r in rally]
    lon1 = [b.lon_deg for _, b, _, _ in spans] + [r.lon_deg for r in rally]
    x0, y0 = xy(lat0, lon0)
    x1, y1 = xy(lat1, lon1)
    radii = np.array([r for _, _, r, _ in spans] + [0.0] * len(rally))
    out = []
    for hit in fence_hits(np.column_stack([x0, y0, x1, y1]), radii, polys, circles):
        how = "enters" if hit.entering else "leaves"
        margin, unit = (hit.margin_m, "m") if hit.margin_m is not None else (None, "")
        if hit.index >= len(spans):
            n = hit.index - len(spans) + 1
            r = rally[n - 1]
            out.append(Violation("fence", 0, r.lat_deg, r.lon_deg, None, margin, unit,
                                 f"rally point {n} is {'inside' if hit.entering else 'outside'} {hit.zone} "
                                 "(ArduCopter refuses to arm: \"rallypoints outside fence\")"))
            continue
        a, b, radius, kind = spans[hit.index]
        lat = a.lat_deg + (b.lat_deg - a.lat_deg) * hit.t
        lon = a.lon_deg + (b.lon_deg - a.lon_deg) * hit.t
        alt = a.alt_amsl_m + (b.alt_amsl_m - a.alt_amsl_m) * hit.t
        if kind == "loiter":
            msg, leg = f"the loiter circle (radius {radius:g} m) {how} {hit.zone}", None
        elif kind == "point":
            msg, leg = f"the position {'is inside' if hit.entering else 'is outside'} {hit.zone}", None
        else:
            msg, leg = f"the leg {a.seq}->{b.seq} {how} {hit.zone}", (a.seq, b.seq)
        seq = a.seq if hit.t < 0.5 else b.seq
        out.append(Violation("fence", seq, float(lat), float(lon), float(alt) if math.isfinite(alt) else None,
                             margin, unit, msg, leg))
    return out


def flight_time_s(flown: FlownPath, terrain: Terrain) -> float | None:
    """Time from the first climb off the ground to the last touchdown: every climb from the ground, every leg
    (:func:`legs.flight_times_s`, the objective's law), every hold (``FlownPoint.hold_s``) and every landing
    descent, the last
    ``land_final_m`` of which at the autopilot's slow landing speed (ArduCopter LAND_SPEED, PX4
    MPC_LAND_SPEED). None when a speed or rate is unknown. ArduCopter's terrain-following legs are timed at the
    pace its terrain following allows (:class:`legs.TerrainFollower`, measured on ArduCopter 4.7 SITL)."""
    pairs = [(a, b) for path in flown.paths for a, b in zip(path[:-1], path[1:])]
    rates = [(b.speed_mps, b.climb_rate_mps, b.descent_rate_mps) for _, b in pairs]
    rates += [(p.speed_mps, p.climb_rate_mps, p.descent_rate_mps) for p in (*flown.takeoffs, *flown.touchdowns)]
    if not pairs or any(r is None or not r > 0 for rate in rates for r in rate):
        return None
    speed, climb, descent = (np.array(r) for r in zip(*rates[:len(pairs)]))
    follower = flown.follower
    total = float(lg.flight_times_s(terrain, legs_of(pairs, flown.ground_grid_m), speed, climb, descent,
                                    follower=follower).sum())
    total += sum(p.hold_s for path in flown.paths for p in path)   # holds at waypoints, NAV_LOITER_TIME
    for ground, path in zip(flown.takeoffs, flown.paths):
        total += takeoff_time_s(path[0].alt_amsl_m - ground.alt_amsl_m, ground.climb_rate_mps)
    lasts = [path[-1] for path in flown.paths]
    for td in flown.touchdowns:
        above = next((p for p in lasts if p.seq == td.seq and p.role == "land"), None)
        total += landing_time_s((above.alt_amsl_m if above else td.alt_amsl_m) - td.alt_amsl_m,
                                td.descent_rate_mps, flown.autopilot)
    return total


def _dedupe(viol):
    seen, out = set(), []
    for v in viol:
        key = (v.kind, v.seq, v.leg, v.message)
        if key not in seen:
            seen.add(key)
            out.append(v)
    return out


def _check_coverage(mission, terrain: Terrain) -> None:
    """A DTM that holds none of the mission's positions is the wrong DTM: a bad input, not a violation."""
    from ..mavlink import FRAME_KIND, POSITIONED

    pos = [(it.lat_deg, it.lon_deg) for it in mission.mission_items
           if it.command in POSITIONED and it.frame in FRAME_KIND and not (it.x == 0 and it.y == 0)]
    if not (mission.home[0] == 0 and mission.home[1] == 0):
        pos.append((mission.home[0], mission.home[1]))
    if not pos:
        return
    lat, lon = np.array(pos).T
    g = terrain.height_at_latlon(lat, lon)
    if not np.any(np.isfinite(g)):
        raise TerrainError(f"{terrain.path or 'the DTM'}: does not cover the mission (none of its {len(lat)} "
                           f"positions, around {np.mean(lat):.4f}, {np.mean(lon):.4f}, lies on the DTM)")


def _drop_repeats(path):
    """Consecutive points closer than 1 cm: one point (a zero-length leg would hide the turn around it)."""
    out = [path[0]]
    for p in path[1:]:
        q = out[-1]
        if _dist_m(q, p) < TOLERANCE.same_point_m and abs(q.alt_amsl_m - p.alt_amsl_m) < TOLERANCE.same_point_m:
            continue
        out.append(p)
    return out


def _dist_m(a: FlownPoint, b: FlownPoint) -> float:
    # Legs are short next to the Earth: an equirectangular distance is exact enough to find repeats.
    k = math.cos(math.radians((a.lat_deg + b.lat_deg) / 2))
    return 111_320.0 * math.hypot(a.lat_deg - b.lat_deg, (a.lon_deg - b.lon_deg) * k)


def turn_angles(terrain: Terrain, lat, lon, amsl, follow) -> np.ndarray:
    """Turn at each interior point: horizontal where both legs follow the terrain (their vertical motion is the
    terrain's, not the plan's), 3-D otherwise; in the local metric frame, as the planner measures turns."""
    x, y = terrain.local_from_latlon(np.asarray(lat, float), np.asarray(lon, float))
    x, y, z = np.asarray(x, float), np.asarray(y, float), np.asarray(amsl, float)
    follow = np.asarray(follow, bool)
    horiz = turn_angles_deg(np.column_stack([x, y, np.zeros_like(x)]))
    full = turn_angles_deg(np.column_stack([x, y, z]))
    both = follow[:-1] & follow[1:]
    return np.where(both, horiz, full)


def _check_path(path, terrain: Terrain, limits: Limits, vehicle: str, viol: list, *, turns: bool = True,
                ground_grid_m: float | None = None, follower=None) -> dict:
    pts = _drop_repeats(list(path))
    out = {"clearance": np.zeros(0), "min_clearance": math.inf, "max_amsl": -math.inf, "max_turn": 0.0,
           "length": 0.0, "max_agl": -math.inf}
    if not pts:
        return out
    if len(pts) < 2:
        # Everything flown at one spot (take off, hover, land): a zero-length leg checks the spot itself.
        pts = [pts[0], pts[0]]
    pairs = list(zip(pts[:-1], pts[1:]))
    legs = legs_of(pairs, ground_grid_m, follower)
    profile = lg.offset_profile(terrain, legs)   # (once: the proof and every violation's altitude read it)
    fig = lg.evaluate(terrain, legs, profile)
    horiz = lg.horizontal_lengths_m(terrain, legs)
    amsl = np.array([p.alt_amsl_m for p in pts])
    turn = turn_angles(terrain, [p.lat_deg for p in pts], [p.lon_deg for p in pts], np.nan_to_num(amsl),
                       legs.follow) if len(pts) > 2 else np.zeros(0)
    out["length"] = float(np.hypot(horiz, np.diff(amsl)).sum())
    clearance = fig.clearance_m.copy()
    finite = np.isfinite(clearance)
    grounded = np.array([a.role == "ground" or b.role == "touchdown" for a, b in pairs])
    if grounded.any():
        clearance[grounded] = _grounded_clearance(terrain, [pairs[k] for k in np.flatnonzero(grounded)])
    out["clearance"] = clearance
    en_route = finite & ~grounded
    out["min_clearance"] = (float(clearance[en_route].min()) if en_route.any() else
                            math.inf if finite.any() else -math.inf)
    out["max_amsl"] = float(np.nanmax(fig.max_alt_m[finite])) if finite.any() else -math.inf
    out["max_agl"] = float(np.max(fig.max_agl_m[finite])) if finite.any() else -math.inf

    for k, (a, b) in enumerate(pairs):
        leg = (a.seq, b.seq)
        how = "terrain-following" if legs.follow[k] else "straight"
        if not finite[k]:
            p = b if not math.isfinite(b.alt_agl_m) else a
            viol.append(Violation("outside", b.seq, p.lat_deg, p.lon_deg, None, None, "",
                                  f"the leg from seq {a.seq} to seq {b.seq} leaves the DTM", leg))
            continue
        if grounded[k]:
            if clearance[k] < -TOLERANCE.clearance_m:
                what = f"climb-out after the takeoff at seq {a.seq}" if a.role == "ground" else \
                    f"glide slope of the landing at seq {b.seq}"
                viol.append(Violation("clearance", a.seq if a.role == "ground" else b.seq, a.lat_deg, a.lon_deg,
                                      None, float(clearance[k]) - limits.clearance_m, "m",
                                      f"{-clearance[k]:.1f} m into the conservative terrain on the {what}", leg))
        elif clearance[k] < limits.clearance_m - TOLERANCE.clearance_m:
            msg = (f"{-clearance[k]:.1f} m into the conservative terrain" if clearance[k] < 0 else
                   f"{clearance[k]:.1f} m above the conservative terrain, below the {limits.clearance_m:g} m limit")
            viol.append(_at(terrain, legs, k, a, b, float(fig.t_clearance[k]), "clearance",
                            clearance[k] - limits.clearance_m, "m", f"{msg} on the leg {a.seq}->{b.seq} ({how})", leg,
                            profile=profile))
        if limits.ceiling_amsl_m is not None and fig.max_alt_m[k] > limits.ceiling_amsl_m + TOLERANCE.altitude_m:
            viol.append(_at(terrain, legs, k, a, b, float(fig.t_max_alt[k]), "ceiling",
                            limits.ceiling_amsl_m - fig.max_alt_m[k], "m",
                            f"reaches {fig.max_alt_m[k]:.1f} m AMSL on the leg {a.seq}->{b.seq}, above the "
                            f"ceiling {limits.ceiling_amsl_m:g} m", leg, alt_m=float(fig.max_alt_m[k])))
        if limits.max_agl_m is not None and fig.max_agl_m[k] > limits.max_agl_m + TOLERANCE.altitude_m:
            viol.append(_at(terrain, legs, k, a, b, float(fig.t_max_agl[k]), "max_agl",
                            limits.max_agl_m - fig.max_agl_m[k], "m",
                            f"{fig.max_agl_m[k]:.1f} m above the lowest terrain (lowest quad corner) on the leg "
                            f"{a.seq}->{b.seq} ({how}), above the band's {limits.max_agl_m:g} m", leg,
                            alt_m=float(fig.max_agl_alt_m[k])))
    if turns and limits.max_turn_deg is not None:
        for k, ang in enumerate(turn):
            if ang > limits.max_turn_deg + TOLERANCE.turn_deg:
                p = pts[k + 1]
                viol.append(_violation("turn", p.seq, p, limits.max_turn_deg - float(ang), "deg",
                                       f"turns {ang:.1f} deg, more than the {limits.max_turn_deg:g} deg limit",
                                       (pts[k].seq, pts[k + 2].seq)))
    out["max_turn"] = float(turn.max()) if turn.size else 0.0
    _check_gradients(pairs, legs, horiz, terrain, limits, vehicle, viol, profile)
    return out


def _grounded_clearance(terrain: Terrain, pairs) -> np.ndarray:
    """Clearance over the conservative terrain of legs that meet the ground (a fixed wing's climb-out from
    its ground point, its glide slope to the touchdown): the vehicle cannot be S_d above the terrain there, so
    what is required is that it stays out of it -- from where the straight line rises above the conservative
    terrain at its ground end (the highest corner of the quad it starts or ends in: below that the vehicle is
    on its ground roll or in its flare, closer to the ground than the DTM resolves) to its airborne end, found
    exactly by :func:`legs.evaluate` like every leg (from where the line is :data:`legs.TRACKING_M` above that
    height, which evaluate takes off again: the vehicle's own deviation from the line). +inf for a leg that never
    rises above that height."""
    out = np.full(len(pairs), np.inf)
    subs, which = [], []
    for k, (a, b) in enumerate(pairs):
        ground, air = (a, b) if a.role == "ground" else (b, a)
        top = float(terrain.quad_max_at_pixel(*terrain.pixel_from_latlon(ground.lat_deg, ground.lon_deg)))
        rise = air.alt_amsl_m - ground.alt_amsl_m
        top += lg.TRACKING_M
        if not (math.isfinite(top) and math.isfinite(rise)) or rise <= 0 or air.alt_amsl_m <= top:
            continue
        t = max(0.0, (top - ground.alt_amsl_m) / rise)
        lat = ground.lat_deg + (air.lat_deg - ground.lat_deg) * t
        lon = ground.lon_deg + (air.lon_deg - ground.lon_deg) * t
        off = FlownPoint(ground.seq, lat, lon, max(top, ground.alt_amsl_m), math.nan, "amsl", "ground")
        subs.append((off, FlownPoint(air.seq, air.lat_deg, air.lon_deg, air.alt_amsl_m, air.alt_agl_m, "amsl",
                                     air.role)))
        which.append(k)
    if subs:
        out[which] = lg.evaluate(terrain, legs_of(subs)).clearance_m
    return out


def _at(terrain: Terrain, legs, k, a: FlownPoint, b: FlownPoint, t: float, kind, margin, unit, message,
        leg, alt_m: float | None = None, profile: lg.OffsetProfile | None = None) -> Violation:
    """A violation at fraction ``t`` of leg ``k``, at the flown altitude there (the lowest the vehicle may fly
    there, less the terrain offset's lag), or ``alt_m`` (a limit from above: the highest, from the proof);
    ``profile``: the legs' :func:`legs.offset_profile`, if the caller has it."""
    lat = a.lat_deg + (b.lat_deg - a.lat_deg) * t
    lon = a.lon_deg + (b.lon_deg - a.lon_deg) * t
    z = legs.z0[k] + (legs.z1[k] - legs.z0[k]) * t
    alt = alt_m if alt_m is not None else float(lg.followed_ground_m(terrain, legs.ground_grid_m, lat, lon)) + z - \
        float(lg.terrain_lag_m(terrain, legs, [k], [t], profile=profile)[0]) if legs.follow[k] else z
    seq = a.seq if t < 0.5 else b.seq
    return Violation(kind, seq, float(lat), float(lon), float(alt) if math.isfinite(alt) else None, float(margin),
                     unit, message, leg)


def _check_gradients(pairs, legs, horiz, terrain: Terrain, limits: Limits, vehicle: str, viol: list,
                     profile: lg.OffsetProfile | None = None) -> None:
    check = limits.check_gradients
    if check is None:
        check = vehicle == "fixed_wing"
    if not check or (limits.climb_rate_mps is None and limits.descent_rate_mps is None) or not pairs:
        return
    rise, fall = lg.steepest_rise_fall_m(terrain, legs, horiz)
    for k, (a, b) in enumerate(pairs):
        if b.role in ("takeoff", "climb", "land") and horiz[k] < TOLERANCE.same_point_m:
            continue  # the vertical climb of a takeoff and the descent of a landing are vertical by design
        speed = b.speed_mps or limits.speed_mps
        if not speed or not (math.isfinite(a.alt_agl_m) and math.isfinite(b.alt_agl_m)):
            continue
        for rate, change, kind in ((limits.climb_rate_mps, rise[k], "climb"),
                                   (limits.descent_rate_mps, fall[k], "descent")):
            if rate is None or change <= 0:
                continue
            can = horiz[k] * rate / speed
            if change > can + TOLERANCE.altitude_m:
                word = "climbs" if kind == "climb" else "descends"
                viol.append(_at(terrain, legs, k, a, b, 0.5, kind, can - change, "m",
                                f"{word} {change:.1f} m over {horiz[k]:.0f} m on the leg {a.seq}->{b.seq}; at "
                                f"{speed:g} m/s and {rate:g} m/s the vehicle manages {can:.1f} m", (a.seq, b.seq),
                                profile=profile))


def _check_loiter(loiter, terrain: Terrain, limits: Limits, viol: list,
                  ground_grid_m: float | None = None) -> tuple[float, float]:
    """The conservative terrain anywhere within the loiter radius, against the loiter's lowest altitude;
    returns that clearance and the greatest height above the disc's lowest quad corner (the band's check).

    Terrain frame: the vehicle circles at its AGL over the ground it holds -- the bilinear terrain, no lower
    than the disc's lowest quad corner, or ArduPilot's grid, no lower than the lowest grid point of the cells
    the disc touches (:func:`nica_mission.ap_terrain.grid_range_m`): that bound plus the AGL against the disc's
    highest quad corner; the highest such point (plus the AGL) against the ceiling."""
    p, radius = loiter.point, loiter.radius_m
    top, dtm_low = disc_terrain_bounds(terrain, p.lat_deg, p.lon_deg, radius)
    low, high = dtm_low, top
    if p.follows_terrain and ground_grid_m:
        from ..ap_terrain import grid_range_m

        low, high = grid_range_m(terrain, p.lat_deg, p.lon_deg, radius, ground_grid_m)
    if not (math.isfinite(top) and math.isfinite(low) and math.isfinite(high)):
        viol.append(_violation("outside", p.seq, p, None, "",
                               f"the loiter circle (radius {radius:g} m) leaves the DTM"))
        return -math.inf, math.inf
    if p.follows_terrain:
        clearance = low + p.alt_agl_m - top
        highest = high + p.alt_agl_m
    else:
        clearance = loiter.low_amsl_m - top
        highest = p.alt_amsl_m
    if clearance < limits.clearance_m - TOLERANCE.clearance_m:
        viol.append(Violation("clearance", p.seq, p.lat_deg, p.lon_deg, loiter.low_amsl_m,
                              clearance - limits.clearance_m, "m",
                              f"clearance {clearance:.1f} m over the loiter circle (radius {radius:g} m) is "
                              f"below the {limits.clearance_m:g} m limit"))
    if limits.ceiling_amsl_m is not None and highest > limits.ceiling_amsl_m + TOLERANCE.altitude_m:
        viol.append(Violation("ceiling", p.seq, p.lat_deg, p.lon_deg, highest, limits.ceiling_amsl_m - highest,
                              "m", f"the loiter circle reaches {highest:.1f} m AMSL, above the ceiling "
                                   f"{limits.ceiling_amsl_m:g} m"))
    above_low = highest - dtm_low   # the band's upper edge is over the lowest DTM quad corner, whatever is held
    if limits.max_agl_m is not None and above_low > limits.max_agl_m + TOLERANCE.altitude_m:
        viol.append(Violation("max_agl", p.seq, p.lat_deg, p.lon_deg, highest, limits.max_agl_m - above_low, "m",
                              f"the loiter circle (radius {radius:g} m) flies {above_low:.1f} m above the lowest "
                              f"terrain within it, above the band's {limits.max_agl_m:g} m"))
    return clearance, above_low


def disc_terrain_bounds(terrain: Terrain, lat_deg: float, lon_deg: float, radius_m: float) -> tuple[float, float]:
    """(highest quad corner, lowest quad corner) of every quad within ``radius_m`` of a point (its bounding
    box, a cell wider: the box is drawn through sampled rim points); +inf / -inf where it leaves the DTM."""
    x, y = terrain.local_from_latlon(lat_deg, lon_deg)
    ang = np.linspace(0.0, 2 * np.pi, 33)
    r = radius_m + terrain.cell_size_m
    u, v = terrain.pixel_from_local(float(x) + r * np.cos(ang), float(y) + r * np.sin(ang))
    return terrain.quad_range_in_box(float(np.min(u)), float(np.min(v)), float(np.max(u)), float(np.max(v)))
