"""Missions: MAVLink mission items, and the conversion of a planned trajectory into them.

Mission items follow MISSION_ITEM_INT: x, y are latitude and longitude in degrees * 1e7 (int32), z is the
altitude in metres in the item's frame (``MAV_FRAME_GLOBAL`` 0 = AMSL, ``GLOBAL_RELATIVE_ALT`` 3 = above home,
``GLOBAL_TERRAIN_ALT`` 10 = above terrain).

Conversion (:func:`build_mission`)
----------------------------------
1. Sample the Bezier curve densely (2001 points) and reduce it to waypoints with Ramer-Douglas-Peucker in 3-D
   within ``waypoint_tolerance_m``.
2. Where the turn at a waypoint exceeds theta_s, put back curve points on both sides of it (the dense curve
   turns gently, so this always ends).
3. Make the *flown* legs safe, judged by the flight model (:func:`nica_mission.flight.legs.evaluate`, the
   check ``validate`` runs): along every leg, as the vehicle flies it in the output frame -- the straight 3-D
   line (AMSL, relative) or the DTM under it plus the AGL target interpolated along the leg (terrain) -- the
   altitude must clear the conservative terrain (the highest corner of the DTM quad under it) by S_d, and stay
   under the ceiling, and, with an altitude band, stay within ``max_agl_m`` of the lowest terrain (the lowest
   corner of each quad: :attr:`~nica_mission.flight.legs.LegFigures.max_agl_m`). A failing leg gets the curve
   point in its middle; where a leg between two neighbouring
   curve points still fails, the curve is lifted over it by the deficit with smooth ramps either side
   (:func:`_lift`), and lowered the same way where it rises above the band; a terrain-following leg over the
   ceiling or the band has its higher AGL target lowered where that end keeps S_d. In the terrain frame every
   waypoint starts at least S_d above its own quad's highest corner (and, with a band, at most ``max_agl_m``
   above its lowest where both fit). Via points are joins of the curve's pieces: each is a waypoint, always kept,
   at exactly its position (on the 1e-7 degree grid), with its hold time in NAV_WAYPOINT's param1.
   With airspace (spec ``[airspace]``), every leg is also proven outside every no-fly zone with the buffer
   (:func:`nica_mission.airspace.leg_breaches`: flight/geofence.py's exact segment tests; for a volume the
   flown altitude over the part of the leg inside its footprint, by the same flight model); a breaching leg
   gets the curve point in its middle, and where a leg between neighbouring curve points still breaches the
   mission is refused naming the zone (the optimiser's curve itself is too close: its samples are kept clear
   by the buffer plus half their spacing, so this is rare).
   Once every leg passes, waypoints that end legs shorter than :data:`MIN_LEG_M` are dropped, shortest leg
   first and in batches, wherever the whole proof still passes without them (:func:`merge_short_legs`): the lifts leave
   waypoints a few metres apart, and ArduCopter nearly stops at each (measured, see :data:`MIN_LEG_M`).

4. Items: for ArduPilot a home item at seq 0 (replaced by the vehicle's own home, MAVLINK.md), then
   NAV_TAKEOFF at the launch, the NAV_WAYPOINTs (the last one above the landing station) and NAV_LAND.
   PX4 gets no home item and never the terrain frame.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

import numpy as np

from .errors import MissionError
from .fence import NO_FENCE, Geofence, RallyPoint
from .flight.checks import turn_angles
from .flight.legs import Legs, evaluate, followed_ground_m, offset_profile
from .flight.model import ground_grid_m as _ground_grid_m, terrain_follower
from .mavlink import (FRAME_CODES, MAV_CMD_DO_CHANGE_SPEED, MAV_CMD_NAV_LAND, MAV_CMD_NAV_TAKEOFF,
                      MAV_CMD_NAV_WAYPOINT, MAV_FRAME_GLOBAL, MAV_FRAME_MISSION, SPEED_TYPE_AIRSPEED,
                      SPEED_TYPE_CLIMB, SPEED_TYPE_DESCENT, SPEED_TYPE_GROUNDSPEED, check_frame, rules_for)
from .terrain import Terrain

DENSE_SAMPLES = 2001
NAN = float("nan")


def deg_e7(value_deg: float) -> int:
    """Degrees -> MISSION_ITEM_INT's int32 degrees * 1e7 (rounded, not truncated)."""
    return int(round(float(value_deg) * 1e7))


@dataclass(frozen=True)
class MissionItem:
    """One MISSION_ITEM_INT. ``x``/``y`` are degE7 integers, ``z`` metres in ``frame``."""

    seq: int
    frame: int
    command: int
    current: int = 0
    autocontinue: int = 1
    param1: float = 0.0
    param2: float = 0.0
    param3: float = 0.0
    param4: float = 0.0
    x: int = 0
    y: int = 0
    z: float = 0.0
    mission_type: int = 0

    @property
    def lat_deg(self) -> float:
        return self.x / 1e7

    @property
    def lon_deg(self) -> float:
        return self.y / 1e7

    @property
    def params(self) -> tuple[float, float, float, float]:
        return (self.param1, self.param2, self.param3, self.param4)


