"""Terrain queries against the raw rasters, in geographic and projected CRSs."""

import numpy as np
import pytest
import rasterio
from rasterio.warp import Resampling, calculate_default_transform, reproject

from conftest import REPO
from nica_mission.errors import TerrainError
from nica_mission.terrain import open_terrain

TEHRAN = f"{REPO}/dtm/north_tehran_globe30s.tif"
DAMAVAND = f"{REPO}/dtm/damavand_south_srtm1.tif"


def test_bilinear_equals_cell_values_at_centres():
    t = open_terrain(DAMAVAND)
    with rasterio.open(DAMAVAND) as ds:
        raw = ds.read(1).astype(float)
        rows = np.array([0, 10, 100, 319])
        cols = np.array([0, 20, 150, 214])
        lon, lat = rasterio.transform.xy(ds.transform, rows, cols)
    assert np.allclose(t.height_at_latlon(np.array(lat), np.array(lon)), raw[rows, cols], atol=1e-6)


def test_local_frame_round_trip_and_lookup_accuracy():
    t = open_terrain(TEHRAN)
    lat, lon = np.array([35.5, 35.8, 36.1]), np.array([51.0, 51.4, 51.8])
    x, y = t.local_from_latlon(lat, lon)
    la, lo = t.latlon_from_local(x, y)
    assert np.allclose(la, lat, atol=1e-9) and np.allclose(lo, lon, atol=1e-9)
    b = t.bounds_local
    rng = np.random.default_rng(0)
    xs, ys = rng.uniform(b.x_min_m, b.x_max_m, 5000), rng.uniform(b.y_min_m, b.y_max_m, 5000)
    exact = np.array(t.pixel_from_local(xs, ys))
    fast = np.array(t.pixel_from_local(xs, ys, exact=False))
    assert np.abs(exact - fast).max() < 1e-3  # of a cell


def _legs_at_pixels(t, u0, v0, z0, u1, v1, z1, follow):
    from nica_mission.flight.legs import Legs

    def latlon(u, v):
        X, Y = t.transform * (np.asarray(u, float) + 0.5, np.asarray(v, float) + 0.5)   # EPSG:4326 DTMs
        return np.asarray(Y), np.asarray(X)

    (la0, lo0), (la1, lo1) = latlon(u0, v0), latlon(u1, v1)
    n = la0.size
    b = lambda x: np.broadcast_to(np.asarray(x, float), (n,)).copy()
    return Legs(la0, lo0, b(z0), la1, lo1, b(z1), np.full(n, follow))


def test_outside_and_nodata_are_not_flyable(tmp_path):
    from nica_mission.flight.legs import evaluate

    t = open_terrain(TEHRAN)
    assert np.isnan(t.height_at_latlon(40.0, 51.5))
    u, v = t.pixel_from_latlon(35.8, 51.5)
    for follow in (False, True):
        legs = _legs_at_pixels(t, np.atleast_1d(u), np.atleast_1d(v), 5000, np.atleast_1d(u + 500),
                               np.atleast_1d(v), 5000, follow)
        assert evaluate(t, legs).clearance_m[0] == -np.inf
    # a raster with a nodata hole
    with rasterio.open(TEHRAN) as ds:
        prof, data = ds.profile, ds.read(1)
    data[40:44, 50:54] = prof["nodata"]
    path = tmp_path / "hole.tif"
    with rasterio.open(path, "w", **prof) as out:
        out.write(data, 1)
    th = open_terrain(path)
    with rasterio.open(path) as ds:
        lon, lat = rasterio.transform.xy(ds.transform, 42, 52)
    assert np.isnan(th.height_at_latlon(lat, lon))
    uu, vv = th.pixel_from_latlon(lat, lon)
    for follow in (False, True):
        legs = _legs_at_pixels(th, np.atleast_1d(uu - 5), np.atleast_1d(vv), 9000, np.atleast_1d(uu + 5),
                               np.atleast_1d(vv), 9000, follow)
        assert evaluate(th, legs).clearance_m[0] == -np.inf


