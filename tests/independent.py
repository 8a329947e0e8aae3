"""An independent check of emitted missions: reads the .plan JSON and the DTM with rasterio directly.

Nothing here imports nica_mission: the terrain is resampled along every flown leg from the raw raster, both
bilinearly between cell centres and as the nearest cell, and each frame's meaning is applied from first
principles (MAVLINK.md). It is the referee the planner's own cost code must satisfy.
"""

from __future__ import annotations

import json
import math

import numpy as np
import rasterio
from pyproj import Geod

_GEOD = Geod(ellps="WGS84")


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


def nav_points(plan_path):
    """(lat, lon, z, frame, command) of every positioned item, and the planned home AMSL."""
    with open(plan_path) as fh:
        doc = json.load(fh)
    items = doc["mission"]["items"]
    home_alt = doc["mission"]["plannedHomePosition"][2]
    pts = [(it["params"][4], it["params"][5], it["params"][6], it["frame"], it["command"]) for it in items
           if it["frame"] != 2]  # MAV_FRAME_MISSION: DO_ commands, no position
    return pts, home_alt


def check_plan(plan_path, dtm_path, *, clearance_m, max_turn_deg, ceiling_amsl_m, step_cells=0.25):
    """Return a list of problems (empty when the mission is safe)."""
    raster = Raster(dtm_path)
    pts, home_alt = nav_points(plan_path)
    problems = []
    assert pts[0][4] == 22 and pts[-1][4] == 21, "takeoff first, land last"
    flown = pts[:-1]  # the last leg is the vertical landing at the station
    cell_deg = 1.0 / 3600.0  # finer than any shipped DTM's cell
    frames = {p[3] for p in flown}
    assert len(frames) == 1
    frame = frames.pop()
    lat = np.array([p[0] for p in flown])
    lon = np.array([p[1] for p in flown])
    z = np.array([p[2] for p in flown])
    for k in range(len(flown) - 1):
        dist = max(abs(lat[k + 1] - lat[k]), abs(lon[k + 1] - lon[k]))
        n = max(2, int(math.ceil(dist / (cell_deg * step_cells))) + 1)
        t = np.linspace(0.0, 1.0, n)
        la = lat[k] + (lat[k + 1] - lat[k]) * t
        lo = lon[k] + (lon[k + 1] - lon[k]) * t
        ground = raster.heights(la, lo)
        if np.isnan(ground).any():
            problems.append(f"leg {k}: leaves the DTM")
            continue
        zz = z[k] + (z[k + 1] - z[k]) * t
        if frame == 10:
            agl, amsl = zz, ground + zz
        else:
            amsl = zz + (home_alt if frame == 3 else 0.0)
            agl = amsl - ground
        if agl.min() < clearance_m - 1e-6:
            problems.append(f"leg {k}: clearance {agl.min():.2f} m < {clearance_m}")
        if amsl.max() > ceiling_amsl_m + 1e-6:
            problems.append(f"leg {k}: altitude {amsl.max():.1f} m > ceiling {ceiling_amsl_m}")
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