@dataclass(frozen=True)
class Mission:
    """A mission as an autopilot holds it, plus what a .plan needs beside the items.

    ``items`` are numbered from 0; for ArduPilot item 0 is the home placeholder. ``home`` is
    (lat_deg, lon_deg, alt_amsl_m): the planned home position (launch, at its terrain height).
    """

    items: tuple[MissionItem, ...]
    home: tuple[float, float, float]
    autopilot: str = "ardupilot"
    vehicle_type: str = "multirotor"
    cruise_speed_mps: float = 15.0
    hover_speed_mps: float = 5.0
    name: str = ""
    metadata: dict = field(default_factory=dict, compare=False)
    #: geofence and rally points (MAV_MISSION_TYPE_FENCE / _RALLY), uploaded and checked with the items
    fence: Geofence = NO_FENCE
    rally: tuple[RallyPoint, ...] = ()
    #: the file's MAV_TYPE when it names one (QGC vehicleType: 20 a VTOL quad), kept for round trips
    mav_type: int | None = None

    @property
    def has_home_item(self) -> bool:
        return rules_for(self.autopilot).home_item

    @property
    def mission_items(self) -> tuple[MissionItem, ...]:
        """The items after the home placeholder (what a .plan lists)."""
        return self.items[1:] if self.has_home_item else self.items


def renumber(items) -> tuple[MissionItem, ...]:
    """Items with seq = position and exactly the first one current (what mavsdk's uploader requires)."""
    return tuple(replace(it, seq=i, current=1 if i == 0 else 0) for i, it in enumerate(items))


# ----- trajectory -> waypoints ----------------------------------------------------------------------------
def rdp_indices(points: np.ndarray, tolerance_m: float) -> np.ndarray:
    """Ramer-Douglas-Peucker: indices of the points kept so no dropped point is farther than the tolerance."""
    n = len(points)
    keep = np.zeros(n, dtype=bool)
    keep[0] = keep[-1] = True
    stack = [(0, n - 1)]
    while stack:
        i, j = stack.pop()
        if j <= i + 1:
            continue
        a, b = points[i], points[j]
        seg = b - a
        seg_len2 = float(seg @ seg)
        rel = points[i + 1:j] - a
        if seg_len2 > 0:
            t = np.clip(rel @ seg / seg_len2, 0.0, 1.0)
            d = np.linalg.norm(rel - t[:, None] * seg, axis=1)
        else:
            d = np.linalg.norm(rel, axis=1)
        k = int(np.argmax(d))
        if d[k] > tolerance_m:
            m = i + 1 + k
            keep[m] = True
            stack.append((i, m))
            stack.append((m, j))
    return np.flatnonzero(keep)


def _lift(alt: np.ndarray, a: int, b: int, lift_m: float, spacing_m: float, max_turn_deg: float) -> list[int]:
    """Raise the dense curve's altitude over points a..b by ``lift_m`` (in place), ramping in and out with a
    smoothstep whose steepest slope (1.5 lift / ramp length) turns the curve by at most a quarter of theta_s;
    a ramp that would reach past an end is replaced by lifting all the way to that end. Returns the points
    the waypoints must hold to follow the new shape."""
    n = len(alt)
    # a negative lift lowers the curve (below an altitude band's upper edge) with the same ramps
    ramp = int(math.ceil(1.5 * abs(lift_m) / (max(spacing_m, 1e-9) * math.tan(math.radians(max_turn_deg / 4)))))
    lo, hi = a - ramp, b + ramp
    shape = np.zeros(n)
    shape[a:b + 1] = 1.0
    if lo <= 0:
        shape[:a] = 1.0
    else:
        s = (np.arange(lo, a) - lo) / ramp
        shape[lo:a] = s * s * (3 - 2 * s)
    if hi >= n - 1:
        shape[b:] = 1.0
    else:
        s = (hi - np.arange(b + 1, hi + 1)) / ramp
        shape[b + 1:hi + 1] = s * s * (3 - 2 * s)
    alt += lift_m * shape
    return [i for i in (a, b, max(lo, 0), min(hi, n - 1)) if 0 <= i < n]


#: what a leg short of S_d (over the ceiling or the band) is lifted (lowered) by beyond its shortfall, so that
#: float round-off never leaves it just short; follow's lifts take the same
LIFT_MARGIN_M = 0.01

#: Legs shorter than this are merged away where the proof allows (:func:`merge_short_legs`): ArduCopter 4.7
#: flies every leg as its own S-curve from and to rest, blended into the next, and a leg too short to blend
#: nearly stops the vehicle. Measured on ArduCopter 4.7 SITL (damavand_band, terrain frame): legs of 2-9 m
#: took 1.8-3.7 s against 0.3-1.6 s in the flight model, and the legs on either side of them 2.7-3.5 s more;
#: with the merge its shortest leg is 164 m and every leg between takeoff and landing flies within 1 s of the
#: model but the first and the last (from and to rest, +4 s each). 60 m is about 5 s at the shipped missions'
#: 11 m/s; legs between 10 and 60 m were not measured.
MIN_LEG_M = 60.0


