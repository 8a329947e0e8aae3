"""The flight model's time of ArduCopter's terrain following (flight/legs.py TerrainFollower) and the ground it
follows (ap_terrain.py: AP_Terrain's grid as the terrain server fills it). The flights that measured the law
are in tests/test_sitl.py and benchmarks/rehearse.py."""

from __future__ import annotations

import numpy as np
import pytest

from conftest import DEFAULT_DTM
from nica_mission.ap_terrain import grid_height_m
from nica_mission.flight import legs as lg
from nica_mission.link.terrain_server import block_heights, block_points


@pytest.fixture(scope="module")
def terrain():
    from nica_mission.terrain import open_terrain

    return open_terrain(DEFAULT_DTM)


def test_the_grid_holds_what_the_terrain_server_sends(terrain):
    """At its grid points the vehicle's ground is the height served there; between them, bilinear."""
    # a sub-block on ArduPilot's lattice: the block corner 24 x 28 steps of 100 m from the degree corner
    from nica_mission.ap_terrain import offset

    corner = offset(35 * 1e7, 51 * 1e7, 24 * 100.0 * 40, 28 * 100.0 * 15)
    lat_e7, lon_e7 = int(round(float(corner[0]))), int(round(float(corner[1])))
    lat, lon = block_points(lat_e7, lon_e7, 100, 9)
    sent = np.array(block_heights(terrain, lat_e7, lon_e7, 100, 9), float)
    assert grid_height_m(terrain, lat, lon) == pytest.approx(sent, abs=0.05)
    # halfway between two neighbouring points (east): their mean
    mid = grid_height_m(terrain, lat[0], 0.5 * (lon[0] + lon[1]))
    assert float(mid) == pytest.approx(0.5 * (sent[0] + sent[1]), abs=0.05)


def test_follower_speed_is_the_steady_state_of_ac_wpnav_terrain_offset():
    f = lg.TerrainFollower()
    a, m = f.accel_z_mps2, f.margin_m
    slope = np.array([0.0, 0.1, np.sqrt(0.5 * a * m) / 12.0, 0.3, -0.3, 1.0, -1.0, 5.0])
    v = f.speeds_mps(np.full(slope.size, 12.0), slope, 5.0, 3.0)
    assert v[0] == 12.0 and v[1] == 12.0 and v[2] == pytest.approx(12.0)   # lag within half the margin
    rate = v * np.abs(slope)
    lag = rate ** 2 / a
    slowed = slope != 0
    slowed &= np.abs(slope) * 12.0 > np.sqrt(0.5 * a * m) + 1e-9
    # where slowed, the track speed is the scaled one: v = 12 * (2 - 2 lag / margin), or the rate limit
    scaled = 12.0 * np.clip(2.0 - 2.0 * lag / m, 0.01, 1.0)
    limit = np.where(slope > 0, 5.0, 3.0)
    assert np.all(np.isclose(v[slowed], scaled[slowed]) | np.isclose(rate[slowed], limit[slowed]))
    assert np.all(rate <= np.sqrt(a * m) + 1e-9) and np.all(rate <= limit + 1e-9)
    assert v[3] == pytest.approx(8.48, abs=0.01)   # 12 m/s over a 30 % slope: r = 2.54 m/s, lag 6.5 m
    # a descent rate below what the lag allows governs instead
    v_slow = f.speeds_mps(np.array([12.0]), np.array([-0.3]), 5.0, 1.5)
    assert float(v_slow[0]) == pytest.approx(1.5 / 0.3)


def test_terrain_legs_of_an_arducopter_take_the_follower_time(terrain):
    """A leg across the Alborz flown at 12 m/s and 5 / 3 m/s: the follower's law is slower than the rate law
    over the same profile (ArduCopter cannot follow the terrain at 5 m/s), a level AMSL leg is unchanged."""
    legs = lg.Legs(np.array([35.85, 35.85]), np.array([51.35, 51.35]), np.array([300.0, 4500.0]),
                   np.array([35.95, 35.95]), np.array([51.45, 51.45]), np.array([300.0, 4500.0]),
                   np.array([True, False]))
    rate_law = lg.flight_times_s(terrain, legs, 12.0, 5.0, 3.0)
    follower = lg.flight_times_s(terrain, legs, 12.0, 5.0, 3.0, follower=lg.ARDUCOPTER_TERRAIN)
    length = lg.horizontal_lengths_m(terrain, legs)
    assert follower[1] == rate_law[1] == pytest.approx(length[1] / 12.0)
    assert follower[0] > rate_law[0] >= length[0] / 12.0
    # the follower's time is the integral of the profile's stretches over the ground the vehicle holds
    s = lg.sample(terrain, legs.take([0]), step_cells=lg.ARDUCOPTER_TERRAIN.step_m / terrain.cell_size_m)
    ground = grid_height_m(terrain, s.lat_deg, s.lon_deg)
    dx = np.diff(s.dist_m)
    v = lg.ARDUCOPTER_TERRAIN.speeds_mps(np.full(dx.size, 12.0), np.diff(ground) / dx, 5.0, 3.0)
    assert follower[0] == pytest.approx(float(np.sum(dx / v)), rel=1e-9)


def test_the_summary_times_terrain_frame_missions_as_arducopter_flies_them(default_mission):
    """Same route: the terrain frame takes longer than the rate law says (issue 10: 4,649 s flown on
    ArduCopter 4.7 SITL, 3,962 s by the rate law); a PX4 (AMSL) reading of it is not changed."""
    from dataclasses import replace

    from nica_mission.flight.checks import flight_time_s
    from nica_mission.flight.model import fly
    from nica_mission.terrain import open_terrain

    terrain = open_terrain(DEFAULT_DTM)
    flown = fly(default_mission, terrain)
    t_copter = flight_time_s(flown, terrain)
    t_other = flight_time_s(replace(flown, autopilot="generic"), terrain)
    assert t_copter > 1.05 * t_other
