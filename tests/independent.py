"""An independent check of emitted missions: reads the .plan JSON and the DTM with rasterio directly.

Nothing here imports nica_mission. The mission is flown from first principles (MAVLINK.md, ArduCopter's
mode_auto): a vertical climb at home to NAV_TAKEOFF's altitude (PX4 then flies level to the takeoff point),
every leg under its destination's frame -- straight between AMSL (or home-relative) altitudes, or, in the
terrain frame, the ground the vehicle holds plus the AGL interpolated along the leg -- then NAV_LAND's
level transit at the current altitude and a vertical descent. The ground an ArduPilot vehicle (firmwareType
3) holds is its own terrain grid, filled from the DTM by the ground station (:class:`ApGrid`, from
AP_Terrain.cpp and AP_Common/Location.cpp); any other autopilot's is the bilinear DTM. Along every flown leg, resampled from the raw
raster, the altitude must clear the *conservative terrain* (the highest of the four cell centres around the
point, which bounds both the bilinear and the nearest-cell reading) by S_d, and stay under the ceiling. It is
the referee the planner's own proof must satisfy.
"""

from __future__ import annotations

import json
import math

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

    def conservative(self, lat, lon):
        """The highest of the four cell centres around each point (edge cells repeated over the rim)."""
        col, row = self.inv @ (np.asarray(lon, float), np.asarray(lat, float))
        fu, fv = np.asarray(col) - 0.5, np.asarray(row) - 0.5
        j0 = np.clip(np.floor(fu).astype(int), -1, self.cols - 1)
        i0 = np.clip(np.floor(fv).astype(int), -1, self.rows - 1)
        tops = [self.h[np.clip(i0 + di, 0, self.rows - 1), np.clip(j0 + dj, 0, self.cols - 1)]
                for di in (0, 1) for dj in (0, 1)]
        inside = (col >= 0) & (col <= self.cols) & (row >= 0) & (row <= self.rows)
        return np.where(inside, np.max(tops, axis=0), np.nan)


def nav_points(plan_path):
    """(lat, lon, z, frame, command) of every positioned item, the planned home and the firmware type."""
    with open(plan_path) as fh:
        doc = json.load(fh)
    items = doc["mission"]["items"]
    home = doc["mission"]["plannedHomePosition"]
    pts = [(it["params"][4], it["params"][5], it["params"][6], it["frame"], it["command"]) for it in items
           if it["command"] in (16, 21, 22)]
    return pts, home, doc["mission"]["firmwareType"]


def flown_legs(pts, home, firmware):
    """The flown legs: (lat0, lon0, lat1, lon1, z0, z1, kind) with kind "terrain" (z is AGL) or "amsl"."""
    legs = []
    home_lat, home_lon, home_alt = home
    cur = None  # (lat, lon, z, kind)

    def amsl_or_agl(z, frame):
        return (z, "terrain") if frame == 10 else (z + (home_alt if frame == 3 else 0.0), "amsl")

    for lat, lon, z, frame, cmd in pts:
        if cmd == 22:
            zz, kind = amsl_or_agl(z, frame)
            cur = (home_lat, home_lon, zz, kind)     # the vertical climb at home is not a leg to check
            if firmware == 12 and (lat, lon) != (home_lat, home_lon):
                legs.append((home_lat, home_lon, lat, lon, zz, zz, kind))
                cur = (lat, lon, zz, kind)
        elif cmd == 16:
            zz, kind = amsl_or_agl(z, frame)
            z0 = cur[2] if cur[3] == kind else None
            legs.append((cur[0], cur[1], lat, lon, z0, zz, kind))
            cur = (lat, lon, zz, kind)
        elif cmd == 21:
            legs.append((cur[0], cur[1], lat, lon, None, None, "level"))   # at the current altitude
            cur = None
    return legs


def check_plan(plan_path, dtm_path, *, clearance_m, max_turn_deg, ceiling_amsl_m, step_cells=0.25):
    """Return a list of problems (empty when the mission is safe)."""
    raster = Raster(dtm_path)
    pts, home, firmware = nav_points(plan_path)
    problems = []
    assert pts[0][4] == 22 and pts[-1][4] == 21, "takeoff first, land last"
    cell_deg = 1.0 / 3600.0  # finer than any shipped DTM's cell
    grid = ApGrid(raster) if firmware == FIRMWARE_ARDUPILOT else None
    prev_end = None  # flown altitude AMSL where the previous leg ended
    for k, (lat0, lon0, lat1, lon1, z0, z1, kind) in enumerate(flown_legs(pts, home, firmware)):
        dist = max(abs(lat1 - lat0), abs(lon1 - lon0))
        n = max(2, int(math.ceil(dist / (cell_deg * step_cells))) + 1)
        t = np.linspace(0.0, 1.0, n)
        la, lo = lat0 + (lat1 - lat0) * t, lon0 + (lon1 - lon0) * t
        bilinear, nearest = raster.read(la, lo)
        top = raster.conservative(la, lo)
        if np.isnan(top).any() or np.isnan(bilinear).any():
            problems.append(f"leg {k}: leaves the DTM")
            continue
        assert (top >= bilinear - 1e-9).all() and (top >= nearest).all()
        if kind == "level":
            amsl = np.full(n, prev_end)
        elif kind == "terrain":
            held = bilinear if grid is None else grid.ground(la, lo)
            if np.isnan(held).any():
                problems.append(f"leg {k}: the vehicle's terrain grid leaves the DTM")
                continue
            if z0 is None:   # from a straight leg into terrain following: the AGL it arrives with
                z0 = prev_end - float(held[0])
            amsl = held + z0 + (z1 - z0) * t
        else:
            z0 = prev_end if z0 is None else z0
            amsl = z0 + (z1 - z0) * t
        prev_end = float(amsl[-1])
        clear = amsl - top
        if clear.min() < clearance_m - 1e-6:
            problems.append(f"leg {k} ({kind}): clearance {clear.min():.2f} m above the conservative terrain "
                            f"< {clearance_m}")
        if amsl.max() > ceiling_amsl_m + 1e-3:
            problems.append(f"leg {k}: altitude {amsl.max():.1f} m > ceiling {ceiling_amsl_m}")
    flown = [p for p in pts if p[4] in (16, 22)]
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
