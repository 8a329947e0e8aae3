"""An independent check of emitted missions: reads the .plan JSON and the DTM with rasterio directly.

Nothing here imports nica_mission. The mission is flown from first principles (MAVLINK.md, ArduCopter's
mode_auto): a vertical climb at home to NAV_TAKEOFF's altitude (PX4 then flies level to the takeoff point),
every leg under its destination's frame -- straight between AMSL (or home-relative) altitudes, or, in the
terrain frame, the ground the vehicle holds plus the AGL interpolated along the leg -- then NAV_LAND's
level transit at the current altitude and a vertical descent. The ground an ArduPilot vehicle (firmwareType
3) holds is its own terrain grid, filled from the DTM by the ground station (:class:`ApGrid`, from
AP_Terrain.cpp and AP_Common/Location.cpp); any other autopilot's is the bilinear DTM. Along every flown leg, resampled from the raw
raster, the altitude must clear the *conservative terrain* (the highest of the four cell centres around the
point, which bounds both the bilinear and the nearest-cell reading) by S_d, and stay under the ceiling; with an
altitude band, stay within ``max_agl_m`` of the *lowest* of those four cell centres. Via points must each be
passed by a positioned item within half a metre, in order, holding (param1) at least the time asked. The flight
time (:func:`flight_time_s`) is computed here from the same first principles: the vertical climb, every leg at
the slower of its horizontal run at the cruise speed and its rise or fall at the climb or descent rate (terrain
following over the DTM profile resampled every half cell), the holds, and the vertical landing with the
autopilot's slow final metres (ArduCopter LAND_ALT_LOW 10 m at LAND_SPEED 0.5 m/s, PX4 MPC_LAND_ALT2 5 m at
MPC_LAND_SPEED 0.7 m/s: their parameter defaults).
It is the referee the planner's own proof must satisfy.

An ArduCopter (ArduPilot, not a fixed wing) does not hold ground + AGL on terrain-frame legs: AC_WPNav adds the
terrain under it as an offset AC_PosControl shapes (:class:`TerrainOffset`, a time-stepped simulation of
AC_WPNav::advance_wp_target_along_track, AC_PosControl::update_pos_offset_z / pos_offset_z_scaler and
AP_Math/control.cpp's shaping at their defaults), so where the terrain rises it flies below that by the
simulated lag, and its clearance is judged there (a vehicle above its target is not credited); where it falls
the same offset leaves the vehicle above that, and the ceiling and the band's upper edge are judged at the
highest it flies (ground + AGL + the simulated overshoot).

A fixed wing (vehicleType 1) is flown as ArduPlane flies it (ArduPlane/commands_logic.cpp do_takeoff,
AP_Landing's glide slope): from the ground at home it climbs straight towards the next positioned item at
NAV_TAKEOFF's pitch (param1, 4 degrees when 0), no steeper than ``climb_gradient``, to the takeoff altitude;
NAV_LAND is the straight line from the last waypoint down to the ground at the landing point. These two legs
meet the ground, so they must stay out of the conservative terrain (clearance >= 0) wherever they are above
the conservative terrain at their ground end (closer to the ground is the ground roll or the flare), and they
do not count for S_d.
"""

from __future__ import annotations

import json
import math
from bisect import bisect_right

import numpy as np
import rasterio
from pyproj import Geod

_GEOD = Geod(ellps="WGS84")
FIRMWARE_ARDUPILOT = 3   # MAV_AUTOPILOT_ARDUPILOTMEGA, QGC's firmwareType


