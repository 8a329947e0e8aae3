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
3. Per frame, make the *flown* legs safe:

   * terrain frame: the vehicle holds the AGL target interpolated along each leg, so every waypoint needs
     AGL >= S_d (a waypoint below is lifted to S_d), and the highest terrain a leg can meet plus its higher AGL
     must stay under the ceiling (else a curve point is put back);
   * AMSL and relative frames: the leg is a straight 3-D line; its conservative clearance
     (:meth:`Terrain.leg_clearance`) must be >= S_d. A failing leg gets the curve point in its middle; a leg
     between two neighbouring curve points that still fails has its low end lifted by the deficit.

4. Items: for ArduPilot a home item at seq 0 (replaced by the vehicle's own home, MAVLINK.md), then
   NAV_TAKEOFF at the launch, the NAV_WAYPOINTs (the last one above the landing station) and NAV_LAND.
   PX4 gets no home item and never the terrain frame.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from .errors import MissionError
from .terrain import Terrain
from .trajectory import bezier_points, segment_lengths, segment_times_s, turn_angles_deg

MAV_FRAME_GLOBAL = 0
MAV_FRAME_GLOBAL_RELATIVE_ALT = 3
MAV_FRAME_GLOBAL_TERRAIN_ALT = 10
FRAME_CODES = {"amsl": MAV_FRAME_GLOBAL, "relative": MAV_FRAME_GLOBAL_RELATIVE_ALT,
               "terrain": MAV_FRAME_GLOBAL_TERRAIN_ALT}
FRAME_NAMES = {v: k for k, v in FRAME_CODES.items()}

MAV_CMD_NAV_WAYPOINT = 16
MAV_CMD_NAV_LAND = 21
MAV_CMD_NAV_TAKEOFF = 22
MAV_CMD_DO_CHANGE_SPEED = 178
MAV_FRAME_MISSION = 2
# DO_CHANGE_SPEED param1 (SPEED_TYPE): ArduCopter mode_auto.cpp do_change_speed takes 0/1 (horizontal),
# 2 (climb) and 3 (descent); ArduPlane and PX4 take the horizontal ones.
SPEED_TYPE_AIRSPEED, SPEED_TYPE_GROUNDSPEED, SPEED_TYPE_CLIMB, SPEED_TYPE_DESCENT = 0, 1, 2, 3
NAV_COMMANDS = {MAV_CMD_NAV_WAYPOINT: "NAV_WAYPOINT", MAV_CMD_NAV_LAND: "NAV_LAND",
                MAV_CMD_NAV_TAKEOFF: "NAV_TAKEOFF"}

MAV_AUTOPILOT_ARDUPILOTMEGA = 3
MAV_AUTOPILOT_PX4 = 12
AUTOPILOT_CODES = {"ardupilot": MAV_AUTOPILOT_ARDUPILOTMEGA, "px4": MAV_AUTOPILOT_PX4}
MAV_TYPE_FIXED_WING = 1
MAV_TYPE_QUADROTOR = 2
VEHICLE_CODES = {"fixed_wing": MAV_TYPE_FIXED_WING, "multirotor": MAV_TYPE_QUADROTOR}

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

    @property
    def has_home_item(self) -> bool:
        return self.autopilot == "ardupilot"

    @property
    def mission_items(self) -> tuple[MissionItem, ...]:
        """The items after the home placeholder (what a .plan lists)."""
        return self.items[1:] if self.has_home_item else self.items


def renumber(items) -> tuple[MissionItem, ...]:
    """Items with seq = position and exactly the first one current (what mavsdk's uploader requires)."""
    from dataclasses import replace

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


@dataclass(frozen=True)
class LegReport:
    """Figures of the flown legs of a mission (one entry per leg between consecutive waypoints)."""

    clearance_m: np.ndarray     # smallest height above the conservative terrain (terrain frame: AGL)
    max_amsl_m: np.ndarray      # highest altitude AMSL the vehicle can reach on the leg
    turn_deg: np.ndarray        # turn at each interior waypoint

    @property
    def min_clearance_m(self) -> float:
        return float(self.clearance_m.min()) if self.clearance_m.size else math.inf


def flown_legs(terrain: Terrain, lat, lon, alt_amsl, alt_agl, frame: str) -> LegReport:
    """Clearance of the straight legs between consecutive waypoints, flown under ``frame``'s meaning.

    Terrain frame: the vehicle follows the terrain at the interpolated AGL target, so the clearance is the
    smaller end AGL and the highest AMSL is the highest terrain on the leg plus the larger end AGL. AMSL and
    relative frames: the straight 3-D leg against the conservative terrain (:meth:`Terrain.leg_clearance`).
    """
    lat, lon = np.asarray(lat, float), np.asarray(lon, float)
    alt_amsl, alt_agl = np.asarray(alt_amsl, float), np.asarray(alt_agl, float)
    u, v = terrain.pixel_from_latlon(lat, lon)
    x, y = terrain.local_from_latlon(lat, lon)
    # Turns: in 3-D for straight legs; in the terrain frame the vertical motion is the terrain's, not the
    # plan's, so only the horizontal turn is the plan's to respect.
    pts = np.stack([x, y, np.zeros_like(x) if frame == "terrain" else alt_amsl], axis=1)
    turn = turn_angles_deg(pts)
    if frame == "terrain":
        top, _, _ = terrain.leg_clearance(u[:-1], v[:-1], 0.0, u[1:], v[1:], 0.0)
        max_terrain = -top
        clearance = np.minimum(alt_agl[:-1], alt_agl[1:])
        clearance = np.where(np.isfinite(max_terrain), clearance, -np.inf)
        max_amsl = max_terrain + np.maximum(alt_agl[:-1], alt_agl[1:])
    else:
        clearance, _, _ = terrain.leg_clearance(u[:-1], v[:-1], alt_amsl[:-1], u[1:], v[1:], alt_amsl[1:])
        max_amsl = np.maximum(alt_amsl[:-1], alt_amsl[1:])
    return LegReport(clearance, max_amsl, turn)


def build_waypoints(trajectory, terrain: Terrain, *, frame: str, clearance_m: float, max_turn_deg: float,
                    ceiling_amsl_m: float, tolerance_m: float) -> tuple[list[Waypoint], dict]:
    """Dense curve -> safe waypoints (steps 1-3 of the module docstring). Returns waypoints and notes."""

    dense = bezier_points(trajectory.control_points, DENSE_SAMPLES)
    lat, lon = terrain.latlon_from_local(dense[:, 0], dense[:, 1])
    # Check exactly what will be emitted: positions on MISSION_ITEM_INT's 1e-7 degree grid.
    lat, lon = np.round(np.asarray(lat) * 1e7) / 1e7, np.round(np.asarray(lon) * 1e7) / 1e7
    ground = terrain.height_at_latlon(lat, lon)
    if not np.all(np.isfinite(ground)):
        raise MissionError("the trajectory leaves the DTM")
    alt = dense[:, 2].copy()
    adjusted = 0
    if frame == "terrain":
        low = alt - ground < clearance_m
        adjusted += int(low.sum())
        alt = np.where(low, ground + clearance_m, alt)
    idx = list(rdp_indices(np.column_stack([dense[:, :2], alt]), tolerance_m))
    for _ in range(200):
        rep = flown_legs(terrain, lat[idx], lon[idx], alt[idx], alt[idx] - ground[idx], frame)
        bad_turn = [k + 1 for k in np.flatnonzero(rep.turn_deg > max_turn_deg)]
        bad_leg = np.flatnonzero((rep.clearance_m < clearance_m) | (rep.max_amsl_m > ceiling_amsl_m))
        if not bad_turn and bad_leg.size == 0:
            break
        new_idx = _split(idx, bad_turn) if bad_turn else list(idx)
        for leg in bad_leg:
            a, b = idx[leg], idx[leg + 1]
            if frame == "terrain" and rep.max_amsl_m[leg] > ceiling_amsl_m:
                # Terrain following carries the vehicle over the leg's highest terrain at the interpolated
                # AGL: lower the higher AGL target so terrain + AGL stays under the ceiling, while it keeps S_d.
                end = a if alt[a] - ground[a] >= alt[b] - ground[b] else b
                lowered = alt[end] - (rep.max_amsl_m[leg] - ceiling_amsl_m + 0.01)
                if lowered - ground[end] >= clearance_m:
                    alt[end] = lowered
                    adjusted += 1
                    continue
            if b - a > 1:
                new_idx.append((a + b) // 2)
            elif frame != "terrain" and rep.clearance_m[leg] < clearance_m:
                # Neighbouring curve points and still short: lift the leg's low end by the deficit.
                lift = clearance_m - rep.clearance_m[leg] + 0.01
                end = a if alt[a] <= alt[b] else b
                alt[end] += lift
                adjusted += 1
            elif frame == "terrain":
                raise MissionError(f"leg {leg + 1}: the terrain under it leaves less than clearance "
                                   f"{clearance_m:g} m below the ceiling {ceiling_amsl_m:g} m AMSL")
            else:
                raise MissionError(f"leg {leg + 1} cannot meet the ceiling {ceiling_amsl_m:g} m AMSL")
        idx = sorted(set(new_idx))
    else:
        raise MissionError("could not make every leg safe within 200 refinements")
    wps = [Waypoint(float(lat[i]), float(lon[i]), float(alt[i]), float(alt[i] - ground[i])) for i in idx]
    local = np.column_stack([dense[idx, :2], alt[idx]])
    return wps, {"adjusted_points": adjusted, "report": rep, "local": local}


def build_mission(plan_result) -> Mission:
    """Planned trajectory -> :class:`Mission` under the spec's output frame and autopilot."""
    spec, terrain = plan_result.spec, plan_result.terrain
    c, o = spec.constraints, spec.output
    if o.autopilot == "px4" and o.frame == "terrain":
        raise MissionError("PX4 rejects terrain-frame items: use --frame amsl (or relative)")
    wps, notes = build_waypoints(plan_result.trajectory, terrain, frame=o.frame, clearance_m=c.clearance_m,
                                 max_turn_deg=c.max_turn_deg, ceiling_amsl_m=c.ceiling_amsl_m,
                                 tolerance_m=o.waypoint_tolerance_m)
    home_lat, home_lon = spec.mission.launch
    home_alt = round(float(terrain.height_at_latlon(home_lat, home_lon)), 3)
    land_lat, land_lon = spec.mission.landing
    land_ground = float(terrain.height_at_latlon(land_lat, land_lon))
    return items_from_waypoints(
        wps, frame=o.frame, autopilot=o.autopilot, vehicle_type=spec.vehicle.type,
        home=(home_lat, home_lon, home_alt), landing=(land_lat, land_lon, land_ground),
        cruise_speed_mps=spec.vehicle.cruise_speed_mps, climb_rate_mps=spec.vehicle.climb_rate_mps,
        descent_rate_mps=spec.vehicle.descent_rate_mps, name=spec.mission.name,
        # QGC times multirotor missions with hoverSpeed: the spec's cruise speed is what the vehicle flies.
        hover_speed_mps=spec.vehicle.cruise_speed_mps if spec.vehicle.type == "multirotor" else 5.0,
        metadata={**notes, "waypoints": wps})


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
    if autopilot == "ardupilot":
        kinds += [(SPEED_TYPE_CLIMB, climb_rate_mps), (SPEED_TYPE_DESCENT, descent_rate_mps)]
    return [MissionItem(0, MAV_FRAME_MISSION, MAV_CMD_DO_CHANGE_SPEED, param1=float(kind), param2=float(v),
                        param3=-1.0)
            for kind, v in kinds]


PARAMETER_UNITS = {"WPNAV_SPEED": "cm/s", "WPNAV_SPEED_UP": "cm/s", "WPNAV_SPEED_DN": "cm/s",
                   "LAND_SPEED_HIGH": "cm/s"}  # the others m/s


def assumed_parameters(vehicle_type: str, autopilot: str, cruise_speed_mps: float, climb_rate_mps: float,
                       descent_rate_mps: float) -> dict[str, float]:
    """The vehicle parameters (in their own units) whose values the plan's speeds stand for.

    The mission sets these speeds (:func:`speed_items`), but the vehicle must be able to hold them, and they
    are what it flies wherever the mission's DO_CHANGE_SPEED does not apply (ArduCopter: WPNAV_* in cm/s,
    AC_WPNav.cpp; ArduPlane: AIRSPEED_CRUISE in m/s; PX4: MPC_XY_CRUISE, MPC_Z_V_AUTO_UP/DN, FW_AIRSPD_TRIM
    in m/s).
    """
    if vehicle_type == "fixed_wing":
        return {"AIRSPEED_CRUISE": cruise_speed_mps} if autopilot == "ardupilot" else {"FW_AIRSPD_TRIM":
                                                                                          cruise_speed_mps}
    if autopilot == "px4":
        return {"MPC_XY_CRUISE": cruise_speed_mps, "MPC_Z_V_AUTO_UP": climb_rate_mps,
                "MPC_Z_V_AUTO_DN": descent_rate_mps}
    # NAV_LAND descends at LAND_SPEED_HIGH (WPNAV_SPEED_DN's parameter value when 0), not at a DO_CHANGE_SPEED
    # descent rate (mode_land.cpp land_run_vertical_control; seen on ArduCopter 4.7 SITL)
    return {"WPNAV_SPEED": round(cruise_speed_mps * 100.0, 1), "WPNAV_SPEED_UP": round(climb_rate_mps * 100.0, 1),
            "WPNAV_SPEED_DN": round(descent_rate_mps * 100.0, 1),
            "LAND_SPEED_HIGH": round(descent_rate_mps * 100.0, 1)}


def items_from_waypoints(wps, *, frame: str, autopilot: str, vehicle_type: str, home, landing,
                         cruise_speed_mps: float, hover_speed_mps: float = 5.0, name: str = "",
                         metadata=None, climb_rate_mps: float | None = None,
                         descent_rate_mps: float | None = None) -> Mission:
    """Waypoints (the first at the launch at takeoff altitude, the last above the landing) -> Mission.

    Given the vertical rates, the mission starts with :func:`speed_items`, before NAV_TAKEOFF so that the
    takeoff climbs at the planned rate too.
    """
    code = FRAME_CODES[frame]
    items = []
    if autopilot == "ardupilot":
        items.append(MissionItem(0, MAV_FRAME_GLOBAL, MAV_CMD_NAV_WAYPOINT, x=deg_e7(home[0]), y=deg_e7(home[1]),
                                 z=round(home[2], 3)))
    if climb_rate_mps is not None and descent_rate_mps is not None:
        items += speed_items(vehicle_type, autopilot, cruise_speed_mps, climb_rate_mps, descent_rate_mps)
    first = wps[0]
    pitch = 15.0 if vehicle_type == "fixed_wing" else 0.0
    items.append(MissionItem(0, code, MAV_CMD_NAV_TAKEOFF, param1=pitch, param4=NAN, x=deg_e7(first.lat_deg),
                             y=deg_e7(first.lon_deg), z=frame_altitude(first, frame, home[2])))
    for wp in wps[1:]:
        items.append(MissionItem(0, code, MAV_CMD_NAV_WAYPOINT, param4=NAN, x=deg_e7(wp.lat_deg),
                                 y=deg_e7(wp.lon_deg), z=frame_altitude(wp, frame, home[2])))
    land_alt = {"terrain": 0.0, "relative": landing[2] - home[2], "amsl": landing[2]}[frame]
    items.append(MissionItem(0, code, MAV_CMD_NAV_LAND, param4=NAN, x=deg_e7(landing[0]), y=deg_e7(landing[1]),
                             z=round(land_alt, 3)))
    return Mission(items=renumber(items), home=(float(home[0]), float(home[1]), round(float(home[2]), 3)),
                   autopilot=autopilot, vehicle_type=vehicle_type, cruise_speed_mps=cruise_speed_mps,
                   hover_speed_mps=hover_speed_mps, name=name, metadata=dict(metadata or {}))


def summarize(mission: Mission, spec) -> dict:
    """Figures of a built mission against its spec: what the CLI prints and ``--json`` returns.

    Flight time uses the same model as the objective (cruise speed horizontally, climb and descent rates
    vertically) over the waypoint legs, plus the vertical takeoff and landing.
    """

    wps = mission.metadata["waypoints"]
    rep: LegReport = mission.metadata["report"]
    c, v = spec.constraints, spec.vehicle
    pts = mission.metadata["local"]  # local metric frame, where the report's turn angles were computed
    length = float(segment_lengths(pts).sum())
    t = float(segment_times_s(pts, v.cruise_speed_mps, v.climb_rate_mps, v.descent_rate_mps).sum())
    t += c.takeoff_agl_m / v.climb_rate_mps + (wps[-1].alt_agl_m) / v.descent_rate_mps
    max_turn = float(rep.turn_deg.max()) if rep.turn_deg.size else 0.0
    max_amsl = float(rep.max_amsl_m.max())
    feasible = (rep.min_clearance_m >= c.clearance_m and max_turn <= c.max_turn_deg + 1e-9
                and max_amsl <= c.ceiling_amsl_m + 1e-9)
    return {"feasible": bool(feasible), "length_m": round(length, 1), "flight_time_s": round(t, 1),
            "min_clearance_m": round(rep.min_clearance_m, 2), "clearance_m": c.clearance_m,
            "max_turn_deg": round(max_turn, 2), "max_turn_limit_deg": c.max_turn_deg,
            "max_alt_amsl_m": round(max_amsl, 1), "ceiling_amsl_m": c.ceiling_amsl_m,
            "waypoints": len(wps), "items": len(mission.items), "frame": spec.output.frame,
            "autopilot": mission.autopilot, "adjusted_points": int(mission.metadata.get("adjusted_points", 0))}
