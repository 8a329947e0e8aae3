"""ArduPilot's terrain grid (AP_Terrain): where its points are, and the ground it interpolates between them.

An ArduPilot vehicle does not follow our DTM: it follows its own grid of heights, which the ground station
fills (:mod:`nica_mission.link.terrain_server` answers every TERRAIN_REQUEST with the DTM's bilinear height
at each grid point, rounded to the metre), and interpolates bilinearly between the four grid points around
the vehicle (AP_Terrain.cpp ``height_amsl``: ``h00 * (1 - frac_x) * (1 - frac_y) + ...``).

The grid is indexed from the integer-degree corner south-west of a location with ArduPilot's flat-earth
``Location::get_distance_NE`` (1e-7 degree = :data:`LOCATION_SCALING_FACTOR` m north; east scaled by the
cosine of the mean latitude), ``TERRAIN_SPACING`` metres between points (100 by default); a point's
location is ``Location::offset`` from that corner (AP_Terrain.cpp ``calculate_grid_info``,
AP_Common/Location.cpp). The geometry and the heights (:func:`served_heights_m`) are shared with the terrain
server, so the ground the flight model flies and proves ArduPilot's terrain-frame legs over
(:mod:`nica_mission.flight.legs`, cut at this grid's lines) is the one the vehicle was sent. On the shipped
missions it lies up to 12 m below and 13 m above the DTM along the flown legs.
"""

from __future__ import annotations

import math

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


def served_heights_m(terrain, lat_e7, lon_e7) -> np.ndarray:
    """The height the terrain server sends for grid points at (lat_e7, lon_e7) (1e-7 degree units): the DTM's
    bilinear height there, rounded to the metre; NaN off the DTM. The one rule for what the vehicle holds:
    :mod:`nica_mission.link.terrain_server` sends it and the flight model reads it."""
    lat, lon = np.asarray(lat_e7, float) * 1e-7, np.asarray(lon_e7, float) * 1e-7
    return np.round(np.asarray(terrain.height_at_latlon(lat, lon), float))


def north_east_m(lat_e7, lon_e7, ref_lat_e7, ref_lon_e7):
    """ArduPilot's ``Location::get_distance_NE`` from a reference corner, in float64 (metres)."""
    lat_e7 = np.asarray(lat_e7, float)
    north = (lat_e7 - ref_lat_e7) * LOCATION_SCALING_FACTOR
    east = (np.asarray(lon_e7, float) - ref_lon_e7) * LOCATION_SCALING_FACTOR * \
        longitude_scale((lat_e7 + ref_lat_e7) / 2)
    return north, east


def cell_heights_m(terrain, ref_lat_e7, ref_lon_e7, ix, iy, spacing_m: float = DEFAULT_SPACING_M):
    """The served heights (h00, h10, h01, h11) of grid cell (ix north, iy east) of the degree corner
    (ref_lat_e7, ref_lon_e7): corner (dx, dy) is ``Location::offset`` of ((ix + dx), (iy + dy)) * spacing."""
    out = []
    for dx, dy in ((0, 0), (1, 0), (0, 1), (1, 1)):
        la, lo = offset(ref_lat_e7, ref_lon_e7, (ix + dx) * spacing_m, (iy + dy) * spacing_m)
        out.append(served_heights_m(terrain, la, lo))
    return out


def bilinear(h, fx, fy):
    """AP_Terrain.cpp ``height_amsl``: the cell's four heights interpolated at fractions (fx north, fy east)."""
    h00, h10, h01, h11 = h
    return h00 * (1 - fx) * (1 - fy) + h10 * fx * (1 - fy) + h01 * (1 - fx) * fy + h11 * fx * fy


def locate(lat_deg, lon_deg, spacing_m: float = DEFAULT_SPACING_M):
    """AP_Terrain.cpp ``calculate_grid_info``: (degree corner lat, lon in 1e-7 degree, cell ix, iy, fractions
    fx, fy) of each location."""
    lat_e7, lon_e7 = np.asarray(lat_deg, float) * 1e7, np.asarray(lon_deg, float) * 1e7
    ref_lat, ref_lon = degree_corner(lat_e7), degree_corner(lon_e7)
    north, east = north_east_m(lat_e7, lon_e7, ref_lat, ref_lon)
    ix, iy = np.floor(north / spacing_m), np.floor(east / spacing_m)
    return ref_lat, ref_lon, ix, iy, north / spacing_m - ix, east / spacing_m - iy


def grid_height_m(terrain, lat_deg, lon_deg, spacing_m: float = DEFAULT_SPACING_M) -> np.ndarray:
    """The ground an ArduPilot vehicle holds under (lat, lon), vectorised: its grid points' heights
    (:func:`served_heights_m`) interpolated bilinearly. NaN where a grid point is off the DTM."""
    ref_lat, ref_lon, ix, iy, fx, fy = locate(lat_deg, lon_deg, spacing_m)
    return bilinear(cell_heights_m(terrain, ref_lat, ref_lon, ix, iy, spacing_m), fx, fy)


def grid_range_m(terrain, lat_deg: float, lon_deg: float, radius_m: float,
                 spacing_m: float = DEFAULT_SPACING_M) -> tuple[float, float]:
    """(lowest, highest) served height of every grid point of every cell within ``radius_m`` of a point: the
    bounds of the ground an ArduPilot vehicle holds anywhere on a disc (the bilinear patch of a cell lies
    between its corners). Cells are counted from the disc's box, one cell wider on every side (a disc near a
    degree line: the grids of both corners); NaN when a point is off the DTM."""
    lat_e7, lon_e7 = float(lat_deg) * 1e7, float(lon_deg) * 1e7
    reach_e7 = (radius_m + 2 * spacing_m) * LOCATION_SCALING_FACTOR_INV
    scale = float(longitude_scale(lat_e7))
    heights = []
    for la in {degree_corner(lat_e7 - reach_e7), degree_corner(lat_e7 + reach_e7)}:
        for lo in {degree_corner(lon_e7 - reach_e7 / scale), degree_corner(lon_e7 + reach_e7 / scale)}:
            north, east = north_east_m(lat_e7, lon_e7, la, lo)
            # a superset of the cells (east metres widened for the scale at the mean latitude): conservative
            r = radius_m + spacing_m
            ix = np.arange(max(np.floor((north - r) / spacing_m), 0), np.floor((north + r) / spacing_m) + 2)
            iy = np.arange(max(np.floor((east - 1.05 * r) / spacing_m), 0), np.floor((east + 1.05 * r) / spacing_m) + 2)
            gx, gy = np.meshgrid(ix, iy, indexing="ij")
            heights.append(served_heights_m(terrain, *offset(la, lo, gx * spacing_m, gy * spacing_m)).ravel())
    h = np.concatenate(heights)
    if not h.size or not np.all(np.isfinite(h)):
        return math.nan, math.nan
    return float(h.min()), float(h.max())