class ApGrid:
    """ArduPilot's terrain database as the vehicle uses it (TERRAIN_SPACING ``spacing_m``).

    AP_Terrain.cpp ``calculate_grid_info``: the reference is the whole degree at or below the location
    (``(lat - (lat < 0 ? 9999999 : 0)) / 10000000`` in 1e-7 degree), the offset from it is
    ``Location::get_distance_NE`` (north: 1e-7 degree * LOCATION_SCALING_FACTOR; east: the same times
    ``longitude_scale`` of the mean of both latitudes, cos(lat) at least 0.01), the cell is offset / spacing
    truncated and ``frac`` the rest; ``height_amsl`` interpolates the cell's four points bilinearly. Grid
    point (i, j) lies at ``Location::offset(i * spacing, j * spacing)`` of the reference (north: / scaling
    factor; east: also / longitude_scale at the latitude halfway). Its height is what the ground station
    sends, the contract of our terrain server: the DTM's bilinear height there rounded to the metre."""

    SCALING = 0.011131884502145034   # AP_Common/Location.h LOCATION_SCALING_FACTOR, m per 1e-7 degree

    def __init__(self, raster: "Raster", spacing_m: float = 100.0):
        self.raster, self.spacing = raster, spacing_m

    @staticmethod
    def _lon_scale(lat_e7):
        return np.maximum(np.cos(np.radians(lat_e7 * 1e-7)), 0.01)

    def _point(self, ref_lat, ref_lon, i, j):
        dlat = i * self.spacing / self.SCALING
        dlon = j * self.spacing / self.SCALING / self._lon_scale(ref_lat + dlat / 2)
        return np.round(self.raster.read((ref_lat + dlat) * 1e-7, (ref_lon + dlon) * 1e-7)[0])

    def ground(self, lat, lon):
        lat_e7, lon_e7 = np.asarray(lat, float) * 1e7, np.asarray(lon, float) * 1e7
        ref_lat, ref_lon = np.floor(lat_e7 / 1e7) * 1e7, np.floor(lon_e7 / 1e7) * 1e7
        north = (lat_e7 - ref_lat) * self.SCALING / self.spacing
        east = (lon_e7 - ref_lon) * self.SCALING * self._lon_scale((lat_e7 + ref_lat) / 2) / self.spacing
        i, j = np.floor(north), np.floor(east)
        fx, fy = north - i, east - j
        return (self._point(ref_lat, ref_lon, i, j) * (1 - fx) * (1 - fy)
                + self._point(ref_lat, ref_lon, i + 1, j) * fx * (1 - fy)
                + self._point(ref_lat, ref_lon, i, j + 1) * (1 - fx) * fy
                + self._point(ref_lat, ref_lon, i + 1, j + 1) * fx * fy)


class Raster:
    def __init__(self, path):
        with rasterio.open(path) as ds:
            self.h = ds.read(1).astype(float)
            if ds.nodata is not None:
                self.h[self.h == ds.nodata] = np.nan
            self.inv = ~ds.transform
            assert ds.crs.to_epsg() == 4326, "the referee reads geographic DTMs"
        self.rows, self.cols = self.h.shape

    def cell_deg(self):
        return 1.0 / abs(self.inv.a)

    def read(self, lat, lon):
        """(bilinear, nearest-cell) heights; the half-cell rim repeats the edge cells; NaN off the raster."""
        col, row = self.inv @ (np.asarray(lon, float), np.asarray(lat, float))
        col, row = np.asarray(col), np.asarray(row)
        inside = (col >= 0) & (col <= self.cols) & (row >= 0) & (row <= self.rows)
        ni = np.clip(np.floor(row).astype(int), 0, self.rows - 1)
        nj = np.clip(np.floor(col).astype(int), 0, self.cols - 1)
        nearest = self.h[ni, nj]
        fu = np.clip(col - 0.5, 0, self.cols - 1)
        fv = np.clip(row - 0.5, 0, self.rows - 1)
        j0 = np.minimum(np.floor(fu).astype(int), self.cols - 2)
        i0 = np.minimum(np.floor(fv).astype(int), self.rows - 2)
        tu, tv = fu - j0, fv - i0
        bil = ((self.h[i0, j0] * (1 - tu) + self.h[i0, j0 + 1] * tu) * (1 - tv)
               + (self.h[i0 + 1, j0] * (1 - tu) + self.h[i0 + 1, j0 + 1] * tu) * tv)
        return np.where(inside, bil, np.nan), np.where(inside, nearest, np.nan)

    def heights(self, lat, lon):
        """max(bilinear, nearest-cell) height at each point; NaN off the raster."""
        return np.maximum(*self.read(lat, lon))

    def _corners(self, lat, lon):
        """The four cell centres around each point (edge cells repeated over the rim), stacked, and whether
        each point is on the raster."""
        col, row = self.inv @ (np.asarray(lon, float), np.asarray(lat, float))
        fu, fv = np.asarray(col) - 0.5, np.asarray(row) - 0.5
        j0 = np.clip(np.floor(fu).astype(int), -1, self.cols - 1)
        i0 = np.clip(np.floor(fv).astype(int), -1, self.rows - 1)
        corners = np.stack([self.h[np.clip(i0 + di, 0, self.rows - 1), np.clip(j0 + dj, 0, self.cols - 1)]
                            for di in (0, 1) for dj in (0, 1)])
        inside = (col >= 0) & (col <= self.cols) & (row >= 0) & (row <= self.rows)
        return corners, inside

    def conservative(self, lat, lon):
        """The highest of the four cell centres around each point; NaN off the raster."""
        corners, inside = self._corners(lat, lon)
        return np.where(inside, corners.max(axis=0), np.nan)

    def lowest(self, lat, lon):
        """The lowest of the four cell centres around each point (what an upper AGL limit is judged over)."""
        corners, inside = self._corners(lat, lon)
        return np.where(inside, corners.min(axis=0), np.nan)


