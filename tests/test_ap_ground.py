"""ArduPilot terrain-frame legs are proven over the ground the vehicle holds (AP_Terrain's grid, ap_terrain.py),
not over the DTM: the exact proof of flight/legs.py against dense sampling of that ground, across degree
lines, and the flight model, the loiter bound and the conversion reading it."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from conftest import DEFAULT_DTM
from nica_mission import ap_terrain as ap
from nica_mission.flight import legs as lg
from nica_mission.terrain import open_terrain

DAMAVAND = DEFAULT_DTM.replace("north_tehran_globe30s", "damavand_south_srtm1")
STEP_M = 0.05


def _random_legs(rng, n, lat_c, lon_c, span_deg, grid=100.0):
    lat0, lon0 = lat_c + rng.uniform(-span_deg, span_deg, n), lon_c + rng.uniform(-span_deg, span_deg, n)
    ang, length = rng.uniform(0, 2 * np.pi, n), rng.uniform(0.0003, 0.008, n)
    return lg.Legs(lat0, lon0, rng.uniform(20, 200, n), lat0 + length * np.cos(ang), lon0 + length * np.sin(ang),
                   rng.uniform(20, 200, n), np.ones(n, bool), grid)


def _dense(terrain, legs, i):
    """Flown altitude and conservative terrain every STEP_M along leg i, over ArduPilot's grid."""
    length = float(lg.horizontal_lengths_m(terrain, legs.take([i]))[0])
    t = np.linspace(0.0, 1.0, max(2, int(length / STEP_M) + 1))
    lat, lon = legs.at(np.full(t.size, i), t)
    alt = ap.grid_height_m(terrain, lat, lon) + legs.z0[i] + (legs.z1[i] - legs.z0[i]) * t
    return alt, terrain.quad_max_at_pixel(*terrain.pixel_from_latlon(lat, lon))


@pytest.mark.parametrize("dtm,lat_c,lon_c,span", [(DAMAVAND, 35.916, 52.115, 0.03),
                                                 # across 36 N and 51 E: the grid's corner changes there
                                                 (DEFAULT_DTM, 36.0, 51.0, 0.006)])
def test_exact_proof_matches_dense_sampling_of_the_held_ground(dtm, lat_c, lon_c, span):
    terrain = open_terrain(dtm, center_latlon=(lat_c, lon_c))
    legs = _random_legs(np.random.default_rng(7), 40, lat_c, lon_c, span)
    fig = lg.evaluate(terrain, legs)
    dtm_fig = lg.evaluate(terrain, replace(legs, ground_grid_m=None))
    checked = differs = 0
    for i in range(len(legs)):
        if not np.isfinite(fig.clearance_m[i]):
            continue
        alt, top = _dense(terrain, legs, i)
        clear = alt - top
        # sound: never above what the held ground gives anywhere, less the vehicle's own deviation from the leg
        # (lg.TRACKING_M, which the proof takes off every leg); tight: within the sampling step's reach
        T = lg.TRACKING_M
        assert fig.clearance_m[i] <= clear.min() - T + 1e-6
        assert fig.clearance_m[i] >= clear.min() - T - 0.1
        assert fig.max_alt_m[i] >= alt.max() + T - 1e-6
        assert fig.max_alt_m[i] <= alt.max() + T + 0.1
        checked += 1
        differs += abs(fig.clearance_m[i] - dtm_fig.clearance_m[i]) > 0.5
    assert checked >= 30
    assert differs >= 5, "the held ground must matter: the DTM proof is a different figure"


def test_legs_crossing_degree_lines_are_cut_there():
    terrain = open_terrain(DEFAULT_DTM, center_latlon=(36.0, 51.0))
    legs = lg.Legs(np.array([35.998, 36.0005]), np.array([50.9995, 50.998]), np.array([50.0, 50.0]),
                   np.array([36.002, 35.9985]), np.array([51.0015, 51.003]), np.array([80.0, 80.0]),
                   np.ones(2, bool), 100.0)
    leg, t = lg._grid_cuts(legs, np.arange(2), 100.0)
    for i, (lat_line, lon_line) in enumerate(((36.0, 51.0), (36.0, 51.0))):
        ti = t[leg == i]
        lat, lon = legs.at(np.full(ti.size, i), ti)
        assert np.isclose(lat, lat_line, atol=1e-12).any() and np.isclose(lon, lon_line, atol=1e-12).any()
        # every other cut lies on a line of the grid of its own degree corner
        _, _, _, _, fx, fy = ap.locate(lat, lon)
        on = np.minimum(np.minimum(fx, 1 - fx), np.minimum(fy, 1 - fy)) * 100.0 < 1e-6
        assert (on | np.isclose(lat, lat_line, atol=1e-12) | np.isclose(lon, lon_line, atol=1e-12)).all()