#: how often :func:`merge_short_legs` tries a waypoint between the same neighbours
_MERGE_TRIES = 2


def merge_short_legs(idx, along_m: np.ndarray, keep, failing, min_leg_m: float = MIN_LEG_M) -> list[int]:
    """Drop waypoints that end legs shorter than ``min_leg_m`` wherever the whole proof still passes without
    them, in batches (the conversion's and ``follow``'s merge: each evaluation of the proof serves many).

    ``idx``: the waypoints (indices into ``along_m``, each point's distance along the path); the first and last
    and those in ``keep`` (the via points, the route's vertices) stay. ``failing(trial)``: the legs of the
    waypoints ``trial`` that fail the proof (leg k from ``trial[k]`` to ``trial[k + 1]``), empty when it passes.

    Each round takes the waypoints ending a short leg, shortest leg first (of a short leg, its end before its
    start, as one at a time would; those already put back between the same neighbours last), and of those a
    set with no two neighbours, so every merged leg spans one dropped waypoint; drops them all, then puts back
    the one inside each failing leg (what a dropped waypoint changes is carried along the path --
    ArduCopter's terrain offset -- so the legs after it may fail for it: the first of a run of failing legs
    with none inside takes back the nearest dropped before it) and judges again, until the proof passes. A
    waypoint put back between the same neighbours
    :data:`_MERGE_TRIES` times is not tried there again (once may have been for a neighbour's sake: a failure
    shared by two legs, or carried). Rounds repeat until no waypoint is left to try: each round drops or puts
    back all it took, so there are a few times log2 of the short legs' count of them. What they leave short is
    then tried one waypoint at a time (:func:`_merge_one_by_one`), so a short leg is left only where dropping
    either of its ends fails the proof."""
    idx, keep = list(idx), set(keep)
    held: dict[tuple[int, int, int], int] = {}   # (waypoint, its neighbours) -> times put back there
    while True:
        length = [along_m[b] - along_m[a] for a, b in zip(idx[:-1], idx[1:])]
        cand = []
        for k in range(1, len(idx) - 1):
            tries = held.get((idx[k], idx[k - 1], idx[k + 1]), 0)
            if idx[k] in keep or tries >= _MERGE_TRIES:
                continue
            before, after = length[k - 1], length[k]
            if min(before, after) < min_leg_m:
                cand.append((tries, before, 0, k) if before <= after else (tries, after, 1, k))
        if not cand:
            return _merge_one_by_one(idx, along_m, keep, failing, min_leg_m)
        picked: set[int] = set()
        for *_, k in sorted(cand):
            if k - 1 not in picked and k + 1 not in picked:
                picked.add(k)
        dropped = sorted(idx[k] for k in picked)
        trial = [w for k, w in enumerate(idx) if k not in picked]
        while dropped:
            bad = sorted(set(int(j) for j in failing(trial)))
            if not bad:
                break
            back = set()
            for j in bad:
                a, b = trial[j], trial[j + 1]
                inside = [w for w in dropped if a < w < b]
                if not inside and j - 1 not in bad:   # (the first of a run of failing legs: the cause is before)
                    before = [w for w in dropped if w <= a]
                    inside = [before[-1] if before else dropped[0]]
                back.update(inside)
            dropped = [w for w in dropped if w not in back]
            trial = sorted(set(trial) | back)
            for w in back:
                k = trial.index(w)
                key = (w, trial[k - 1], trial[k + 1])
                held[key] = held.get(key, 0) + 1
        idx = trial


def _merge_one_by_one(idx: list[int], along_m, keep: set, failing, min_leg_m: float) -> list[int]:
    """What the batches left: each waypoint still ending a short leg tried alone, shortest leg first, until
    none can go (and tried again once its neighbours change), so that a short leg is left only where dropping
    either end fails the proof (a batch may put one back for a neighbour's sake)."""
    tried: set[tuple[int, int, int]] = set()
    while True:
        cand = sorted((min(along_m[idx[k]] - along_m[idx[k - 1]], along_m[idx[k + 1]] - along_m[idx[k]]), k)
                      for k in range(1, len(idx) - 1)
                      if idx[k] not in keep and (idx[k], idx[k - 1], idx[k + 1]) not in tried)
        for length, k in cand:
            if length >= min_leg_m:
                continue
            trial = idx[:k] + idx[k + 1:]
            if not len(failing(trial)):
                idx = trial
                break
            tried.add((idx[k], idx[k - 1], idx[k + 1]))
        else:
            return idx


def _failing_legs(bad_turn, bad_leg, breaches) -> set[int]:
    """The legs the conversion's verdict (``judge``) fails: the legs short of S_d or over the ceiling or band,
    those breaching the airspace, and both legs at a waypoint turning too sharply."""
    return ({int(j) for j in bad_leg} | {br.index for br in breaches} | {k - 1 for k in bad_turn}
            | {k for k in bad_turn})