def nav_points(plan_path):
    """(lat, lon, z, frame, command, param1) of every positioned item, the planned home, the firmware type
    and whether the vehicle is a fixed wing."""
    with open(plan_path) as fh:
        doc = json.load(fh)
    items = doc["mission"]["items"]
    home = doc["mission"]["plannedHomePosition"]
    pts = [(it["params"][4], it["params"][5], it["params"][6], it["frame"], it["command"], it["params"][0] or 0.0)
           for it in items if it["command"] in (16, 21, 22)]
    return pts, home, doc["mission"]["firmwareType"], doc["mission"]["vehicleType"] == 1


def nav_speeds(plan_path):
    """(speed, climb, descent) in force at every positioned item of :func:`nav_points`: ArduCopter's
    WPNAV_SPEED, _UP, _DN defaults (10, 2.5, 1.5 m/s) until a DO_CHANGE_SPEED (178: param1 0/1 speed, 2
    climb, 3 descent, param2 the value; 0 or -1 keeps it) changes one."""
    with open(plan_path) as fh:
        items = json.load(fh)["mission"]["items"]
    state, out = [10.0, 2.5, 1.5], []
    for it in items:
        if it["command"] == 178 and (it["params"][1] or 0) > 0:
            slot = {0: 0, 1: 0, 2: 1, 3: 2}.get(int(it["params"][0]))
            if slot is not None:
                state[slot] = float(it["params"][1])
        elif it["command"] in (16, 21, 22):
            out.append(tuple(state))
    return out


# ----- ArduCopter's terrain offset -----------------------------------------------------------------------------
def _interpolator(xp, fp):
    """``x -> np.interp(x, xp, fp)`` for one Python float at a time (the same formula, the ends held): the
    offset's simulation reads the terrain once per step, where a numpy call per scalar costs most of it."""
    xp, fp = np.asarray(xp, float).tolist(), np.asarray(fp, float).tolist()
    slope = [(f1 - f0) / (x1 - x0) if x1 > x0 else 0.0 for x0, x1, f0, f1 in zip(xp, xp[1:], fp, fp[1:])]
    first, last = xp[0], xp[-1]

    def at(x):
        if x >= last:
            return fp[-1]
        if x <= first:
            return fp[0]
        j = bisect_right(xp, x) - 1
        return slope[j] * (x - xp[j]) + fp[j]
    return at


def _sqrt_controller(error, p, limit, dt):
    """AP_Math/control.cpp sqrt_controller."""
    linear = limit / (p * p)
    if error > linear:
        rate = math.sqrt(2.0 * limit * (error - linear / 2.0))
    elif error < -linear:
        rate = -math.sqrt(2.0 * limit * (-error - linear / 2.0))
    else:
        rate = error * p
    cap = abs(error) / dt   # (the step must not overshoot the error)
    return -cap if rate < -cap else cap if rate > cap else rate


