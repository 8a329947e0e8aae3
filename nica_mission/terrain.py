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
bounds both the bilinear and the nearest-cell reading of the DTM. :meth:`Terrain.leg_clearance` enumerates every
quad a straight segment (straight in the DTM's pixel space, which is affine in the DTM's CRS) crosses: a
supercover walk with steps of at most half a cell in either axis, counting both corner-mixed quads of every
step, so no crossed quad is missed.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass

import numpy as np

from .errors import TerrainError

# Half a quad in either axis between walk samples: each step changes the quad index by at most one per axis.
_WALK_STEP = 0.5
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


class Terrain:
    """A DTM with bilinear and conservative height queries in a local metric frame.

    Use :func:`open_terrain`. Arrays returned are float64; NaN (or +inf for the conservative query) marks
    terrain that is not flyable.
    """

    def __init__(self, heights_m: np.ndarray, transform, crs, *, path: str = "", center_latlon=None):
        from pyproj import CRS, Transformer

        self.path = path
        self.crs = CRS.from_user_input(crs)
        self.transform = transform  # affine: (col, row) of pixel corners -> DTM CRS
        self._inverse = ~transform
        h = np.asarray(heights_m, dtype=np.float64)
        self.shape = h.shape
        self.heights_m = h
        # Edge-replicated padding: padded[i + 1, j + 1] == h[i, j].
        self._padded = np.pad(h, 1, mode="edge")
        p = self._padded
        q = np.maximum(np.maximum(p[:-1, :-1], p[:-1, 1:]), np.maximum(p[1:, :-1], p[1:, 1:]))
        self._quad_max = np.where(np.isnan(q), np.inf, q)  # shape (H + 1, W + 1)
        q = np.minimum(np.minimum(p[:-1, :-1], p[:-1, 1:]), np.minimum(p[1:, :-1], p[1:, 1:]))
        self._quad_min = np.where(np.isnan(q), -np.inf, q)
        finite = h[np.isfinite(h)]
        if finite.size == 0:
            raise TerrainError(f"{path or 'dtm'}: the raster holds no valid height")
        self.min_height_m = float(finite.min())
        self.max_height_m = float(finite.max())

        wgs84 = CRS.from_epsg(4326)
        if center_latlon is None:
            rows, cols = self.shape
            cx, cy = transform @ (cols / 2.0, rows / 2.0)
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
        X, Y = self._wgs_to_dtm.transform(np.asarray(lon_deg, float), np.asarray(lat_deg, float))
        return self._pixel_from_crs(X, Y)

    def pixel_from_local(self, x_m, y_m, *, exact: bool = True):
        """Local metres -> pixel-centre coordinates.

        ``exact=False`` evaluates a bivariate cubic fitted by least squares to pyproj's exact mapping over the
        footprint (checked on a finer grid at load: at most ``fast_error_px``, about 1e-3 of a cell on the
        shipped 1 x 1 degree tile): the optimiser's hot path, several times faster than a pyproj call.
        """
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
        col, row = self._inverse @ (np.asarray(X, float), np.asarray(Y, float))
        return np.asarray(col) - 0.5, np.asarray(row) - 0.5

    # ----- heights --------------------------------------------------------------------------------------
    def height_at_pixel(self, u, v):
        """Bilinear height AMSL at pixel-centre coordinates; NaN outside the footprint or next to nodata."""
        u = np.asarray(u, float)
        v = np.asarray(v, float)
        rows, cols = self.shape
        inside = (u >= -0.5) & (u <= cols - 0.5) & (v >= -0.5) & (v <= rows - 0.5)
        h = _bilinear(self._padded, np.clip(u + 1.0, 0.5, cols + 0.5), np.clip(v + 1.0, 0.5, rows + 0.5))
        return np.where(inside, h, np.nan)

    def height_at_latlon(self, lat_deg, lon_deg):
        return self.height_at_pixel(*self.pixel_from_latlon(lat_deg, lon_deg))

    def height(self, x_m, y_m, *, exact: bool = True):
        """Bilinear height AMSL at local coordinates (metres)."""
        return self.height_at_pixel(*self.pixel_from_local(x_m, y_m, exact=exact))

    def envelope(self, radius_quads: int) -> "Envelope":
        """The highest terrain within ``radius_quads`` quads of a point: the optimiser's cheap upper bound."""
        return Envelope(self, radius_quads)

    def relief_envelope(self, radius_quads: int) -> "Envelope":
        """The largest quad relief (highest minus lowest corner) within ``radius_quads`` quads of a point: how
        far the bilinear terrain there can lie below the conservative terrain."""
        return Envelope(self, radius_quads, self._quad_max - self._quad_min)

    def quad_max_at_pixel(self, u, v):
        """Highest corner of the quad holding each point; +inf outside the footprint or next to nodata."""
        return _lookup(self._quad_max, u, v)

    def quad_range_in_box(self, u0: float, v0: float, u1: float, v1: float) -> tuple[float, float]:
        """(highest, lowest) quad corner over every quad meeting the pixel box; (+inf, -inf) if it leaves
        the raster or meets nodata."""
        rows, cols = self._quad_max.shape
        a0, a1 = math.floor(v0 + 1.0), math.floor(v1 + 1.0)
        b0, b1 = math.floor(u0 + 1.0), math.floor(u1 + 1.0)
        if a0 < 0 or b0 < 0 or a1 >= rows or b1 >= cols:
            return math.inf, -math.inf
        return (float(self._quad_max[a0:a1 + 1, b0:b1 + 1].max()),
                float(self._quad_min[a0:a1 + 1, b0:b1 + 1].min()))

    def leg_clearance(self, u0, v0, z0, u1, v1, z1):
        """Conservative clearance of straight legs, vectorised over legs.

        Legs run straight in pixel space from (u0, v0) at altitude z0 (m AMSL) to (u1, v1) at z1, the altitude
        varying linearly. Returns ``(clearance_m, t_worst, max_terrain_m)``: the smallest altitude above the
        highest terrain any part of the leg can meet, the leg fraction where it occurs and that terrain height.
        ``-inf`` clearance means the leg leaves the DTM or touches nodata.
        """
        u0, v0, z0, u1, v1, z1 = np.broadcast_arrays(*(np.atleast_1d(np.asarray(a, float))
                                                       for a in (u0, v0, z0, u1, v1, z1)))
        n_legs = u0.size
        span = np.maximum(np.abs(u1 - u0), np.abs(v1 - v0))
        steps = np.maximum(1, np.ceil(span / _WALK_STEP).astype(np.int64))
        leg = np.repeat(np.arange(n_legs), steps)
        start = np.concatenate(([0], np.cumsum(steps)[:-1]))
        k = np.arange(leg.size) - start[leg]
        ta = k / steps[leg]
        tb = (k + 1) / steps[leg]
        ua = u0[leg] + (u1 - u0)[leg] * ta
        va = v0[leg] + (v1 - v0)[leg] * ta
        ub = u0[leg] + (u1 - u0)[leg] * tb
        vb = v0[leg] + (v1 - v0)[leg] * tb
        step_max = np.maximum.reduce([_lookup(self._quad_max, ua, va), _lookup(self._quad_max, ub, vb),
                                      _lookup(self._quad_max, ua, vb), _lookup(self._quad_max, ub, va)])
        z_low = np.minimum(z0[leg] + (z1 - z0)[leg] * ta, z0[leg] + (z1 - z0)[leg] * tb)
        margin = z_low - step_max
        order = np.lexsort((margin, leg))
        first = order[start]
        return margin[first], ta[first], step_max[first]

    # ----- internals ------------------------------------------------------------------------------------
    def _footprint_box(self) -> LocalBox:
        """The largest axis-aligned local rectangle inside the raster footprint (sampled edges)."""
        rows, cols = self.shape
        t = np.linspace(0.0, 1.0, 101)
        edges = {
            "west": (np.zeros_like(t), t * rows), "east": (np.full_like(t, cols), t * rows),
            "north": (t * cols, np.zeros_like(t)), "south": (t * cols, np.full_like(t, rows)),
        }
        xy = {}
        for name, (c, r) in edges.items():
            X, Y = self.transform @ (c, r)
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
            u, v = self.pixel_from_local(gx.ravel(), gy.ravel(), exact=True)
            return design(gx.ravel(), gy.ravel()), np.asarray(u), np.asarray(v)

        A, u, v = grid(_FIT_NODES // 2 + 1)
        normal = A.T @ A  # least squares through the normal equations: 10 x 10, well conditioned on [-1, 1]
        self._fit_u = np.linalg.solve(normal, A.T @ u)
        self._fit_v = np.linalg.solve(normal, A.T @ v)
        A, u, v = grid(_FIT_NODES)
        self.fast_error_px = float(max(np.abs(A @ self._fit_u - u).max(), np.abs(A @ self._fit_v - v).max()))

    def _cell_size(self) -> float:
        rows, cols = self.shape
        u = np.array([cols / 2 - 0.5, cols / 2 + 0.5, cols / 2 - 0.5])
        v = np.array([rows / 2 - 0.5, rows / 2 - 0.5, rows / 2 + 0.5])
        X, Y = self.transform @ (u + 0.5, v + 0.5)
        x, y = self._dtm_to_local.transform(X, Y)
        return float(min(math.hypot(x[1] - x[0], y[1] - y[0]), math.hypot(x[2] - x[0], y[2] - y[0])))


class Envelope:
    """Quad maxima dilated by a radius: an upper bound of the terrain near a point, looked up in O(1)."""

    def __init__(self, terrain: Terrain, radius_quads: int, grid: np.ndarray | None = None):
        q = terrain._quad_max if grid is None else np.where(np.isfinite(grid), grid, np.inf)
        from scipy.ndimage import maximum_filter

        r = max(0, int(radius_quads))
        out = maximum_filter(q, size=2 * r + 1, mode="constant", cval=np.inf)
        self.radius_quads = r
        self._terrain = terrain
        self._grid = out

    def at_local(self, x_m, y_m):
        """Upper bound of the terrain AMSL near local points (fast lookup-table transform); +inf if outside."""
        u, v = self._terrain.pixel_from_local(x_m, y_m, exact=False)
        return _lookup(self._grid, u, v)


def _lookup(grid_q: np.ndarray, u, v):
    """Value of the quad (padded-grid cell) holding pixel-centre point (u, v); +inf outside the grid."""
    a = np.floor(np.asarray(v) + 1.0)
    b = np.floor(np.asarray(u) + 1.0)
    rows, cols = grid_q.shape
    ok = (a >= 0) & (a < rows) & (b >= 0) & (b < cols)
    ai = np.where(ok, a, 0).astype(np.intp)
    bi = np.where(ok, b, 0).astype(np.intp)
    return np.where(ok, grid_q[ai, bi], np.inf)


def _bilinear(grid: np.ndarray, fx, fy):
    """Bilinear interpolation of ``grid[row, col]`` at fractional (col=fx, row=fy), clamped to the grid."""
    rows, cols = grid.shape
    fx = np.clip(np.asarray(fx, float), 0.0, cols - 1.0)
    fy = np.clip(np.asarray(fy, float), 0.0, rows - 1.0)
    x0 = np.minimum(np.floor(fx).astype(np.intp), cols - 2)
    y0 = np.minimum(np.floor(fy).astype(np.intp), rows - 2)
    tx = fx - x0
    ty = fy - y0
    g00 = grid[y0, x0]
    g01 = grid[y0, x0 + 1]
    g10 = grid[y0 + 1, x0]
    g11 = grid[y0 + 1, x0 + 1]
    return (g00 * (1 - tx) + g01 * tx) * (1 - ty) + (g10 * (1 - tx) + g11 * tx) * ty


def open_terrain(path, *, center_latlon=None) -> Terrain:
    """Read a single-band GeoTIFF DTM (heights in metres AMSL) with rasterio.

    ``center_latlon`` centres the local frame (default: the raster's centre). Raises :class:`TerrainError`
    with a one-line message for a missing file, a non-raster, a raster without CRS or without valid heights.
    """
    import rasterio
    from rasterio.errors import RasterioIOError

    path = os.fspath(path)
    if not os.path.exists(path):
        raise TerrainError(f"{path}: no such DTM file")
    try:
        with rasterio.open(path) as ds:
            if ds.crs is None:
                raise TerrainError(f"{path}: the DTM has no coordinate reference system")
            if ds.count < 1:
                raise TerrainError(f"{path}: the DTM has no band")
            heights = ds.read(1).astype(np.float64)
            valid = ds.read_masks(1) > 0  # GDAL's mask: nodata values and any internal mask
            heights[~valid] = np.nan
            transform, crs = ds.transform, ds.crs
    except RasterioIOError as exc:
        raise TerrainError(f"{path}: not a readable raster ({str(exc).splitlines()[0]})") from None
    if abs(transform.b) > 1e-12 or abs(transform.d) > 1e-12:
        raise TerrainError(f"{path}: rotated rasters are not supported")
    return Terrain(heights, transform, crs.to_wkt(), path=path, center_latlon=center_latlon)