@pytest.mark.parametrize("follow", [False, True], ids=["straight", "terrain-following"])
def test_exact_leg_clearance_bounds_dense_samples_and_is_tight(follow):
    """flight.legs.evaluate: never above the clearance over dense samples of either reading of the DTM (the
    quad maxima bound bilinear and nearest cell), and within the sampling error of it (it is exact)."""
    from nica_mission.flight.legs import evaluate

    t = open_terrain(DAMAVAND)
    rng = np.random.default_rng(1)
    rows, cols = t.shape
    n = 120
    u0, v0 = rng.uniform(0, cols - 1, n), rng.uniform(0, rows - 1, n)
    u1, v1 = np.clip(u0 + rng.normal(0, 15, n), 0, cols - 1), np.clip(v0 + rng.normal(0, 15, n), 0, rows - 1)
    z0, z1 = (rng.uniform(0, 300, n), rng.uniform(0, 300, n)) if follow else \
        (rng.uniform(3000, 6000, n), rng.uniform(3000, 6000, n))
    fig = evaluate(t, _legs_at_pixels(t, u0, v0, z0, u1, v1, z1, follow))
    s = np.linspace(0, 1, 20001)[None, :]
    uu, vv = u0[:, None] + (u1 - u0)[:, None] * s, v0[:, None] + (v1 - v0)[:, None] * s
    zz = z0[:, None] + (z1 - z0)[:, None] * s
    h = t.height_at_pixel(uu, vv)
    flown = h + zz if follow else zz
    nearest = t.heights_m[np.clip(np.floor(vv + 0.5).astype(int), 0, rows - 1),
                          np.clip(np.floor(uu + 0.5).astype(int), 0, cols - 1)]
    assert np.all(t.quad_max_at_pixel(uu, vv) >= np.maximum(h, nearest) - 1e-9)
    sampled = (flown - t.quad_max_at_pixel(uu, vv)).min(axis=1)
    assert np.all(fig.clearance_m <= sampled + 1e-9)
    assert np.all(sampled - fig.clearance_m < 0.5)   # 20001 samples of legs up to ~50 cells
    assert np.all((fig.t_clearance >= 0) & (fig.t_clearance <= 1))
    assert np.all(fig.max_alt_m >= flown.max(axis=1) - 1e-9) and np.all(fig.max_alt_m - flown.max(axis=1) < 0.5)

def test_projected_dtm_gives_the_same_heights(tmp_path):
    """Any GeoTIFF: the shipped geographic DTM reprojected to UTM 39N reads the same terrain."""
    dst = tmp_path / "utm.tif"
    with rasterio.open(DAMAVAND) as src:
        transform, w, h = calculate_default_transform(src.crs, "EPSG:32639", src.width, src.height, *src.bounds,
                                                      resolution=10.0)
        prof = src.profile | {"crs": "EPSG:32639", "transform": transform, "width": w, "height": h,
                              "dtype": "float32", "nodata": -32768.0}
        with rasterio.open(dst, "w", **prof) as out:
            reproject(rasterio.band(src, 1), rasterio.band(out, 1), resampling=Resampling.bilinear,
                      dst_nodata=-32768.0)
    geo, utm = open_terrain(DAMAVAND), open_terrain(dst)
    lat = np.linspace(35.89, 35.94, 20)
    lon = np.linspace(52.10, 52.13, 20)
    diff = np.abs(geo.height_at_latlon(lat, lon) - utm.height_at_latlon(lat, lon))
    assert np.nanmax(diff) < 40.0 and np.isfinite(diff).all()  # resampling smooths a little, nothing more
    assert abs(utm.cell_size_m - 10.0) < 0.01


def test_errors_name_the_file(tmp_path):
    with pytest.raises(TerrainError, match="no such DTM"):
        open_terrain(tmp_path / "missing.tif")
    bad = tmp_path / "text.tif"
    bad.write_text("not a raster")
    with pytest.raises(TerrainError, match="text.tif"):
        open_terrain(bad)
    nocrs = tmp_path / "nocrs.tif"
    with rasterio.open(nocrs, "w", driver="GTiff", width=4, height=4, count=1, dtype="int16") as out:
        out.write(np.ones((4, 4), dtype="int16"), 1)
    with pytest.raises(TerrainError, match="coordinate reference system"):
        open_terrain(nocrs)