class TerrainOffset:
    """AC_WPNav's terrain offset along consecutive terrain-frame legs, simulated at ArduCopter's defaults
    (WPNAV_ACCEL_Z 1 m/s/s, PSC_JERK_Z 5 m/s/s/s, WPNAV_TER_MARGIN 10 m, WPNAV_ACCEL 2.5 m/s/s, PSC_JERK_XY
    5 m/s/s/s): each step, AC_PosControl::pos_offset_z_scaler (the error of the vehicle, here on its target,
    against the unshaped target, beyond half the margin, scales the speed down to 1 %), update_pos_offset_z
    (the offset integrated, then shaped towards the terrain under the vehicle, within the climb and descent
    rates), and AC_WPNav's ``_offset_vel`` shaped towards the desired speed times that scaler, which scales the
    leg's own S-curve speed. The state carries from one leg to the next while they follow the terrain.

    The step is 0.05 s; ArduCopter's loop runs at 400 Hz (SCHED_LOOP_RATE), and the coarser step reads the lag
    after the terrain has risen over it (at most ``rate * dt`` more, about 0.1 m). benchmarks/referee_step.py
    measured it on the shipped multirotor specs (seeds 0 and 1): within 0.37 m of the 0.0025 s step's lag, the
    smallest clearance at most 0.07 m below its; against damavand's SITL flight (PSOT), 0.12 m below to 0.61 m
    above the logged lag. A 0.1 s step saves a third of the check's time at about twice that bias (no verdict
    changed on the specs), so the referee keeps 0.05 s. Its overshoot (the offset above a falling terrain,
    :meth:`errors`; seed 0): within 0.25 m of the 0.0025 s step's, but 0.68 m at white_mountains' sharpest crest,
    where it peaks within a few steps; against north_tehran's SITL flight it matched the vehicle's largest
    height above its unshaped target (8.64 m) to the centimetre."""

    ACCEL_Z, JERK_Z, MARGIN, ACCEL_XY, JERK_XY = 1.0, 5.0, 10.0, 2.5, 5.0

    def __init__(self, dt_s: float = 0.05):
        self.dt = dt_s
        self.state = None

    def reset(self):
        self.state = None

    def lags(self, dist_m, ground_m, track_mps, cruise_mps, climb_mps, descent_mps):
        """The offset's lag under the terrain (m, >= 0) at each ``dist_m`` along a leg whose held ground is
        ``ground_m`` there, flown at the S-curve speed ``track_mps`` of a desired speed ``cruise_mps``."""
        return self.errors(dist_m, ground_m, track_mps, cruise_mps, climb_mps, descent_mps)[0]

    def errors(self, dist_m, ground_m, track_mps, cruise_mps, climb_mps, descent_mps):
        """(below, above): the offset under the terrain (its lag, m >= 0) and over it (m >= 0: the vehicle
        above its target, where the terrain falls faster than the offset follows it down), at each ``dist_m``,
        as :meth:`lags`."""
        dt, m = self.dt, self.MARGIN
        if self.state is None:
            self.state = (0.0, float(ground_m[0]), 0.0, 0.0, cruise_mps, 0.0)
        x, pos, vel, acc, sv, sa = self.state
        length = float(dist_m[-1])
        terrain_at = _interpolator(dist_m, ground_m)
        xs, lag = [x], [float(ground_m[0]) - pos]   # signed: terrain - offset
        terr = terrain_at(x)
        az, jz, axy, jxy = self.ACCEL_Z, self.JERK_Z, self.ACCEL_XY, self.JERK_XY
        speed_per_sv, half = track_mps / cruise_mps * dt, 0.5 * m
        pz, vz, vxy, djz, djxy = 0.5 * jz / az, jz / az, jxy / axy, jz * dt, jxy * dt
        # (conditional expressions, not min/max: the loop runs some 10^5 steps per mission)
        while x < length:
            scaler = 1.0 - (abs(terr - pos) - half) / half
            scaler = 0.01 if scaler < 0.01 else 1.0 if scaler > 1.0 else scaler
            pos += vel * dt + acc * dt * dt / 2.0
            vel += acc * dt
            # control.cpp shape_pos_vel_accel (no input velocity or acceleration; the accelerations symmetric,
            # so one gain each way): the velocity sqrt_controller asks of the offset (limit accel_z / 2, gain
            # jerk_z / (2 accel_z)) within the climb and descent rates, then shape_vel_accel: the acceleration
            # sqrt_controller asks towards it (limit jerk_z, gain jerk_z / accel_z) within accel_z, reached at
            # most at jerk_z; AC_WPNav's _offset_vel shaped the same way towards the desired speed x the scaler
            vt = _sqrt_controller(terr - pos, pz, 0.5 * az, dt)
            vt = -descent_mps if vt < -descent_mps else climb_mps if vt > climb_mps else vt
            target = _sqrt_controller(vt - vel, vz, jz, dt)
            target = (-az if target < -az else az if target > az else target) - acc
            acc += -djz if target < -djz else djz if target > djz else target
            sv += sa * dt
            target = _sqrt_controller(cruise_mps * scaler - sv, vxy, jxy, dt)
            target = (-axy if target < -axy else axy if target > axy else target) - sa
            sa += -djxy if target < -djxy else djxy if target > djxy else target
            x += (sv if sv > 0.0 else 0.0) * speed_per_sv
            terr = terrain_at(x)   # where the next step starts
            xs.append(x)
            lag.append(terr - pos)
        self.state = (x - length, pos, vel, acc, sv, sa)
        xs, err = np.array(xs), np.array(lag)
        # the most it lags (is above) between two steps around each point (steps are a fraction of a metre)
        i = np.clip(np.searchsorted(xs, dist_m), 1, len(xs) - 1)
        below, above = np.maximum(err, 0.0), np.maximum(-err, 0.0)
        return np.maximum(below[i], below[i - 1]), np.maximum(above[i], above[i - 1])


