"""ArduPilot's terrain grid (AP_Terrain): where its points are, and the ground it interpolates between them.

An ArduPilot vehicle does not follow our DTM: it follows its own grid of heights, which the ground station
fills (:mod:`nica_mission.link.terrain_server` answers every TERRAIN_REQUEST with the DTM's bilinear height
at each grid point, rounded to the metre), and interpolates bilinearly between the four grid points around
the vehicle (AP_Terrain.cpp ``height_amsl``: ``h00 * (1 - frac_x) * (1 - frac_y) + ...``).

The grid is indexed from the integer-degree corner south-west of a location with ArduPilot's flat-earth
``Location::get_distance_NE`` (1e-7 degree = :data:`LOCATION_SCALING_FACTOR` m north; east scaled by the
cosine of the mean latitude), ``TERRAIN_SPACING`` metres between points (100 by default); a point's
location is ``Location::offset`` from that corner (AP_Terrain.cpp ``calculate_grid_info``,
AP_Common/Location.cpp). The geometry is shared with the terrain server, so the heights the flight model
reads here are the ones the vehicle was sent.
"""

from __future__ import annotations

import numpy as np

LOCATION_SCALING_FACTOR = 0.011131884502145034   # metres per 1e-7 degree of latitude (ArduPilot)
LOCATION_SCALING_FACTOR_INV = 89.83204953368922  # 1e-7 degree per metre
DEFAULT_SPACING_M = 100.0                         # TERRAIN_SPACING


def longitude_scale(lat_e7):
    """ArduPilot's ``Location::longitude_scale``: the cosine of the latitude, at least 0.01."""
    return np.maximum(np.cos(np.radians(np.asarray(lat_e7, float) * 1e-7)), 0.01)


def offset(lat_e7, lon_e7, north_m, east_m):
    """ArduPilot's ``Location::offset`` (without its int32 truncation): 1e-7 degree units, float."""
    dlat = np.asarray(north_m, float) * LOCATION_SCALING_FACTOR_INV
    dlon = np.asarray(east_m, float) * LOCATION_SCALING_FACTOR_INV / longitude_scale(lat_e7 + dlat / 2)
    return lat_e7 + dlat, lon_e7 + dlon


def degree_corner(v_e7):
    """The integer degree at or below ``v_e7`` (1e-7 degree units): the grid's reference corner."""
    return np.floor(np.asarray(v_e7, float) / 1e7) * 1e7


def grid_height_m(terrain, lat_deg, lon_deg, spacing_m: float = DEFAULT_SPACING_M) -> np.ndarray:
    """The ground an ArduPilot vehicle holds under (lat, lon), vectorised: its grid points' heights (the DTM's
    bilinear height there, rounded to the metre, as served) interpolated bilinearly. NaN where a grid point
    is off the DTM."""
    lat_e7, lon_e7 = np.asarray(lat_deg, float) * 1e7, np.asarray(lon_deg, float) * 1e7
    ref_lat, ref_lon = degree_corner(lat_e7), degree_corner(lon_e7)
    north = (lat_e7 - ref_lat) * LOCATION_SCALING_FACTOR
    east = (lon_e7 - ref_lon) * LOCATION_SCALING_FACTOR * longitude_scale((lat_e7 + ref_lat) / 2)
    ix, iy = np.floor(north / spacing_m), np.floor(east / spacing_m)
    fx, fy = north / spacing_m - ix, east / spacing_m - iy
    out = np.zeros(np.broadcast(fx, fy).shape)
    for dx, dy, w in ((0, 0, (1 - fx) * (1 - fy)), (1, 0, fx * (1 - fy)), (0, 1, (1 - fx) * fy), (1, 1, fx * fy)):
        la, lo = offset(ref_lat, ref_lon, (ix + dx) * spacing_m, (iy + dy) * spacing_m)
        out = out + w * np.round(np.asarray(terrain.height_at_latlon(la * 1e-7, lo * 1e-7), float))
    return out

