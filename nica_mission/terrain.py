"""Terrain: a GeoTIFF DTM seen from a local metric frame.

The planner works in metres in a local projected frame (a transverse Mercator centred on the mission), while DTMs come in any
CRS (the shipped ones are geographic, EPSG:4326). rasterio reads the raster and pyproj maps between the frames;
nothing here re-implements a map projection.

Height model
------------
Cell values are heights AMSL at cell centres. Between centres the terrain is the bilinear interpolant; the
half-cell rim of the raster is extended flat (edge replication), so the whole raster footprint is flyable.
A point outside the raster footprint, or whose bilinear support touches a nodata cell, has height NaN: it is
not flyable.

Conservative query
------------------
For clearance *proofs* a bilinear sample is not enough: a straight leg can cross a ridge between two samples.
Every point of a quad (the square between four neighbouring cell centres) has a bilinear height no higher than
the quad's highest corner, and also no lower than its nearest-cell value's quad corner, so the *quad maximum*
bounds both the bilinear and the nearest-cell reading of the DTM. The quads are also the patches of the
bilinear interpolant; :mod:`nica_mission.flight.legs` cuts a leg at every grid line to find its exact clearance
over them.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass

import numpy as np

from .errors import TerrainError

_FIT_NODES = 65


@dataclass(frozen=True)
class LocalBox:
    """An axis-aligned rectangle in the local frame, metres."""

    x_min_m: float
    y_min_m: float
    x_max_m: float
    y_max_m: float

    def intersect(self, other: "LocalBox") -> "LocalBox":
        return LocalBox(max(self.x_min_m, other.x_min_m), max(self.y_min_m, other.y_min_m),
                        min(self.x_max_m, other.x_max_m), min(self.y_max_m, other.y_max_m))

    @property
    def empty(self) -> bool:
        return self.x_max_m <= self.x_min_m or self.y_max_m <= self.y_min_m


def local_crs_for(lat_deg: float, lon_deg: float):
    """The mission's local metric frame: a transverse Mercator centred on the mission (WGS84, metres).

    Centred on the mission rather than on a UTM zone's meridian, its scale error stays below 2e-5 within
    40 km of the centre, and no zone table has to be consulted at start-up.
    """
    from pyproj import CRS

    return CRS.from_proj4(f"+proj=tmerc +lat_0={lat_deg:.9f} +lon_0={lon_deg:.9f} +k=1 +x_0=0 +y_0=0 "
                          "+datum=WGS84 +units=m +no_defs")


def frame_centre(first_latlon, last_latlon) -> tuple[float, float]:
    """The centre of a flight's local frame: the middle of its first and last positions (launch and landing).

    The planner, ``validate`` and ``follow`` all centre the frame here, so the same mission gets the same
    metres (and the same turn angles) whichever command looks at it.
    """
    lat = (float(first_latlon[0]) + float(last_latlon[0])) / 2.0
    lon = (float(first_latlon[1]) + float(last_latlon[1])) / 2.0
    return max(-89.0, min(89.0, lat)), lon


@dataclass(frozen=True)
class RasterWindow:
    """Where loaded heights sit in their raster, and what is known of the whole raster without loading it.

    The heights hold raster rows ``[row_off, row_off + rows)`` and columns ``[col_off, col_off + cols)``;
    ``raster_transform`` and ``raster_shape`` describe the whole raster, ``height_range_m`` the lowest and
    highest valid height of all of it (read once, strip by strip, by :class:`TerrainSource`).
    """

    row_off: int
    col_off: int
    raster_shape: tuple[int, int]
    raster_transform: object
    height_range_m: object  # (low, high), or a function giving it when first needed (a scan of the raster)


class RasterFrame:
    """A raster's geometry seen from a mission's local metric frame, without its heights.

    What the planner needs before any height is read (the local frame, the raster's footprint and cell size,
    the fast local -> pixel transform), so a mission's window can be chosen first and read alone.
    """

    _r0 = 0
    _c0 = 0

    def __init__(self, crs, raster_transform, raster_shape, *, center_latlon=None, path: str = ""):
        from pyproj import CRS, Transformer

        self.path = path
        self.crs = CRS.from_user_input(crs)
        self.raster_transform = raster_transform
        self._raster_inverse = ~raster_transform
        self.raster_shape = tuple(int(n) for n in raster_shape)
        rows, cols = self.raster_shape
        wgs84 = CRS.from_epsg(4326)
        if center_latlon is None:
            cx, cy = raster_transform @ (cols / 2.0, rows / 2.0)
            lon, lat = Transformer.from_crs(self.crs, wgs84, always_xy=True).transform(cx, cy)
            center_latlon = (lat, lon)
        self.local_crs = local_crs_for(*center_latlon)
        self._wgs_to_local = Transformer.from_crs(wgs84, self.local_crs, always_xy=True)
        self._local_to_wgs = Transformer.from_crs(self.local_crs, wgs84, always_xy=True)
        self._local_to_dtm = Transformer.from_crs(self.local_crs, self.crs, always_xy=True)
        self._wgs_to_dtm = Transformer.from_crs(wgs84, self.crs, always_xy=True)
        self._dtm_to_local = Transformer.from_crs(self.crs, self.local_crs, always_xy=True)
        self.bounds_local = self._footprint_box()
        self._build_lookup()
        self.cell_size_m = self._cell_size()

    def pixel_window(self, box: LocalBox, margin_cells: int) -> tuple[int, int, int, int]:
        """``(row_off, col_off, rows, cols)`` of the raster cells under a local box, grown by ``margin_cells``
        on every side and cut to the raster (the box's edges sampled every 1/100 of their length)."""
        t = np.linspace(0.0, 1.0, 101)
        x = np.concatenate([box.x_min_m + t * (box.x_max_m - box.x_min_m), np.full_like(t, box.x_max_m),
                            box.x_max_m - t * (box.x_max_m - box.x_min_m), np.full_like(t, box.x_min_m)])
        y = np.concatenate([np.full_like(t, box.y_min_m), box.y_min_m + t * (box.y_max_m - box.y_min_m),
                            np.full_like(t, box.y_max_m), box.y_max_m - t * (box.y_max_m - box.y_min_m)])
        u, v = self._raster_pixel_from_local(x, y)
        rows, cols = self.raster_shape
        m = int(margin_cells)
        r0 = max(0, int(math.floor(float(np.min(v)))) - m)
        c0 = max(0, int(math.floor(float(np.min(u)))) - m)
        r1 = min(rows, int(math.ceil(float(np.max(v)))) + 1 + m)
        c1 = min(cols, int(math.ceil(float(np.max(u)))) + 1 + m)
        if r1 <= r0 or c1 <= c0:
            return 0, 0, 0, 0
        return r0, c0, r1 - r0, c1 - c0

    # ----- frames ---------------------------------------------------------------------------------------
    def local_from_latlon(self, lat_deg, lon_deg):
        """WGS84 degrees -> local metres (x east, y north)."""
        return self._wgs_to_local.transform(np.asarray(lon_deg, float), np.asarray(lat_deg, float))

    def latlon_from_local(self, x_m, y_m):
        """Local metres -> WGS84 (lat_deg, lon_deg)."""
        lon, lat = self._local_to_wgs.transform(np.asarray(x_m, float), np.asarray(y_m, float))
        return lat, lon

    def pixel_from_latlon(self, lat_deg, lon_deg):
        """WGS84 degrees -> fractional pixel-centre coordinates (u = column, v = row; 0 = first centre)."""
        return self._to_window(*self._raster_pixel_from_latlon(lat_deg, lon_deg))

    def pixel_from_local(self, x_m, y_m, *, exact: bool = True):
        """Local metres -> pixel-centre coordinates.

        ``exact=False`` evaluates a bivariate cubic fitted by least squares to pyproj's exact mapping over the
        footprint (checked on a finer grid at load: at most ``fast_error_px``, about 1e-3 of a cell on the
        shipped 1 x 1 degree tile): the optimiser's hot path, several times faster than a pyproj call.
        """
        return self._to_window(*self._raster_pixel_from_local(x_m, y_m, exact=exact))

    def _raster_pixel_from_latlon(self, lat_deg, lon_deg):
        X, Y = self._wgs_to_dtm.transform(np.asarray(lon_deg, float), np.asarray(lat_deg, float))
        return self._pixel_from_crs(X, Y)

    def _raster_pixel_from_local(self, x_m, y_m, *, exact: bool = True):
        x = np.asarray(x_m, float)
        y = np.asarray(y_m, float)
        if exact:
            return self._pixel_from_crs(*self._local_to_dtm.transform(x, y))
        X = (x - self._fit_centre[0]) * self._fit_scale
        Y = (y - self._fit_centre[1]) * self._fit_scale
        cu, cv = self._fit_u, self._fit_v
        X2, Y2, XY = X * X, Y * Y, X * Y
        u = cu[0] + cu[1] * X + cu[2] * Y + cu[3] * X2 + cu[4] * XY + cu[5] * Y2 + X2 * (cu[6] * X + cu[7] * Y) \
            + Y2 * (cu[8] * X + cu[9] * Y)
        v = cv[0] + cv[1] * X + cv[2] * Y + cv[3] * X2 + cv[4] * XY + cv[5] * Y2 + X2 * (cv[6] * X + cv[7] * Y) \
            + Y2 * (cv[8] * X + cv[9] * Y)
        return u, v

    def _pixel_from_crs(self, X, Y):
        col, row = self._raster_inverse @ (np.asarray(X, float), np.asarray(Y, float))
        return np.asarray(col) - 0.5, np.asarray(row) - 0.5

    # Raster pixel coordinates <-> the window's. Subtracting, then adding back, a whole number no larger than
    # the coordinate is exact in floating point, so a window's queries repeat the whole raster's arithmetic.
    def _to_window(self, u, v):
        if not (self._r0 or self._c0):
            return u, v
        return np.asarray(u) - self._c0, np.asarray(v) - self._r0

    def _to_raster(self, u, v):
        u = np.asarray(u, float)
        v = np.asarray(v, float)
        if not (self._r0 or self._c0):
            return u, v
        return u + self._c0, v + self._r0

    # ----- internals ------------------------------------------------------------------------------------
    def _footprint_box(self) -> LocalBox:
        """The largest axis-aligned local rectangle inside the raster footprint (sampled edges)."""
        rows, cols = self.raster_shape
        t = np.linspace(0.0, 1.0, 101)
        edges = {
            "west": (np.zeros_like(t), t * rows), "east": (np.full_like(t, cols), t * rows),
            "north": (t * cols, np.zeros_like(t)), "south": (t * cols, np.full_like(t, rows)),
        }
        xy = {}
        for name, (c, r) in edges.items():
            X, Y = self.raster_transform @ (c, r)
            xy[name] = self._dtm_to_local.transform(X, Y)
        self._fit_box = LocalBox(
            min(v[0].min() for v in xy.values()), min(v[1].min() for v in xy.values()),
            max(v[0].max() for v in xy.values()), max(v[1].max() for v in xy.values()))
        x_west = xy["west"][0].max()
        x_east = xy["east"][0].min()
        north_y = xy["north"][1]
        south_y = xy["south"][1]
        y_top, y_bottom = (north_y.min(), south_y.max()) if north_y.mean() > south_y.mean() else \
            (south_y.min(), north_y.max())
        return LocalBox(float(x_west), float(y_bottom), float(x_east), float(y_top))

    def _build_lookup(self) -> None:
        b = self._fit_box
        self._fit_centre = ((b.x_min_m + b.x_max_m) / 2.0, (b.y_min_m + b.y_max_m) / 2.0)
        self._fit_scale = 2.0 / max(b.x_max_m - b.x_min_m, b.y_max_m - b.y_min_m)

        def design(x, y):
            X = (x - self._fit_centre[0]) * self._fit_scale
            Y = (y - self._fit_centre[1]) * self._fit_scale
            return np.stack([np.ones_like(X), X, Y, X * X, X * Y, Y * Y, X ** 3, X * X * Y, X * Y * Y, Y ** 3], 1)

        def grid(n):
            gx, gy = np.meshgrid(np.linspace(b.x_min_m, b.x_max_m, n), np.linspace(b.y_min_m, b.y_max_m, n))
            u, v = self._raster_pixel_from_local(gx.ravel(), gy.ravel(), exact=True)
            return design(gx.ravel(), gy.ravel()), np.asarray(u), np.asarray(v)

        A, u, v = grid(_FIT_NODES // 2 + 1)
        normal = A.T @ A  # least squares through the normal equations: 10 x 10, well conditioned on [-1, 1]
        self._fit_u = np.linalg.solve(normal, A.T @ u)
        self._fit_v = np.linalg.solve(normal, A.T @ v)
        A, u, v = grid(_FIT_NODES)
        self.fast_error_px = float(max(np.abs(A @ self._fit_u - u).max(), np.abs(A @ self._fit_v - v).max()))

    def _cell_size(self) -> float:
        rows, cols = self.raster_shape
        u = np.array([cols / 2 - 0.5, cols / 2 + 0.5, cols / 2 - 0.5])
        v = np.array([rows / 2 - 0.5, rows / 2 - 0.5, rows / 2 + 0.5])
        X, Y = self.raster_transform @ (u + 0.5, v + 0.5)
        x, y = self._dtm_to_local.transform(X, Y)
        return float(min(math.hypot(x[1] - x[0], y[1] - y[0]), math.hypot(x[2] - x[0], y[2] - y[0])))


class Terrain(RasterFrame):
    """A DTM (or a window of one) with bilinear and conservative height queries in a local metric frame.

    Use :func:`open_terrain` or :meth:`TerrainSource.terrain`. Arrays returned are float64; NaN (or +inf for
    the conservative query) marks terrain that is not flyable, which includes everything outside the loaded
    window of a windowed terrain: a window too small can make a plan worse or refuse it, never unsafe.

    Pixel coordinates, ``transform``, ``shape`` and ``heights_m`` are those of the loaded heights. Everything
    describing the raster itself (``bounds_local``, ``cell_size_m``, the fast transform's fit, the height
    range) is the whole raster's, and every query is computed in the whole raster's pixel frame (a window's
    integer offset is added back exactly), so a window answers every query inside it bit for bit as the
    whole raster does, and the planner's results do not depend on the window.
    """

    def __init__(self, heights_m: np.ndarray, transform, crs, *, path: str = "", center_latlon=None,
                 window: RasterWindow | None = None, frame: "RasterFrame | None" = None):
        self.path = path
        h = np.asarray(heights_m, dtype=np.float64)
        self.shape = h.shape
        self.heights_m = h
        if window is None:
            finite = h[np.isfinite(h)]
            if finite.size == 0:
                raise TerrainError(f"{path or 'dtm'}: the raster holds no valid height")
            window = RasterWindow(0, 0, h.shape, transform, (float(finite.min()), float(finite.max())))
        self.window = window
        self._r0, self._c0 = window.row_off, window.col_off
        self.raster_shape = tuple(window.raster_shape)
        # affine: (col, row) of the loaded heights' pixel corners -> DTM CRS
        t = window.raster_transform
        self.transform = t @ type(t).translation(self._c0, self._r0) if (self._r0 or self._c0) else t
        self._height_range = window.height_range_m
        # Edge-replicated padding of the whole raster, seen through the window: padded[i + 1, j + 1] == h[i, j]
        # in raster indices, offset by (row_off, col_off). Where the window stops inside the raster the padding
        # ring is unknown terrain (NaN), where it meets the raster's edge the edge is replicated as for the whole.
        rows, cols = self.raster_shape
        pad = np.pad(h, 1, mode="edge")
        if self._r0 > 0:
            pad[0, :] = np.nan
        if self._r0 + h.shape[0] < rows:
            pad[-1, :] = np.nan
        if self._c0 > 0:
            pad[:, 0] = np.nan
        if self._c0 + h.shape[1] < cols:
            pad[:, -1] = np.nan
        self._padded = pad
        p = self._padded
        q = np.maximum(np.maximum(p[:-1, :-1], p[:-1, 1:]), np.maximum(p[1:, :-1], p[1:, 1:]))
        self._quad_max = np.where(np.isnan(q), np.inf, q)  # raster quads (row_off.., col_off..) of (H + 1, W + 1)
        q = np.minimum(np.minimum(p[:-1, :-1], p[:-1, 1:]), np.minimum(p[1:, :-1], p[1:, 1:]))
        self._quad_min = np.where(np.isnan(q), -np.inf, q)

        if frame is None:
            frame = RasterFrame(crs, window.raster_transform, window.raster_shape, center_latlon=center_latlon,
                                path=path)
        elif frame.raster_shape != self.raster_shape or frame.raster_transform != window.raster_transform:
            raise ValueError("the frame belongs to another raster")
        self.__dict__.update({k: v for k, v in frame.__dict__.items() if k not in ("_r0", "_c0", "path")})

    # ----- heights --------------------------------------------------------------------------------------
    @property
    def min_height_m(self) -> float:
        """The lowest valid height of the whole raster (not only of the window)."""
        return self._range()[0]

    @property
    def max_height_m(self) -> float:
        return self._range()[1]

    def lowest_height_in(self, cells: tuple[int, int, int, int]) -> float:
        """The lowest valid height of the raster cells ``(row_off, col_off, rows, cols)`` that are loaded (a
        window and the whole raster give the same answer for cells inside the window); NaN if none is valid.
        Unlike :attr:`min_height_m` it never scans the raster beyond what is loaded."""
        r0, c0, rows, cols = cells
        i0, j0 = max(r0 - self._r0, 0), max(c0 - self._c0, 0)
        i1, j1 = min(r0 + rows - self._r0, self.shape[0]), min(c0 + cols - self._c0, self.shape[1])
        block = self.heights_m[i0:max(i0, i1), j0:max(j0, j1)]
        finite = block[np.isfinite(block)]
        return float(finite.min()) if finite.size else math.nan

    def __getstate__(self):
        from dataclasses import replace

        # A window's pending scan becomes its value: the open source it would use does not travel.
        state = dict(self.__dict__, _height_range=self._range())
        state["window"] = replace(self.window, height_range_m=state["_height_range"])
        return state

    def _range(self) -> tuple[float, float]:
        if callable(self._height_range):  # a window's: the raster is scanned only when a caller needs it
            self._height_range = self._height_range()
        return float(self._height_range[0]), float(self._height_range[1])

    def height_at_pixel(self, u, v):
        """Bilinear height AMSL at pixel-centre coordinates; NaN outside the footprint or next to nodata."""
        return self._raster_height(*self._to_raster(u, v))

    def _raster_height(self, u, v):
        rows, cols = self.raster_shape
        inside = (u >= -0.5) & (u <= cols - 0.5) & (v >= -0.5) & (v <= rows - 0.5)
        h = _bilinear(self._padded, np.clip(u + 1.0, 0.5, cols + 0.5), np.clip(v + 1.0, 0.5, rows + 0.5),
                      (rows + 2, cols + 2), (self._r0, self._c0))
        return np.where(inside, h, np.nan)

    def height_at_latlon(self, lat_deg, lon_deg):
        return self._raster_height(*self._raster_pixel_from_latlon(lat_deg, lon_deg))

    def height(self, x_m, y_m, *, exact: bool = True):
        """Bilinear height AMSL at local coordinates (metres)."""
        return self._raster_height(*self._raster_pixel_from_local(x_m, y_m, exact=exact))

    def envelope(self, radius_quads: int) -> "Envelope":
        """The highest terrain within ``radius_quads`` quads of a point: the optimiser's cheap upper bound."""
        return Envelope(self, radius_quads)

    def quad_max_at_pixel(self, u, v):
        """Highest corner of the quad holding each point; +inf outside the footprint or next to nodata."""
        return self._lookup(self._quad_max, *self._to_raster(u, v))

    def quad_min_at_pixel(self, u, v):
        """Lowest corner of the quad holding each point (the lowest plausible terrain there, which bounds
        an altitude band's upper edge); -inf outside the footprint or next to nodata."""
        q = self._lookup(self._quad_min, *self._to_raster(u, v))   # +inf beyond the grid
        return np.where(np.isinf(q), -np.inf, q)

    def floor_envelope(self, radius_quads: int) -> "Envelope":
        """The *negated* lowest quad corner within ``radius_quads`` quads of a point (+inf: not flyable):
        ``-floor_envelope(r).at_local(x, y)`` is a lower bound of the terrain between the optimiser's samples,
        what an upper AGL limit must be proven against."""
        return Envelope(self, radius_quads, -self._quad_min)

    def _lookup(self, grid_q, u, v):
        return _lookup(grid_q, u, v, (self._r0, self._c0))

    @property
    def quad_relief_m(self) -> np.ndarray:
        """Highest minus lowest corner of every loaded quad (+inf where not flyable); index it with
        :meth:`quad_index_at_latlon`."""
        r = self._quad_max - self._quad_min
        return np.where(np.isfinite(r), r, np.inf)

    def quad_index_at_latlon(self, lat_deg, lon_deg) -> tuple[np.ndarray, np.ndarray]:
        """(row, column) in the loaded quad grids of the quad holding each point (may fall outside them)."""
        u, v = self._raster_pixel_from_latlon(np.asarray(lat_deg, float), np.asarray(lon_deg, float))
        return (np.floor(np.asarray(v) + 1.0).astype(np.int64) - self._r0,
                np.floor(np.asarray(u) + 1.0).astype(np.int64) - self._c0)

    def relief_envelope(self, radius_quads: int) -> "Envelope":
        """The largest quad relief (highest minus lowest corner) within ``radius_quads`` quads of a point: how
        far the bilinear terrain there can lie below the conservative terrain."""
        return Envelope(self, radius_quads, self._quad_max - self._quad_min)

    def quad_range_in_box(self, u0: float, v0: float, u1: float, v1: float) -> tuple[float, float]:
        """(highest, lowest) quad corner over every quad meeting the pixel box; (+inf, -inf) if it leaves
        the loaded terrain or meets nodata."""
        (ru0, ru1), (rv0, rv1) = self._to_raster(np.array([u0, u1]), np.array([v0, v1]))
        rows, cols = self._quad_max.shape
        a0, a1 = (int(math.floor(x + 1.0)) - self._r0 for x in (rv0, rv1))
        b0, b1 = (int(math.floor(x + 1.0)) - self._c0 for x in (ru0, ru1))
        if a0 < 0 or b0 < 0 or a1 >= rows or b1 >= cols:
            return math.inf, -math.inf
        return (float(self._quad_max[a0:a1 + 1, b0:b1 + 1].max()),
                float(self._quad_min[a0:a1 + 1, b0:b1 + 1].min()))


class Envelope:
    """Quad maxima dilated by a radius: an upper bound of the terrain near a point, looked up in O(1)."""

    def __init__(self, terrain: Terrain, radius_quads: int, grid: np.ndarray | None = None):
        r = max(0, int(radius_quads))
        grid = terrain._quad_max if grid is None else np.where(np.isfinite(grid), grid, np.inf)
        self.radius_quads = r
        self._terrain = terrain
        self._grid = _square_max(grid, r)

    def at_local(self, x_m, y_m):
        """Upper bound of the terrain AMSL near local points (fast lookup-table transform); +inf if outside."""
        t = self._terrain
        return t._lookup(self._grid, *t._raster_pixel_from_local(x_m, y_m, exact=False))


def _square_max(q: np.ndarray, r: int) -> np.ndarray:
    """The maximum over the (2r + 1) x (2r + 1) square around every cell, +inf (not flyable) beyond the grid.

    Separable: the maximum along the rows, then along the columns, 2 (2r + 1) passes instead of (2r + 1)^2;
    a maximum is exact, so the result is the same whatever the order."""
    rows = np.pad(q, ((r, r), (0, 0)), mode="constant", constant_values=np.inf)
    out = rows[:q.shape[0]].copy()
    for d in range(1, 2 * r + 1):
        np.maximum(out, rows[d:d + q.shape[0]], out=out)
    cols = np.pad(out, ((0, 0), (r, r)), mode="constant", constant_values=np.inf)
    out = cols[:, :q.shape[1]].copy()
    for d in range(1, 2 * r + 1):
        np.maximum(out, cols[:, d:d + q.shape[1]], out=out)
    return out


def _lookup(grid_q: np.ndarray, u, v, origin=(0, 0)):
    """Value of the quad (padded-grid cell) holding raster pixel-centre point (u, v); +inf outside the grid.

    ``grid_q`` holds the raster's quads from row ``origin[0]``, column ``origin[1]`` on (a window's)."""
    a = np.floor(np.asarray(v) + 1.0)
    b = np.floor(np.asarray(u) + 1.0)
    if origin[0] or origin[1]:
        a = a - origin[0]
        b = b - origin[1]
    rows, cols = grid_q.shape
    ok = (a >= 0) & (a < rows) & (b >= 0) & (b < cols)
    ai = np.where(ok, a, 0).astype(np.intp)
    bi = np.where(ok, b, 0).astype(np.intp)
    return np.where(ok, grid_q[ai, bi], np.inf)


def _bilinear(grid: np.ndarray, fx, fy, full_shape=None, origin=(0, 0)):
    """Bilinear interpolation of ``grid[row, col]`` at fractional (col=fx, row=fy), clamped to the grid.

    ``grid`` may be a window, from row ``origin[0]``, column ``origin[1]`` on, of a grid of ``full_shape``:
    the clamping and the arithmetic are the full grid's; a point whose support leaves the window is NaN."""
    rows, cols = full_shape or grid.shape
    fx = np.clip(np.asarray(fx, float), 0.0, cols - 1.0)
    fy = np.clip(np.asarray(fy, float), 0.0, rows - 1.0)
    x0 = np.minimum(np.floor(fx).astype(np.intp), cols - 2)
    y0 = np.minimum(np.floor(fy).astype(np.intp), rows - 2)
    tx = fx - x0
    ty = fy - y0
    if origin[0] or origin[1] or grid.shape != (rows, cols):
        xw = x0 - origin[1]
        yw = y0 - origin[0]
        ok = (xw >= 0) & (xw < grid.shape[1] - 1) & (yw >= 0) & (yw < grid.shape[0] - 1)
        xw = np.where(ok, xw, 0)
        yw = np.where(ok, yw, 0)
        g00 = grid[yw, xw]
        g01 = grid[yw, xw + 1]
        g10 = grid[yw + 1, xw]
        g11 = grid[yw + 1, xw + 1]
        h = (g00 * (1 - tx) + g01 * tx) * (1 - ty) + (g10 * (1 - tx) + g11 * tx) * ty
        return np.where(ok, h, np.nan)
    g00 = grid[y0, x0]
    g01 = grid[y0, x0 + 1]
    g10 = grid[y0 + 1, x0]
    g11 = grid[y0 + 1, x0 + 1]
    return (g00 * (1 - tx) + g01 * tx) * (1 - ty) + (g10 * (1 - tx) + g11 * tx) * ty


#: The void value of SRTM HGT tiles ("voids ... are flagged with the value -32768", SRTM documentation; the
#: lowest int16). A int16 DTM that declares no nodata but holds it (an HGT converted without ``-a_nodata``)
#: means voids there: no terrain lies 32 km below the sea (the deepest is about -11 km), so reading it as a
#: height would put the vehicle's terrain following 32 km too low and hide real ground.
SRTM_VOID = -32768


def _check_earth_crs(path: str, crs) -> None:
    """A DTM's CRS must place it on the Earth (geographic or projected, convertible to WGS 84): an
    engineering / LOCAL_CS frame (a site's own X/Y) has no latitude or longitude."""
    from pyproj import CRS
    from pyproj.exceptions import CRSError, ProjError

    try:
        c = CRS.from_user_input(crs.to_wkt())
        if not (c.is_geographic or c.is_projected):
            raise TerrainError(f"{path}: the DTM's coordinate reference system ({c.type_name}, {c.name!r}) is "
                               "not tied to the Earth: no latitude/longitude can be placed on it (use a DTM in a "
                               "geographic or projected CRS)")
        from pyproj import Transformer

        Transformer.from_crs(CRS.from_epsg(4326), c, always_xy=True)
    except (CRSError, ProjError) as exc:
        raise TerrainError(f"{path}: the DTM's coordinate reference system cannot be converted from WGS 84 "
                           f"({str(exc).splitlines()[0]})") from None


#: rows read at a time when a whole raster is scanned for its height range (bounded memory on any raster)
_SCAN_CELLS = 1 << 22


class TerrainSource:
    """An opened DTM: one rasterio dataset kept open, so that many missions read their own windows from it.

    Use :func:`open_source`; close it (or use it as a context manager) when done. A rasterio dataset is not
    for concurrent use: keep one source per thread (the batch planner keeps one per worker).
    """

    def __init__(self, path):
        import rasterio
        from rasterio.errors import RasterioIOError

        if isinstance(path, (list, tuple)):  # tiles: one raster through a VRT mosaic (nica_mission.mosaic)
            from .mosaic import mosaic_vrt

            tiles = tuple(os.fspath(t) for t in path)
            dataset = mosaic_vrt(tiles)
            path = f"mosaic of {len(tiles)} tiles ({', '.join(os.path.basename(t) for t in tiles)})"
        else:
            path = dataset = os.fspath(path)
            if not os.path.exists(path):
                raise TerrainError(f"{path}: no such DTM file")
            if not os.path.isfile(path):   # GDAL would block on a FIFO, and a folder is no raster
                raise TerrainError(f"{path}: not a DTM file (a directory, FIFO or device)")
        self.path = path
        self._dataset = dataset
        try:
            self._ds = rasterio.open(dataset)
        except RasterioIOError as exc:
            raise TerrainError(f"{path}: not a readable raster ({str(exc).splitlines()[0]})") from None
        ds = self._ds
        try:
            if ds.crs is None:
                raise TerrainError(f"{path}: the DTM has no coordinate reference system")
            if ds.count < 1:
                raise TerrainError(f"{path}: the DTM has no band")
            if abs(ds.transform.b) > 1e-12 or abs(ds.transform.d) > 1e-12:
                raise TerrainError(f"{path}: rotated rasters are not supported")
            _check_earth_crs(path, ds.crs)
        except TerrainError:
            ds.close()
            raise
        self.transform = ds.transform
        self.crs_wkt = ds.crs.to_wkt()
        self.shape = (ds.height, ds.width)
        self._range = None
        # SRTM's void (-32768 in int16, the HGT format's "no data") where the file declares no nodata of its own
        self._void = SRTM_VOID if ds.nodata is None and ds.dtypes[0] == "int16" else None

    def close(self) -> None:
        self._ds.close()

    def __enter__(self) -> "TerrainSource":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def read(self, row_off: int = 0, col_off: int = 0, rows: int | None = None, cols: int | None = None, *,
             out_shape: tuple[int, int] | None = None):
        """Heights (float64, NaN where GDAL's mask says nodata) of a block of the raster: only that block is
        read and decoded. ``out_shape`` reads it decimated (GDAL's nearest-cell resampling, or an overview):
        for pictures, never for a proof."""
        from rasterio.errors import RasterioIOError
        from rasterio.windows import Window

        rows = self.shape[0] - row_off if rows is None else rows
        cols = self.shape[1] - col_off if cols is None else cols
        window = Window(col_off, row_off, cols, rows)
        shape = {} if out_shape is None else {"out_shape": tuple(int(n) for n in out_shape)}
        try:
            raw = self._ds.read(1, window=window, **shape)
            valid = self._ds.read_masks(1, window=window, **shape) > 0  # nodata values and any internal mask
            if self._void is not None:
                valid &= raw != self._void
            heights = raw.astype(np.float64)
        except RasterioIOError as exc:
            raise TerrainError(f"{self.path}: not a readable raster ({str(exc).splitlines()[0]})") from None
        heights[~valid] = np.nan
        return heights

    @property
    def height_range_m(self) -> tuple[float, float]:
        """Lowest and highest valid height of the whole raster, scanned once in strips of whole block rows
        (each block decoded once, memory bounded by a strip whatever the raster's size)."""
        if self._range is None:
            import rasterio
            from rasterio.errors import RasterioIOError
            from rasterio.windows import Window

            # A window asks for the range when the planner first needs it, maybe after its source was closed.
            ds = self._ds if not self._ds.closed else rasterio.open(self._dataset)
            try:
                rows, cols = self.shape
                block = max(1, ds.block_shapes[0][0])
                step = max(block, _SCAN_CELLS // max(1, cols) // block * block)
                low, high = math.inf, -math.inf
                for r in range(0, rows, step):
                    # masked: GDAL's mask (nodata values and any internal mask), as read() applies it
                    h = ds.read(1, window=Window(0, r, cols, min(step, rows - r)), masked=True)
                    if np.issubdtype(h.dtype, np.floating):
                        h = np.ma.masked_invalid(h)
                    if self._void is not None:
                        h = np.ma.masked_equal(h, self._void)
                    if h.count():
                        low, high = min(low, float(h.min())), max(high, float(h.max()))
            except RasterioIOError as exc:
                raise TerrainError(f"{self.path}: not a readable raster ({str(exc).splitlines()[0]})") from None
            finally:
                if ds is not self._ds:
                    ds.close()
            if low > high:
                raise TerrainError(f"{self.path}: the raster holds no valid height")
            self._range = (low, high)
        return self._range

    def frame(self, center_latlon=None) -> RasterFrame:
        """The raster's geometry from the local frame centred on ``center_latlon`` (default: its centre)."""
        return RasterFrame(self.crs_wkt, self.transform, self.shape, center_latlon=center_latlon, path=self.path)

    def terrain(self, frame: RasterFrame | None = None, *, box: LocalBox | None = None,
                margin_cells: int = 0, center_latlon=None, window_cells=None) -> Terrain:
        """The terrain of the whole raster, or only of the cells under ``box`` (local metres of ``frame``)
        grown by ``margin_cells`` (or of ``window_cells = (row_off, col_off, rows, cols)``): only those cells
        are read."""
        frame = frame or self.frame(center_latlon)
        if box is None and window_cells is None:
            return Terrain(self.read(), self.transform, self.crs_wkt, path=self.path, frame=frame)
        r0, c0, rows, cols = window_cells or frame.pixel_window(box, margin_cells)
        if rows == 0 or cols == 0:
            raise TerrainError(f"{self.path}: the DTM does not cover the mission's area")
        window = RasterWindow(r0, c0, self.shape, self.transform, lambda: self.height_range_m)
        return Terrain(self.read(r0, c0, rows, cols), self.transform, self.crs_wkt, path=self.path,
                       window=window, frame=frame)


def terrain_around(source: TerrainSource, lat_deg, lon_deg, margin_m: float, *, center_latlon=None) -> Terrain:
    """The terrain within ``margin_m`` of the bounding box of some points (a mission's positions): the local
    frame centred on ``center_latlon`` (default: the box's centre), only those cells read."""
    lat = np.atleast_1d(np.asarray(lat_deg, float))
    lon = np.atleast_1d(np.asarray(lon_deg, float))
    if center_latlon is None:
        center_latlon = (float(lat.min() + lat.max()) / 2.0, float(lon.min() + lon.max()) / 2.0)
    frame = source.frame(center_latlon)
    x, y = frame.local_from_latlon(lat, lon)
    box = LocalBox(float(np.min(x)) - margin_m, float(np.min(y)) - margin_m, float(np.max(x)) + margin_m,
                   float(np.max(y)) + margin_m)
    if frame.pixel_window(box, 4)[2] == 0:
        # Nothing of the raster near the points: its corner cells, so that a check of the points can say
        # they are off the DTM without reading more.
        return source.terrain(frame, window_cells=(0, 0, min(2, source.shape[0]), min(2, source.shape[1])))
    return source.terrain(frame, box=box, margin_cells=4)


def open_source(path) -> TerrainSource:
    """Open a single-band DTM (heights in metres AMSL; a GeoTIFF, a VRT, or a list of tiles on one grid, see
    :mod:`nica_mission.mosaic`) for window reads. Raises :class:`TerrainError` with a one-line message for a
    missing file, a non-raster, a raster without CRS or rotated."""
    return TerrainSource(path)


def open_terrain(path, *, center_latlon=None) -> Terrain:
    """Read a whole single-band GeoTIFF DTM (heights in metres AMSL) with rasterio.

    ``center_latlon`` centres the local frame (default: the raster's centre). Raises :class:`TerrainError`
    with a one-line message for a missing file, a non-raster, a raster without CRS or without valid heights.
    """
    with open_source(path) as source:
        return source.terrain(center_latlon=center_latlon)