def flown_legs(pts, home, firmware, *, raster=None, fixed_wing=False, climb_gradient=None, with_item=False):
    """The flown legs: (lat0, lon0, lat1, lon1, z0, z1, kind) with kind "terrain" (z is AGL), "amsl", or, for
    a fixed wing, "ground" (the climb-out and the glide: AMSL ends, the ground end first); ``with_item``: and
    the index in ``pts`` of the item each leg flies to."""
    legs = []
    home_lat, home_lon, home_alt = home
    cur = None  # (lat, lon, z, kind)

    def amsl_or_agl(z, frame):
        return (z, "terrain") if frame == 10 else (z + (home_alt if frame == 3 else 0.0), "amsl")

    for k, (lat, lon, z, frame, cmd, p1) in enumerate(pts):
        if cmd == 22 and fixed_wing:
            zz, kind = amsl_or_agl(z, frame)
            g = float(raster.read(home_lat, home_lon)[0])
            top = g + zz if kind == "terrain" else zz
            nxt = next(p for p in pts[k + 1:] if p[4] in (16, 21))
            pitch = p1 if p1 > 0 else 4.0
            grad = min(math.tan(math.radians(pitch)), climb_gradient or math.inf)
            az, _, _ = _GEOD.inv(home_lon, home_lat, nxt[1], nxt[0])
            lon1, lat1, _ = _GEOD.fwd(home_lon, home_lat, az, (top - g) / grad)
            legs.append((home_lat, home_lon, lat1, lon1, g, top, "ground", k))
            cur = (lat1, lon1, top, "amsl")
        elif cmd == 21 and fixed_wing:
            g = float(raster.read(lat, lon)[0])
            legs.append((lat, lon, cur[0], cur[1], g, None, "ground", k))   # the glide, from its ground end
            cur = None
        elif cmd == 22:
            zz, kind = amsl_or_agl(z, frame)
            cur = (home_lat, home_lon, zz, kind)     # the vertical climb at home is not a leg to check
            if firmware == 12 and (lat, lon) != (home_lat, home_lon):
                legs.append((home_lat, home_lon, lat, lon, zz, zz, kind, k))
                cur = (lat, lon, zz, kind)
        elif cmd == 16:
            zz, kind = amsl_or_agl(z, frame)
            z0 = cur[2] if cur[3] == kind else None
            legs.append((cur[0], cur[1], lat, lon, z0, zz, kind, k))
            cur = (lat, lon, zz, kind)
        elif cmd == 21:
            legs.append((cur[0], cur[1], lat, lon, None, None, "level", k))   # at the current altitude
            cur = None
    return legs if with_item else [leg[:7] for leg in legs]


def flown_samples(pts, home, firmware, raster, step_cells=0.25, *, fixed_wing=False, climb_gradient=None,
                  speeds=None):
    """Every flown leg resampled every ``step_cells`` arc-seconds: (leg, kind, lat, lon, flown AMSL, conservative
    terrain, highest flown AMSL), or (leg, kind, None, ...) for a leg leaving the DTM. A fixed wing's climb-out
    and glide are kind "ground", sampled from their ground end. ``speeds`` (:func:`nav_speeds`): an
    ArduCopter's terrain-frame legs are flown below ground + AGL by its terrain offset's lag and, where the
    terrain falls, above it by its overshoot (:class:`TerrainOffset`): the flown AMSL is the one, the highest
    the other (elsewhere both are the flown AMSL)."""
    cell_deg = 1.0 / 3600.0  # finer than any shipped DTM's cell
    grid = ApGrid(raster) if firmware == FIRMWARE_ARDUPILOT else None
    offset = TerrainOffset() if grid is not None and not fixed_wing and speeds is not None else None
    prev_end = None  # flown altitude AMSL where the previous leg ended
    prev_kind = None
    for k, (lat0, lon0, lat1, lon1, z0, z1, kind, item) in enumerate(
            flown_legs(pts, home, firmware, raster=raster, fixed_wing=fixed_wing, climb_gradient=climb_gradient,
                       with_item=True)):
        if offset is not None and (kind != "terrain" or prev_kind != "terrain"):
            offset.reset()
        prev_kind = kind
        dist = max(abs(lat1 - lat0), abs(lon1 - lon0))
        n = max(2, int(math.ceil(dist / (cell_deg * step_cells))) + 1)
        t = np.linspace(0.0, 1.0, n)
        la, lo = lat0 + (lat1 - lat0) * t, lon0 + (lon1 - lon0) * t
        bilinear, nearest = raster.read(la, lo)
        top = raster.conservative(la, lo)
        if np.isnan(top).any() or np.isnan(bilinear).any():
            yield k, kind, None, None, None, None, None
            continue
        assert (top >= bilinear - 1e-9).all() and (top >= nearest).all()
        if kind == "ground":
            z1 = prev_end if z1 is None else z1
            amsl = z0 + (z1 - z0) * t
            prev_end = z1
            yield k, kind, la, lo, amsl, top, amsl
            continue
        high = None
        if kind == "level":
            amsl = np.full(n, prev_end)
        elif kind == "terrain":
            held = bilinear if grid is None else grid.ground(la, lo)
            if np.isnan(held).any():   # the vehicle's terrain grid leaves the DTM
                yield k, kind, None, None, None, None, None
                continue
            if z0 is None:   # from a straight leg into terrain following: the AGL it arrives with
                z0 = prev_end - float(held[0])
            amsl = held + z0 + (z1 - z0) * t
            if offset is not None:
                below, above = _leg_lag(offset, grid, lat0, lon0, lat1, lon1, z0, z1, speeds[item], n)
                amsl, high = amsl - below, amsl + above
        else:
            z0 = prev_end if z0 is None else z0
            amsl = z0 + (z1 - z0) * t
        prev_end = float(amsl[-1])
        yield k, kind, la, lo, amsl, top, amsl if high is None else high


