"""Window reads: a mission's window answers every query inside it as the whole raster does, bit for bit."""

import numpy as np
import pytest

from conftest import REPO
from nica_mission.terrain import LocalBox, open_source, open_terrain

N44 = f"{REPO}/dtm/n44w072_srtm3.tif"
CENTRE = (44.31, -71.46)


@pytest.fixture(scope="module")
def pair():
    with open_source(N44) as src:
        frame = src.frame(CENTRE)
        box = LocalBox(-20_000.0, -9_000.0, 17_000.0, 12_000.0)
        window = src.terrain(frame, box=box, margin_cells=3)
    return open_terrain(N44, center_latlon=CENTRE), window, box


def test_only_the_window_is_loaded(pair):
    whole, win, _ = pair
    assert whole.shape == (1201, 1201)
    assert win.heights_m.size < 0.3 * whole.heights_m.size and win.shape == win.heights_m.shape
    assert win.raster_shape == whole.shape
    # the raster-wide figures are the whole raster's (the planner decodes altitudes from the lowest terrain)
    assert (win.min_height_m, win.max_height_m) == (whole.min_height_m, whole.max_height_m)
    assert win.cell_size_m == whole.cell_size_m and win.bounds_local == whole.bounds_local
    # the loaded heights are the raster's, where the window says
    r0, c0 = win.window.row_off, win.window.col_off
    assert np.array_equal(win.heights_m, whole.heights_m[r0:r0 + win.shape[0], c0:c0 + win.shape[1]],
                          equal_nan=True)


def test_queries_inside_the_window_are_bit_for_bit_the_whole_rasters(pair):
    whole, win, box = pair
    rng = np.random.default_rng(1)
    x = rng.uniform(box.x_min_m, box.x_max_m, 20_000)
    y = rng.uniform(box.y_min_m, box.y_max_m, 20_000)
    lat, lon = whole.latlon_from_local(x, y)
    assert np.array_equal(win.height_at_latlon(lat, lon), whole.height_at_latlon(lat, lon))
    assert np.array_equal(win.height(x, y, exact=False), whole.height(x, y, exact=False))
    uw, vw = win.pixel_from_latlon(lat, lon)
    uf, vf = whole.pixel_from_latlon(lat, lon)
    # pixel coordinates are the window's own (consistent with its transform and heights_m)
    assert np.array_equal(uw + win.window.col_off, uf) and np.array_equal(vw + win.window.row_off, vf)
    assert np.array_equal(win.quad_max_at_pixel(uw, vw), whole.quad_max_at_pixel(uf, vf))
    # legs of up to 40 cells from the first 2,000 points to points near them
    n = 2_000
    x1 = np.clip(x[:n] + rng.uniform(-2_600, 2_600, n), box.x_min_m, box.x_max_m)
    y1 = np.clip(y[:n] + rng.uniform(-2_600, 2_600, n), box.y_min_m, box.y_max_m)
    lat1, lon1 = whole.latlon_from_local(x1, y1)
    uw1, vw1 = win.pixel_from_latlon(lat1, lon1)
    uf1, vf1 = whole.pixel_from_latlon(lat1, lon1)
    z0, z1 = rng.uniform(500, 2500, n), rng.uniform(500, 2500, n)
    from nica_mission.flight.legs import Legs, evaluate

    for follow in (False, True):
        legs = Legs(lat[:n], lon[:n], z0, lat1, lon1, z1, np.full(n, follow))
        cw, cf = evaluate(win, legs), evaluate(whole, legs)
        # The exact leg evaluation cuts legs at grid lines in the terrain's own pixel frame: a window's frame
        # is the raster's shifted by whole pixels, so the cuts agree to float round-off, not bit for bit.
        assert all(np.allclose(getattr(cw, k), getattr(cf, k), rtol=0, atol=1e-9)
                   for k in ("clearance_m", "t_clearance", "max_alt_m", "top_m"))
    ew, ef = win.envelope(3), whole.envelope(3)
    assert np.array_equal(ew.at_local(x, y), ef.at_local(x, y))


def test_outside_the_window_is_not_flyable(pair):
    whole, win, box = pair
    x, y = np.array([box.x_max_m + 15_000.0]), np.array([box.y_min_m - 15_000.0])
    assert np.isfinite(whole.height(x, y)).all()
    assert np.isnan(win.height(x, y)).all()
    u, v = win.pixel_from_local(x, y)
    assert win.quad_max_at_pixel(u, v)[0] == np.inf
    assert win.envelope(2).at_local(x, y)[0] == np.inf
    from nica_mission.flight.legs import Legs, evaluate

    lat0, lon0 = win.latlon_from_local(np.array([0.0]), np.array([0.0]))
    lat1, lon1 = win.latlon_from_local(x, y)
    for follow in (False, True):
        legs = Legs(np.asarray(lat0), np.asarray(lon0), np.array([9000.0]), np.asarray(lat1), np.asarray(lon1),
                    np.array([9000.0]), np.array([follow]))
        assert evaluate(win, legs).clearance_m[0] == -np.inf


@pytest.mark.parametrize("name", ["north_tehran", "white_mountains"])
def test_a_plan_on_the_window_is_the_plan_on_the_whole_raster(name):
    from nica_mission.planner import load_terrain_for, plan
    from nica_mission.spec import load_spec

    spec = load_spec(f"{REPO}/missions/{name}.toml").replace("planner", population=30, iterations=25)
    mid = tuple((a + b) / 2 for a, b in zip(spec.mission.launch, spec.mission.landing))
    win = load_terrain_for(spec)
    whole = open_terrain(spec.mission.dtm, center_latlon=mid)
    assert win.heights_m.size < whole.heights_m.size  # these missions' windows leave cells out
    a, b = plan(spec, whole), plan(spec, win)
    assert np.array_equal(a.optimize.x, b.optimize.x) and a.optimize.fun == b.optimize.fun
    assert a.violations == b.violations


def test_the_height_range_is_scanned_in_strips_and_only_when_needed(monkeypatch):
    import nica_mission.terrain as terrain

    monkeypatch.setattr(terrain, "_SCAN_CELLS", 1201 * 7)  # a block row (256 rows) at a time: 5 strips
    whole = open_terrain(N44)
    with open_source(N44) as src:
        t = terrain.terrain_around(src, [44.25, 44.27], [-71.44, -71.37], 500.0)
        assert src._range is None  # a window for validate: no scan of the raster
        assert (t.min_height_m, t.max_height_m) == (whole.min_height_m, whole.max_height_m)
        assert src._range == (whole.min_height_m, whole.max_height_m)


def test_a_window_pickles_with_its_height_range(pair):
    import pickle

    whole, win, box = pair
    again = pickle.loads(pickle.dumps(win))
    x = np.linspace(box.x_min_m, box.x_max_m, 50)
    y = np.linspace(box.y_min_m, box.y_max_m, 50)
    assert np.array_equal(again.height(x, y), win.height(x, y))
    assert (again.min_height_m, again.window.height_range_m) == (whole.min_height_m,
                                                               (whole.min_height_m, whole.max_height_m))