def _split(idx: list[int], positions) -> list[int]:
    """Add the curve point midway between each given waypoint and its neighbours."""
    new = set(idx)
    for k in positions:
        for a, b in ((idx[k - 1], idx[k]), (idx[k], idx[k + 1]) if k + 1 < len(idx) else (None, None)):
            if a is not None and b - a > 1:
                new.add((a + b) // 2)
    return sorted(new)


@dataclass(frozen=True)
class Waypoint:
    lat_deg: float
    lon_deg: float
    alt_amsl_m: float
    alt_agl_m: float
    hold_s: float = 0.0     # NAV_WAYPOINT param1: seconds held here (a via point's loiter_s)


def build_waypoints(trajectory, terrain: Terrain, *, frame: str, clearance_m: float, max_turn_deg: float,
                    ceiling_amsl_m: float, tolerance_m: float, airspace=None, max_agl_m: float | None = None,
                    holds_s=(), ground_grid_m: float | None = None, follower=None,
                    speeds_mps=None) -> tuple[list[Waypoint], dict]:
    """Dense curve -> safe waypoints (steps 1-3 of the module docstring). Returns waypoints and notes.

    Every candidate leg is judged by :func:`nica_mission.flight.legs.evaluate`, the flight model ``validate``
    uses: its exact clearance over the conservative terrain, as the leg is flown in ``frame``, terrain
    following over the ground ``ground_grid_m`` names (:func:`nica_mission.flight.model.ground_grid_m`) (and
    its exact height above the lowest terrain, given ``max_agl_m``). ``holds_s``: the hold at each join of the
    trajectory's pieces (its via points). ``follower`` (ArduCopter: :func:`nica_mission.flight.model.
    terrain_follower`) and ``speeds_mps`` (the mission's speed, climb and descent rate): terrain-following legs
    are judged at the altitude the vehicle holds, below its target by its terrain offset's lag where the
    terrain rises (:func:`nica_mission.flight.legs.terrain_lag_m`); a leg the lag alone makes short is lifted
    by the deficit where it is, not split (the lag is the terrain's, not the leg's). Their highest altitude
    (the ceiling, the band's top) is the target's plus the offset's overshoot over falling terrain
    (:func:`nica_mission.flight.legs.terrain_offset_bounds_m`), which the lowering repairs take like any excess.
    """
    dense, joins = trajectory.dense(DENSE_SAMPLES)
    lat, lon = terrain.latlon_from_local(dense[:, 0], dense[:, 1])
    # Check exactly what will be emitted: positions on MISSION_ITEM_INT's 1e-7 degree grid.
    lat, lon = np.round(np.asarray(lat) * 1e7) / 1e7, np.round(np.asarray(lon) * 1e7) / 1e7
    u, v = terrain.pixel_from_latlon(lat, lon)
    ground = terrain.height_at_pixel(u, v)
    if not np.all(np.isfinite(ground)):
        raise MissionError("the trajectory leaves the DTM")
    follow = frame == "terrain"
    alt = dense[:, 2].copy()
    adjusted = lag_lifted = 0
    # What a terrain-following vehicle holds under each curve point (ArduPilot: its own grid, which can lie
    # below the DTM): the flown altitude at a waypoint is that plus the AGL target, alt - ground.
    held = ground
    if follow:
        held = followed_ground_m(terrain, ground_grid_m, lat, lon)
        if not np.all(np.isfinite(held)):
            raise MissionError("the trajectory passes where the vehicle's terrain grid leaves the DTM")
        # A terrain-following vehicle is at held ground + AGL over each waypoint: that must clear the quad there.
        top = terrain.quad_max_at_pixel(u, v)
        low = held + alt - ground - top < clearance_m
        adjusted += int(low.sum())
        alt = np.where(low, top + clearance_m + ground - held, alt)
        if max_agl_m is not None:
            floor = terrain.quad_min_at_pixel(u, v)
            over = (held + alt - ground - floor > max_agl_m) & (floor + max_agl_m - top >= clearance_m)
            adjusted += int(over.sum())
            alt = np.where(over, floor + max_agl_m + ground - held, alt)
    band = math.inf if max_agl_m is None else max_agl_m
    idx = _rdp_pieces(np.column_stack([dense[:, :2], alt]), tolerance_m, joins)
    steps_m = np.hypot(*np.diff(dense[:, :2], axis=0).T)
    spacing_m = float(steps_m.mean())
    local = None
    if airspace is not None and not airspace.empty:
        from .airspace import LocalAirspace, leg_breaches

        local = LocalAirspace.build(airspace, terrain)

    def judge(idx):
        """The flight model's verdict on waypoints at ``idx``: the legs' figures, the waypoints turning too
        sharply, the legs short of S_d or over the ceiling or band, the airspace breaches."""
        legs = Legs.chain(lat[idx], lon[idx], alt[idx], alt[idx] - ground[idx], follow, ground_grid_m,
                          follower if follow else None, speeds_mps)
        profile = offset_profile(terrain, legs)   # (once: the proof and the airspace proof read it)
        fig = evaluate(terrain, legs, profile)
        turn = turn_angles(terrain, lat[idx], lon[idx], alt[idx], legs.follow)
        bad_turn = [k + 1 for k in np.flatnonzero(turn > max_turn_deg)]
        bad_leg = np.flatnonzero((fig.clearance_m < clearance_m) | (fig.max_alt_m > ceiling_amsl_m)
                                 | (fig.max_agl_m > band))
        breaches = [] if local is None else leg_breaches(terrain, legs, airspace, local, profile=profile)
        return fig, bad_turn, bad_leg, breaches

    for _ in range(200):
        fig, bad_turn, bad_leg, breaches = judge(idx)
        if not bad_turn and bad_leg.size == 0 and not breaches:
            idx = merge_short_legs(idx, np.cumsum(np.r_[0.0, steps_m]), set(int(j) for j in joins),
                                   lambda k: _failing_legs(*judge(k)[1:]))
            break
        new_idx = _split(idx, bad_turn) if bad_turn else list(idx)
        for br in breaches:
            a, b = idx[br.index], idx[br.index + 1]
            if b - a <= 1:
                raise MissionError(f"the planned curve {br.detail} {br.zone.describe()} near "
                                   f"{lat[a]:.5f}, {lon[a]:.5f} (buffer {airspace.buffer_m:g} m)")
            new_idx.append((a + b) // 2)
        for leg in bad_leg:
            a, b = idx[leg], idx[leg + 1]
            short = fig.clearance_m[leg] < clearance_m
            # how far the leg must come down: under the ceiling, and within the band over the lowest terrain
            drop = max(fig.max_alt_m[leg] - ceiling_amsl_m, fig.max_agl_m[leg] - band)
            high = drop > 0
            if follow and high:
                # Terrain following carries the vehicle over the leg's terrain at the interpolated AGL: lower
                # the higher AGL target so the flown altitude comes down by the drop, if that end keeps S_d.
                end = a if alt[a] - ground[a] >= alt[b] - ground[b] else b
                lowered = alt[end] - (drop + LIFT_MARGIN_M)
                if held[end] + lowered - ground[end] - float(terrain.quad_max_at_pixel(u[end], v[end])) >= clearance_m:
                    alt[end] = lowered
                    adjusted += 1
                    continue
            if not high and short and fig.lag_m[leg] > 0 and fig.clearance_m[leg] + fig.lag_m[leg] >= clearance_m:
                # Short only by the terrain offset's lag (rising terrain under a terrain-following leg): lift
                # the AGL over the leg by the deficit; splitting would not help, the lag is the terrain's.
                new_idx.extend(_lift(alt, a, b, clearance_m - fig.clearance_m[leg] + LIFT_MARGIN_M, spacing_m,
                                     max_turn_deg))
                adjusted += 1
                lag_lifted += 1
            elif b - a > 1:
                new_idx.append((a + b) // 2)
            elif high and not short and fig.max_agl_m[leg] > band:
                # Neighbouring curve points above the band: lower the curve over the leg with smooth ramps.
                new_idx.extend(_lift(alt, a, b, -(fig.max_agl_m[leg] - band + LIFT_MARGIN_M), spacing_m, max_turn_deg))
                adjusted += 1
            elif not high:
                # Neighbouring curve points and still short (the optimizer's samples straddle a ridge, or the
                # curve descends into an end point whose neighbourhood is higher): lift the curve over the leg
                # by the deficit, with smooth ramps either side so no turn is made sharp. Lifting never lowers
                # a leg; next to an end the lift runs to the end, which the vertical takeoff or landing absorbs.
                lift = clearance_m - fig.clearance_m[leg] + LIFT_MARGIN_M
                if not math.isfinite(lift):
                    raise MissionError(f"leg {leg + 1} leaves the DTM")
                new_idx.extend(_lift(alt, a, b, lift, spacing_m, max_turn_deg))
                adjusted += 1
        idx = sorted(set(new_idx))
    else:
        raise MissionError("could not make every leg safe within 200 refinements")
    hold = dict(zip((int(j) for j in joins), holds_s))
    wps = [Waypoint(float(lat[i]), float(lon[i]), float(alt[i]), float(alt[i] - ground[i]), hold.get(i, 0.0))
           for i in idx]
    return wps, {"adjusted_points": adjusted, "lag_lifts": lag_lifted}


def _rdp_pieces(points: np.ndarray, tolerance_m: float, joins) -> list[int]:
    """:func:`rdp_indices` on each piece between the joins (via points), which are always kept."""
    cuts = [0, *(int(j) for j in joins), len(points) - 1]
    idx = set()
    for a, b in zip(cuts[:-1], cuts[1:]):
        idx.update(int(i) + a for i in rdp_indices(points[a:b + 1], tolerance_m))
    return sorted(idx)


def build_mission(plan_result) -> Mission:
    """Planned trajectory -> :class:`Mission` under the spec's output frame and autopilot."""
    spec, terrain = plan_result.spec, plan_result.terrain
    c, o = spec.constraints, spec.output
    check_frame(o.autopilot, o.frame)
    wps, notes = build_waypoints(plan_result.trajectory, terrain, frame=o.frame, clearance_m=c.clearance_m,
                                 max_turn_deg=c.max_turn_deg, ceiling_amsl_m=c.ceiling_amsl_m,
                                 tolerance_m=o.waypoint_tolerance_m, airspace=spec.airspace, max_agl_m=c.max_agl_m,
                                 holds_s=[v.loiter_s for v in spec.mission.via], ground_grid_m=_ground_grid_m(o.autopilot),
                                 follower=terrain_follower(o.autopilot, spec.vehicle.type),
                                 speeds_mps=(spec.vehicle.cruise_speed_mps, spec.vehicle.climb_rate_mps,
                                             spec.vehicle.descent_rate_mps))
    home_lat, home_lon = spec.mission.launch
    home_alt = round(float(terrain.height_at_latlon(home_lat, home_lon)), 3)
    land_lat, land_lon = spec.mission.landing
    land_ground = float(terrain.height_at_latlon(land_lat, land_lon))
    mission = items_from_waypoints(
        wps, frame=o.frame, autopilot=o.autopilot, vehicle_type=spec.vehicle.type,
        home=(home_lat, home_lon, home_alt), landing=(land_lat, land_lon, land_ground),
        cruise_speed_mps=spec.vehicle.cruise_speed_mps, climb_rate_mps=spec.vehicle.climb_rate_mps,
        descent_rate_mps=spec.vehicle.descent_rate_mps, name=spec.mission.name, takeoff_agl_m=c.takeoff_agl_m,
        # QGC times multirotor missions with hoverSpeed: the spec's cruise speed is what the vehicle flies.
        hover_speed_mps=spec.vehicle.cruise_speed_mps if spec.vehicle.type == "multirotor" else 5.0,
        metadata={**notes, "waypoints": wps})
    # The zones a vehicle fence can hold go with the mission (.plan geoFence, upload): nica_mission.airspace.
    return mission if spec.airspace.empty else replace(mission, fence=spec.airspace.geofence())


def frame_altitude(wp: Waypoint, frame: str, home_alt_amsl_m: float) -> float:
    """Altitude in the item's frame, rounded *up* to the millimetre so rounding never eats clearance."""
    if frame == "terrain":
        value = wp.alt_agl_m
    elif frame == "relative":
        value = wp.alt_amsl_m - home_alt_amsl_m
    else:
        value = wp.alt_amsl_m
    return math.ceil(value * 1000.0 - 1e-6) / 1000.0


def speed_items(vehicle_type: str, autopilot: str, cruise_speed_mps: float, climb_rate_mps: float,
                descent_rate_mps: float) -> list[MissionItem]:
    """DO_CHANGE_SPEED items that make the vehicle fly the plan's speeds instead of its parameters' defaults.

    A multirotor gets its ground speed, and on ArduPilot its climb and descent rates (else WPNAV_SPEED,
    WPNAV_SPEED_UP, WPNAV_SPEED_DN apply: 10, 2.5 and 1.5 m/s by default); a fixed wing its airspeed.
    """
    if vehicle_type == "fixed_wing":
        return [MissionItem(0, MAV_FRAME_MISSION, MAV_CMD_DO_CHANGE_SPEED, param1=float(SPEED_TYPE_AIRSPEED),
                            param2=cruise_speed_mps, param3=-1.0)]
    kinds = [(SPEED_TYPE_GROUNDSPEED, cruise_speed_mps)]
    if rules_for(autopilot).vertical_speed_types:
        kinds += [(SPEED_TYPE_CLIMB, climb_rate_mps), (SPEED_TYPE_DESCENT, descent_rate_mps)]
    return [MissionItem(0, MAV_FRAME_MISSION, MAV_CMD_DO_CHANGE_SPEED, param1=float(kind), param2=float(v),
                        param3=-1.0)
            for kind, v in kinds]


PARAMETER_UNITS = {"WPNAV_SPEED": "cm/s", "WPNAV_SPEED_UP": "cm/s", "WPNAV_SPEED_DN": "cm/s",
                   "LAND_SPEED_HIGH": "cm/s", "WPNAV_ACCEL_Z": "cm/s/s", "WPNAV_TER_MARGIN": "m",
                   "TERRAIN_SPACING": "m", "PSC_JERK_Z": "m/s/s/s"}  # the others m/s

#: of an ArduCopter's :func:`assumed_parameters`, those no mission item sets, so they must be set on the vehicle
#: (rehearse sets them): NAV_LAND descends at LAND_SPEED_HIGH whatever DO_CHANGE_SPEED said (mode_land.cpp); the
#: pace of terrain following is set by WPNAV_ACCEL_Z, WPNAV_TER_MARGIN and TERRAIN_SPACING, the terrain offset's
#: lag by those and PSC_JERK_Z (flight/legs.py TerrainFollower)
ARDUPILOT_NOT_SET_BY_MISSIONS = ("LAND_SPEED_HIGH", "WPNAV_ACCEL_Z", "WPNAV_TER_MARGIN", "TERRAIN_SPACING",
                                 "PSC_JERK_Z")
#: of a PX4 multirotor's: its vertical rates (PX4 1.15 takes DO_CHANGE_SPEED's ground and air speed only:
#: AutopilotRules.vertical_speed_types; the PX4 rehearsal sets them, rehearse/px4.py)
PX4_NOT_SET_BY_MISSIONS = ("MPC_Z_V_AUTO_UP", "MPC_Z_V_AUTO_DN")


def assumed_parameters(vehicle_type: str, autopilot: str, cruise_speed_mps: float, climb_rate_mps: float,
                       descent_rate_mps: float, frame: str | None = None) -> dict[str, float]:
    """The vehicle parameters (in their own units) whose values the plan's speeds stand for.

    The mission sets these speeds (:func:`speed_items`), but the vehicle must be able to hold them, and they
    are what it flies wherever the mission's DO_CHANGE_SPEED does not apply (ArduCopter: WPNAV_* in cm/s,
    AC_WPNav.cpp; ArduPlane: AIRSPEED_CRUISE in m/s; PX4: MPC_XY_CRUISE, MPC_Z_V_AUTO_UP/DN, FW_AIRSPD_TRIM
    in m/s). An ArduCopter mission in the terrain ``frame`` is timed at the pace of its terrain following,
    which WPNAV_ACCEL_Z, WPNAV_TER_MARGIN and TERRAIN_SPACING set, and proven below its target by the lag of
    its terrain offset, which those and PSC_JERK_Z (the square-root controller's linear part) set
    (:class:`flight.legs.TerrainFollower`).
    """
    if vehicle_type == "fixed_wing":
        return {"AIRSPEED_CRUISE": cruise_speed_mps} if autopilot == "ardupilot" else {"FW_AIRSPD_TRIM":
                                                                                          cruise_speed_mps}
    if autopilot == "px4":
        return {"MPC_XY_CRUISE": cruise_speed_mps, "MPC_Z_V_AUTO_UP": climb_rate_mps,
                "MPC_Z_V_AUTO_DN": descent_rate_mps}
    # NAV_LAND descends at LAND_SPEED_HIGH (WPNAV_SPEED_DN's parameter value when 0), not at a DO_CHANGE_SPEED
    # descent rate (mode_land.cpp land_run_vertical_control; seen on ArduCopter 4.7 SITL)
    params = {"WPNAV_SPEED": round(cruise_speed_mps * 100.0, 1), "WPNAV_SPEED_UP": round(climb_rate_mps * 100.0, 1),
              "WPNAV_SPEED_DN": round(descent_rate_mps * 100.0, 1),
              "LAND_SPEED_HIGH": round(descent_rate_mps * 100.0, 1)}
    if frame == "terrain":
        from .flight.legs import ARDUCOPTER_TERRAIN as f

        params.update({"WPNAV_ACCEL_Z": round(f.accel_z_mps2 * 100.0, 1), "WPNAV_TER_MARGIN": f.margin_m,
                       "TERRAIN_SPACING": f.grid_spacing_m, "PSC_JERK_Z": f.jerk_z_mps3})
    return params


#: NAV_TAKEOFF's minimum pitch (param1) in the fixed-wing missions written here
FIXED_WING_TAKEOFF_PITCH_DEG = 15.0


def items_from_waypoints(wps, *, frame: str, autopilot: str, vehicle_type: str, home, landing,
                         cruise_speed_mps: float, hover_speed_mps: float = 5.0, name: str = "",
                         metadata=None, climb_rate_mps: float | None = None,
                         descent_rate_mps: float | None = None, takeoff_agl_m: float | None = None) -> Mission:
    """Waypoints (the first at the launch at takeoff altitude, the last above the landing) -> Mission.

    A fixed wing's first waypoint is the top of its climb-out, away from home (``planner.fixed_wing_ends``):
    NAV_TAKEOFF is then written at home, at ``takeoff_agl_m`` above it when given, followed by that waypoint.

    Given the vertical rates, the mission starts with :func:`speed_items`, before NAV_TAKEOFF so that the
    takeoff climbs at the planned rate too.
    """
    code = FRAME_CODES[frame]
    items = [home_item(home)] if rules_for(autopilot).home_item else []
    if climb_rate_mps is not None and descent_rate_mps is not None:
        items += speed_items(vehicle_type, autopilot, cruise_speed_mps, climb_rate_mps, descent_rate_mps)
    first = wps[0]
    pitch = FIXED_WING_TAKEOFF_PITCH_DEG if vehicle_type == "fixed_wing" else 0.0
    # Yaw (param4): PX4 reads NaN as "keep the heading mode" and 0 as north; ArduPilot does not use it on these
    # commands and stores NaN as 0, and Mission Planner refuses a .waypoints line holding NaN: 0 for ArduPilot.
    yaw = 0.0 if autopilot == "ardupilot" else NAN
    # A fixed wing's curve starts at the top of its climb-out, away from home (planner.fixed_wing_ends): the
    # takeoff is written at home (ArduPlane ignores its position) and the curve's start is the waypoint it
    # climbs out towards.
    away = vehicle_type == "fixed_wing" and (abs(first.lat_deg - home[0]) > 1e-5 or abs(first.lon_deg - home[1]) > 1e-5)
    at = (home[0], home[1]) if away else (first.lat_deg, first.lon_deg)
    # (at the planned takeoff altitude: a curve start the conversion lifted is then climbed to, and judged)
    top = first if not (away and takeoff_agl_m is not None) else Waypoint(home[0], home[1], home[2] + takeoff_agl_m,
                                                                         takeoff_agl_m)
    z_takeoff = frame_altitude(top, frame, home[2])
    items.append(MissionItem(0, code, MAV_CMD_NAV_TAKEOFF, param1=pitch, param4=yaw, x=deg_e7(at[0]),
                             y=deg_e7(at[1]), z=z_takeoff))
    for wp in (wps if away else wps[1:]):
        items.append(MissionItem(0, code, MAV_CMD_NAV_WAYPOINT, param1=float(wp.hold_s), param4=yaw,
                                 x=deg_e7(wp.lat_deg),
                                 y=deg_e7(wp.lon_deg), z=frame_altitude(wp, frame, home[2])))
    land_alt = {"terrain": 0.0, "relative": landing[2] - home[2], "amsl": landing[2]}[frame]
    items.append(MissionItem(0, code, MAV_CMD_NAV_LAND, param4=yaw, x=deg_e7(landing[0]), y=deg_e7(landing[1]),
                             z=round(land_alt, 3)))
    return Mission(items=renumber(items), home=(float(home[0]), float(home[1]), _home_alt(home[2])),
                   autopilot=autopilot, vehicle_type=vehicle_type, cruise_speed_mps=cruise_speed_mps,
                   hover_speed_mps=hover_speed_mps, name=name, metadata=dict(metadata or {}))


def _home_alt(alt_m) -> float:
    return round(float(alt_m), 3)


def home_item(home) -> MissionItem:
    """ArduPilot's seq-0 item for a planned home (lat_deg, lon_deg, alt_amsl_m): the one way it is written."""
    return MissionItem(0, MAV_FRAME_GLOBAL, MAV_CMD_NAV_WAYPOINT, x=deg_e7(home[0]), y=deg_e7(home[1]),
                       z=_home_alt(home[2]))


def summarize(mission: Mission, spec, report=None) -> dict:
    """Figures of a built mission against its spec, all from the flight model (what ``plan`` prints and
    ``--json`` returns): ``report`` is the mission's :class:`~nica_mission.flight.ValidationReport` under the
    spec's limits (computed when not given). ``min_clearance_m`` is over the whole flown path against the
    conservative terrain, in every frame; ``max_alt_amsl_m`` the highest flown altitude."""
    from .flight import Limits, validate

    if report is None:
        from .planner import load_terrain_for

        report = validate(mission, load_terrain_for(spec), Limits.from_spec(spec))
    c = spec.constraints
    wps = mission.metadata.get("waypoints")
    return {"feasible": report.ok, "length_m": round(report.length_m, 1),
            "flight_time_s": None if report.flight_time_s is None else round(report.flight_time_s, 1),
            "min_clearance_m": round(report.min_clearance_m, 2), "clearance_m": c.clearance_m,
            "clearance_reference": "conservative terrain", "max_turn_deg": round(report.max_turn_deg, 2),
            "max_turn_limit_deg": c.max_turn_deg, "max_alt_amsl_m": round(report.max_amsl_m, 1),
            "ceiling_amsl_m": c.ceiling_amsl_m,
            "waypoints": len(wps) if wps is not None else sum(it.command == MAV_CMD_NAV_WAYPOINT
                                                              for it in mission.mission_items),
            "items": len(mission.items), "frame": spec.output.frame, "autopilot": mission.autopilot,
            "adjusted_points": int(mission.metadata.get("adjusted_points", 0)),
            **_band_summary(spec, report),
            "vehicle_parameters": assumed_parameters(spec.vehicle.type, mission.autopilot,
                                                     spec.vehicle.cruise_speed_mps, spec.vehicle.climb_rate_mps,
                                                     spec.vehicle.descent_rate_mps, spec.output.frame)}


def mean_agl_m(report, terrain: Terrain) -> float:
    """The flown path's mean height above the DTM (bilinear), weighted by horizontal distance: the figure
    ``planner.agl_weight_s_per_m`` trades against time (sampled every quarter cell: a figure, not a proof)."""
    from .flight.legs import sample

    legs, _ = report.flown.legs()
    if not len(legs):
        return math.nan
    s = sample(terrain, legs)
    same = s.leg[1:] == s.leg[:-1]
    w = np.diff(s.dist_m)[same]
    mid = 0.5 * (s.alt_m - s.ground_m)[1:][same] + 0.5 * (s.alt_m - s.ground_m)[:-1][same]
    return float((w * mid).sum() / w.sum()) if w.sum() > 0 else math.nan


def _band_summary(spec, report) -> dict:
    """The band, endurance and via figures of a summary, only where the spec asks for them."""
    c, out = spec.constraints, {}
    if c.max_agl_m is not None:
        out.update(max_agl_m=round(report.max_agl_m, 2), max_agl_limit_m=c.max_agl_m,
                   max_agl_reference="lowest terrain")
    if c.max_flight_time_s is not None:
        out.update(max_flight_time_s=c.max_flight_time_s, reserve_s=c.reserve_s)
    if spec.mission.via:
        out["via_points"] = len(spec.mission.via)
    return out