def _leg_lag(offset, grid, lat0, lon0, lat1, lon1, z0, z1, speeds, n_samples):
    """The terrain offset's (lag, overshoot) at the referee's samples of a terrain-frame leg (every 2 m of its
    own held ground for the simulation; the S-curve speed: the cruise speed, or less where the AGL change needs
    more than the climb or descent rate)."""
    cruise, climb, descent = speeds
    _, _, length = _GEOD.inv(lon0, lat0, lon1, lat1)
    n = max(2, int(math.ceil(length / 2.0)) + 1)
    t = np.linspace(0.0, 1.0, n)
    ground = grid.ground(lat0 + (lat1 - lat0) * t, lon0 + (lon1 - lon0) * t)
    dz = z1 - z0
    track = cruise if dz == 0 or length == 0 else min(cruise, (climb if dz > 0 else descent) * length / abs(dz))
    below, above = offset.errors(t * length, ground, max(track, 0.01), cruise, climb, descent)
    at = np.linspace(0.0, 1.0, n_samples)
    return np.interp(at, t, below), np.interp(at, t, above)


def check_plan(plan_path, dtm_path, *, clearance_m, max_turn_deg, ceiling_amsl_m, step_cells=0.25,
               climb_gradient=None, max_agl_m=None, via=(), max_flight_time_s=None, reserve_s=0.0, speeds=None):
    """Return a list of problems (empty when the mission is safe). ``climb_gradient``: the steepest climb of
    a fixed wing (climb rate / speed), which caps its takeoff pitch; ``via``: ((lat, lon, hold_s), ...);
    ``speeds`` (cruise, climb, descent m/s) for the endurance."""
    raster = Raster(dtm_path)
    pts, home, firmware, fixed_wing = nav_points(plan_path)
    problems = []
    problems += _check_via(pts, via)
    if max_flight_time_s is not None:
        t = flight_time_s(plan_path, dtm_path, *speeds)
        # two independent time models of one flight: measured to agree within 0.05 % on the shipped specs
        if t + reserve_s > max_flight_time_s * 1.002:
            problems.append(f"flight time {t:.1f} s + reserve {reserve_s:g} s > {max_flight_time_s:g} s")
    assert pts[0][4] == 22 and pts[-1][4] == 21, "takeoff first, land last"
    for k, kind, la, lo, amsl, top, high in flown_samples(pts, home, firmware, raster, step_cells,
                                                          fixed_wing=fixed_wing, climb_gradient=climb_gradient,
                                                          speeds=nav_speeds(plan_path)):
        if la is None:
            problems.append(f"leg {k}: leaves the DTM")
            continue
        if kind == "ground":
            problems += _ground_leg(k, amsl, top)
            continue
        clear = amsl - top
        if clear.min() < clearance_m - 1e-6:
            problems.append(f"leg {k} ({kind}): clearance {clear.min():.2f} m above the conservative terrain "
                            f"< {clearance_m}")
        if high.max() > ceiling_amsl_m + 1e-3:
            problems.append(f"leg {k}: altitude {high.max():.1f} m > ceiling {ceiling_amsl_m}")
        if max_agl_m is not None:
            above = high - raster.lowest(la, lo)
            if above.max() > max_agl_m + 1e-3:
                problems.append(f"leg {k} ({kind}): {above.max():.2f} m above the lowest cell centre > max AGL "
                                f"{max_agl_m}")
    flown = [p for p in pts if p[4] in (16, 22)]
    if fixed_wing and len(flown) > 1 and (flown[0][0], flown[0][1]) == tuple(home[:2]):
        flown = flown[1:]    # the climb-out, not the takeoff item's position, leads to the first waypoint
    frame = flown[-1][3]
    lat = np.array([p[0] for p in flown])
    lon = np.array([p[1] for p in flown])
    z = np.array([p[2] for p in flown])
    # turns at interior waypoints, in metres along the ellipsoid (horizontal only in the terrain frame)
    az_fwd, _, dist = _GEOD.inv(lon[:-1], lat[:-1], lon[1:], lat[1:])
    az = np.radians(az_fwd)
    if frame == 10:
        dz = np.zeros(len(dist))
    else:
        dz = np.diff(z)
    v = np.stack([dist * np.sin(az), dist * np.cos(az), dz], axis=1)
    for k in range(len(v) - 1):
        a, b = v[k], v[k + 1]
        cos = a @ b / (np.linalg.norm(a) * np.linalg.norm(b))
        ang = math.degrees(math.acos(max(-1.0, min(1.0, cos))))
        if ang > max_turn_deg + 0.5:  # local-frame vs ellipsoid azimuths differ by a fraction of a degree
            problems.append(f"waypoint {k + 1}: turn {ang:.1f} deg > {max_turn_deg}")
    return problems