def test_the_flight_model_decodes_ardupilot_terrain_altitudes_over_its_grid():
    from nica_mission.flight.model import fly, ground_grid_m
    from nica_mission.mission import Waypoint, items_from_waypoints

    assert ground_grid_m("ardupilot") == 100.0 and ground_grid_m("px4") is None
    assert ground_grid_m("generic") is None
    terrain = open_terrain(DAMAVAND)

    lat, lon = 35.916, 52.115
    wps = [Waypoint(lat, lon, 0.0, 80.0), Waypoint(lat + 0.004, lon + 0.004, 0.0, 90.0)]
    g = float(terrain.height_at_latlon(lat, lon))
    mission = items_from_waypoints(wps, frame="terrain", autopilot="ardupilot", vehicle_type="multirotor",
                                   home=(lat, lon, g), landing=(lat + 0.004, lon + 0.004, g),
                                   cruise_speed_mps=10.0, climb_rate_mps=2.0, descent_rate_mps=1.5, name="t")
    flown = fly(mission, terrain)
    assert flown.ground_grid_m == 100.0
    pts = [p for path in flown.paths for p in path if p.follows_terrain]
    assert pts
    for p in pts:
        assert p.alt_amsl_m == pytest.approx(float(ap.grid_height_m(terrain, p.lat_deg, p.lon_deg)) + p.alt_agl_m)
    legs, _ = flown.legs()
    assert legs.ground_grid_m == 100.0


def test_loiter_disc_bounds_hold_the_grid_ground():
    terrain = open_terrain(DEFAULT_DTM, center_latlon=(36.0, 51.0))
    rng = np.random.default_rng(3)
    for lat_c, lon_c, radius in ((36.0003, 51.0004, 150.0), (35.95, 51.2, 80.0), (36.05, 50.99, 400.0)):
        low, high = ap.grid_range_m(terrain, lat_c, lon_c, radius)
        r = radius * np.sqrt(rng.uniform(0, 1, 20000))
        a = rng.uniform(0, 2 * np.pi, 20000)
        lat = lat_c + r * np.cos(a) / 111_000.0
        lon = lon_c + r * np.sin(a) / (111_000.0 * np.cos(np.radians(lat_c)))
        g = ap.grid_height_m(terrain, lat, lon)
        assert low <= g.min() + 1e-9 and high >= g.max() - 1e-9
        assert high - low <= (g.max() - g.min()) + 200.0   # a bound, not the whole DTM


def test_the_server_sends_what_the_flight_model_reads():
    from nica_mission.link.terrain_server import _block_points_e7, block_heights

    terrain = open_terrain(DEFAULT_DTM)
    corner = ap.offset(35 * 1e7, 51 * 1e7, 24 * 100.0 * 40, 28 * 100.0 * 15)
    lat_e7, lon_e7 = int(round(float(corner[0]))), int(round(float(corner[1])))
    for bit in (0, 9, 55):
        sent = np.array(block_heights(terrain, lat_e7, lon_e7, 100, bit), float)
        assert np.array_equal(sent, ap.served_heights_m(terrain, *_block_points_e7(lat_e7, lon_e7, 100, bit)))


def test_a_leg_safe_over_the_dtm_but_not_over_the_held_ground_is_refused_by_both_referees(tmp_path):
    """Where AP_Terrain's ground lies below the DTM, a terrain-frame leg proven over the DTM is not safe: the
    gate and the independent referee (tests/independent.py, AP's grid from first principles) both say so."""
    from dataclasses import replace as dc_replace

    from independent import check_plan
    from nica_mission.flight import Limits, validate
    from nica_mission.flight.model import fly
    from nica_mission.formats import write_mission
    from nica_mission.mission import Waypoint, items_from_waypoints

    terrain = open_terrain(DAMAVAND)
    legs = _random_legs(np.random.default_rng(11), 200, 35.916, 52.115, 0.025)
    zero = np.zeros(len(legs))
    legs = lg.Legs(legs.lat0, legs.lon0, zero, legs.lat1, legs.lon1, zero, legs.follow, 100.0)
    held, dtm = lg.evaluate(terrain, legs), lg.evaluate(terrain, replace(legs, ground_grid_m=None))
    ok = np.isfinite(held.clearance_m) & np.isfinite(dtm.clearance_m)
    worse = np.where(ok, held.clearance_m - dtm.clearance_m, np.inf)
    i = int(np.argmin(worse))
    assert worse[i] < -4.0, worse[i]
    agl = 60.0 - float(dtm.clearance_m[i])   # 60 m above the conservative terrain over the DTM, at the least
    a, b = (legs.lat0[i], legs.lon0[i]), (legs.lat1[i], legs.lon1[i])
    g = float(terrain.height_at_latlon(*a))
    wps = [Waypoint(*a, 0.0, agl), Waypoint(*a, 0.0, agl), Waypoint(*b, 0.0, agl)]
    mission = items_from_waypoints(wps, frame="terrain", autopilot="ardupilot", vehicle_type="multirotor",
                                   home=(*a, g), landing=(*b, float(terrain.height_at_latlon(*b))),
                                   cruise_speed_mps=10.0, climb_rate_mps=2.0, descent_rate_mps=1.5, name="gap")
    flown_legs, _ = fly(mission, terrain).legs()
    # (the grid's effect alone: without AC_WPNav's terrain-offset lag, which only lowers the vehicle further)
    over_dtm = lg.evaluate(terrain, dc_replace(flown_legs, ground_grid_m=None, follower=None))
    limit = 59.0
    assert over_dtm.clearance_m[flown_legs.follow].min() >= limit + 0.9   # the terrain legs clear it over the DTM
    rep = validate(mission, terrain, Limits(clearance_m=limit))
    assert [v for v in rep.violations if v.kind == "clearance" and "terrain-following" in v.message], \
        "the gate must fly ArduPilot over its grid"
    path = tmp_path / "gap.plan"
    write_mission(path, mission)
    problems = check_plan(path, DAMAVAND, clearance_m=limit, max_turn_deg=180.0, ceiling_amsl_m=1e4)
    assert any("clearance" in p for p in problems), problems