# ----- airspace ----------------------------------------------------------------------------------------------
def spec_zones(spec_path):
    """The no-fly zones and operating areas of a spec, read from its TOML (and GeoJSON zone file) directly:
    [(kind, shape, floor, ceiling, name)] with kind "exclusion"/"inclusion", shape ("circle", lat, lon, r) or
    ("polygon", [(lat, lon), ...]); and the buffer in metres."""
    import os
    import tomllib

    with open(spec_path, "rb") as fh:
        air = tomllib.load(fh).get("airspace", {})
    zones = []
    for z in air.get("exclusion", []):
        shape = (("circle", z["center"][0], z["center"][1], z["radius_m"]) if "center" in z
                 else ("polygon", [tuple(v) for v in z["polygon"]]))
        zones.append(("exclusion", shape, z.get("floor_amsl_m"), z.get("ceiling_amsl_m"), z.get("name", "")))
    if "inclusion" in air:
        zones.append(("inclusion", ("polygon", [tuple(v) for v in air["inclusion"]]), None, None, "inclusion"))
    if "file" in air:
        with open(os.path.join(os.path.dirname(spec_path), air["file"])) as fh:
            doc = json.load(fh)
        for f in doc["features"]:
            g, props = f["geometry"], f.get("properties", {})
            kind = "inclusion" if props.get("inclusion") else "exclusion"
            if g["type"] == "Point":
                shape = ("circle", g["coordinates"][1], g["coordinates"][0], props["radius_m"])
            else:
                shape = ("polygon", [(lat, lon) for lon, lat, *_ in g["coordinates"][0]])
            zones.append((kind, shape, props.get("floor_amsl_m"), props.get("ceiling_amsl_m"), props.get("name", "")))
    return zones, float(air.get("buffer_m", 0.0))


def _plane_distance(lat, lon, shape):
    """Signed distance (m, negative inside) of points to a zone, on the ellipsoid for a circle, and for a
    polygon in an azimuthal equidistant plane centred on it (distances from its centre are exact there)."""
    from pyproj import Proj

    if shape[0] == "circle":
        _, clat, clon, r = shape
        _, _, d = _GEOD.inv(np.full(lat.shape, clon), np.full(lat.shape, clat), lon, lat)
        return d - r
    verts = shape[1]
    if verts[0] == verts[-1]:
        verts = verts[:-1]
    vlat = np.array([v[0] for v in verts])
    vlon = np.array([v[1] for v in verts])
    proj = Proj(proj="aeqd", lat_0=float(vlat.mean()), lon_0=float(vlon.mean()), ellps="WGS84")
    vx, vy = proj(vlon, vlat)
    px, py = proj(lon, lat)
    px, py = np.asarray(px), np.asarray(py)
    best = np.full(px.shape, np.inf)
    inside = np.zeros(px.shape, bool)
    for i in range(len(vx)):
        ax, ay, bx, by = vx[i], vy[i], vx[(i + 1) % len(vx)], vy[(i + 1) % len(vx)]
        ex, ey = bx - ax, by - ay
        t = np.clip(((px - ax) * ex + (py - ay) * ey) / (ex * ex + ey * ey), 0, 1)
        best = np.minimum(best, np.hypot(ax + t * ex - px, ay + t * ey - py))
        crosses = (ay > py) != (by > py)
        with np.errstate(divide="ignore", invalid="ignore"):
            xc = ax + (py - ay) * ex / (ey if ey != 0 else np.inf)
        inside ^= crosses & (px < xc)
    return np.where(inside, -best, best)


def check_zones(plan_path, dtm_path, spec_path, *, step_cells=0.25):
    """Every flown sample (and the vertical takeoff and landing at the ends) against every zone of the spec:
    no sample within the buffer of an exclusion zone's footprint while between its floor and ceiling, none
    within the buffer of the operating area's edge or outside it. A list of problems (empty when clear)."""
    raster = Raster(dtm_path)
    zones, buffer_m = spec_zones(spec_path)
    pts, home, firmware, fixed_wing = nav_points(plan_path)
    lat, lon, amsl = [], [], []
    for k, kind, la, lo, alt, top, _ in flown_samples(pts, home, firmware, raster, step_cells, fixed_wing=fixed_wing):
        if la is not None:
            lat.append(la), lon.append(lo), amsl.append(alt)
    # the vertical columns: the climb at home from the ground, the descent at the landing to the ground
    ground_home = float(raster.read(home[0], home[1])[0])
    land = pts[-1]
    ground_land = float(raster.read(land[0], land[1])[0])
    first_alt, last_alt = float(amsl[0][0]), float(amsl[-1][-1])
    for (la, lo), lo_alt, hi_alt in (((home[0], home[1]), ground_home, first_alt),
                                     ((land[0], land[1]), ground_land, last_alt)):
        col = np.linspace(lo_alt, hi_alt, 50)
        lat.append(np.full(50, la)), lon.append(np.full(50, lo)), amsl.append(col)
    lat, lon, amsl = (np.concatenate(a) for a in (lat, lon, amsl))
    problems = []
    for kind, shape, floor, ceiling, name in zones:
        d = _plane_distance(lat, lon, shape)
        if kind == "inclusion":
            bad = d > -buffer_m
        else:
            bad = d < buffer_m
            if floor is not None:
                bad &= amsl >= floor
            if ceiling is not None:
                bad &= amsl <= ceiling
        if bad.any():
            i = int(np.flatnonzero(bad)[0])
            problems.append(f"{kind} zone {name!r}: {int(bad.sum())} flown samples within the {buffer_m:g} m "
                            f"buffer, first at {lat[i]:.6f}, {lon[i]:.6f}, {amsl[i]:.0f} m AMSL "
                            f"({d[i]:+.1f} m from its edge)")
    return problems


def _ground_leg(k, amsl, top):
    """Problems of a leg from the ground (its first sample) to the air: into the conservative terrain where it
    is above the conservative terrain at its ground end."""
    judged = amsl > top[0]
    clear = (amsl - top)[judged]
    if clear.size and clear.min() < -1e-6:
        return [f"leg {k} (climb-out or glide): {-clear.min():.2f} m into the conservative terrain"]
    return []


def _check_via(pts, via):
    """Each via point (lat, lon, hold_s) at a positioned item within 0.5 m, after the previous one, held."""
    problems, start = [], 0
    for n, (lat, lon, hold) in enumerate(via):
        for k in range(start, len(pts)):
            plat, plon, _, _, cmd, param1 = pts[k]
            _, _, d = _GEOD.inv(lon, lat, plon, plat)
            if d <= 0.5 and cmd == 16 and param1 >= hold - 1e-6:
                start = k + 1
                break
        else:
            problems.append(f"via point {n + 1} ({lat}, {lon}) is not at a waypoint held {hold} s after the "
                            "previous one")
    return problems


#: (metres flown at the slow landing speed, that speed m/s) per firmware: ArduCopter LAND_ALT_LOW / LAND_SPEED,
#: PX4 MPC_LAND_ALT2 / MPC_LAND_SPEED (parameter defaults)
_LAND_FINAL = {3: (10.0, 0.5), 12: (5.0, 0.7)}


def flight_time_s(plan_path, dtm_path, cruise_mps, climb_mps, descent_mps):
    """The mission's flight time from first principles (module docstring), in seconds."""
    raster = Raster(dtm_path)
    pts, home, firmware, _ = nav_points(plan_path)   # multirotor missions: the endurance specs fly none else
    cell_deg = raster.cell_deg()

    def leg_time(dist_m, dz):
        rate = np.where(dz > 0, dz / climb_mps, -dz / descent_mps)
        return np.maximum(dist_m / cruise_mps, rate)

    total, prev_end = 0.0, None
    takeoff = pts[0]
    g0 = float(raster.read(home[0], home[1])[0][()])
    top = takeoff[2] + (g0 if takeoff[3] == 10 else home[2] if takeoff[3] == 3 else 0.0)
    total += (top - g0) / climb_mps
    prev_end = top
    for k, (lat0, lon0, lat1, lon1, z0, z1, kind) in enumerate(flown_legs(pts, home, firmware)):
        dist = max(abs(lat1 - lat0), abs(lon1 - lon0))
        n = max(2, int(math.ceil(dist / (cell_deg * 0.5))) + 1)
        t = np.linspace(0.0, 1.0, n)
        la, lo = lat0 + (lat1 - lat0) * t, lon0 + (lon1 - lon0) * t
        if kind == "level":
            amsl = np.full(n, prev_end)
        elif kind == "terrain":
            bil = raster.read(la, lo)[0]
            z0 = prev_end - float(bil[0]) if z0 is None else z0
            amsl = bil + z0 + (z1 - z0) * t
        else:
            z0 = prev_end if z0 is None else z0
            amsl = z0 + (z1 - z0) * t
        _, _, step = _GEOD.inv(lo[:-1], la[:-1], lo[1:], la[1:])
        total += float(leg_time(np.asarray(step), np.diff(amsl)).sum())
        prev_end = float(amsl[-1])
    total += sum(p[5] for p in pts if p[4] == 16)      # hold times (param1) of the waypoints
    land = pts[-1]
    drop = prev_end - float(raster.read(land[0], land[1])[0][()])
    slow_m, slow_mps = _LAND_FINAL.get(firmware, (0.0, 1.0))
    slow = min(max(drop, 0.0), slow_m)
    return total + (max(drop, 0.0) - slow) / descent_mps + slow / slow_mps
