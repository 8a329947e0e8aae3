"""The clearance proof of ArduCopter's terrain-frame legs holds the vehicle below ground + AGL by the lag of
AC_WPNav's shaped terrain offset (flight/legs.py ``terrain_lag_m``): on synthetic ramps, where that lag is
known in closed form, through the gate and the independent referee (tests/independent.py, which simulates the
offset from the ArduPilot sources), and in the conversion. The SITL flight that measured it is
benchmarks/terrain_lag.py's."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest
import rasterio
from hypothesis import given, settings
from hypothesis import strategies as st
from rasterio.transform import Affine
from scipy.special import wrightomega

from nica_mission.flight import legs as lg
from nica_mission.terrain import open_terrain

LAT, LON0, CELL = 45.95, 10.0, 1.0 / 1200.0
M_PER_DEG_LON = 111_320.0 * math.cos(math.radians(LAT))
SPEEDS = (12.0, 5.0, 3.0)   # speed, climb, descent
F = lg.ARDUCOPTER_TERRAIN


def _ramp(tmp_path, slope, crest_m=8000.0):
    """A DTM rising east at ``slope`` (m per m) from 1000 m up to ``crest_m`` east of LON0, flat beyond."""
    n = 240
    x = (np.arange(n) + 0.5) * CELL * M_PER_DEG_LON
    h = np.tile(1000.0 + slope * np.minimum(x, crest_m), (n, 1))
    path = tmp_path / f"ramp_{slope:g}.tif"
    with rasterio.open(path, "w", driver="GTiff", height=n, width=n, count=1, dtype="float64", crs="EPSG:4326",
                       transform=Affine(CELL, 0.0, LON0, 0.0, -CELL, LAT + 0.05)) as ds:
        ds.write(h, 1)
    return path


def _leg(lon0, lon1, agl=80.0):
    return lg.Legs(np.array([LAT]), np.array([lon0]), np.array([agl]), np.array([LAT]), np.array([lon1]),
                   np.array([agl]), np.array([True]), 100.0, F, np.array([SPEEDS]))


def _closed_form_lag(slope, track=12.0):
    """inv_sqrt_controller of the terrain rate at the steady speed (TerrainFollower.speeds_mps' quadratic
    where the scaler slows the track), plus the vehicle's own tracking allowance."""
    a, m, j = F.accel_z_mps2, F.margin_m, F.jerk_z_mps3
    v = track
    if (track * slope) ** 2 / a > 0.5 * m:
        k = 2.0 * track * slope ** 2 / (a * m)
        v = (math.sqrt(1.0 + 8.0 * k * track) - 1.0) / (2.0 * k)
    return (v * slope) ** 2 / a + a ** 3 / j ** 2 + F.tracking_m


@pytest.mark.parametrize("slope", [0.1, 0.3])
def test_on_a_ramp_the_proof_subtracts_the_closed_form_lag(tmp_path, slope):
    """0.1: 1.2 m/s of terrain rate at full speed, lag r^2/a + a^3/j^2 = 1.48 m; 0.3: the scaler slows the
    track to 8.48 m/s, lag 6.51 m. Exactly that comes off the clearance (the piece's minimum is exact)."""
    terrain = open_terrain(_ramp(tmp_path, slope))
    legs = _leg(LON0 + 0.02, LON0 + 0.09)   # all on the ramp
    held, target = lg.evaluate(terrain, legs), lg.evaluate(terrain, replace(legs, follower=None))
    want = _closed_form_lag(slope)
    # the profile the figures draw: the grid's heights are served rounded to the metre, so the held slope
    # departs from the ramp's by up to 1 m per 100 m cell; most stretches hold it
    s = lg.sample(terrain, legs, step_cells=1.0)
    inner = (s.t > 0.1) & (s.t < 0.9)
    assert float(np.median(s.lag_m[inner])) == pytest.approx(want, rel=0.02)
    assert np.allclose(s.alt_m, s.followed_m + 80.0 - s.lag_m)
    assert float(held.lag_m[0]) == pytest.approx(float(s.lag_m.max()), rel=1e-9)
    # past the entry (the leg starts on the ramp with the offset at rest and the track at full speed: a
    # transient, flight/legs.py _entry_transient_m, bounded against the referee in test_terrain_transient.py)
    assert float(s.lag_m[inner].max()) <= min(1.2 * want, F.margin_m)
    # without the follower nothing is subtracted; with it, exactly the lag of the piece holding the minimum
    assert target.lag_m[0] == 0.0
    t = float(held.t_clearance[0])
    lag_there = float(lg.terrain_lag_m(terrain, legs, [0], [t])[0])
    assert lag_there > 0.8 * want
    # (the target's figure carries the vehicle's own deviation, lg.TRACKING_M, as every leg's does; the held
    # leg's lag bound carries the same allowance, so against the target's geometry the lag comes off)
    nominal = float(target.clearance_m[0]) + lg.TRACKING_M
    assert nominal - float(held.clearance_m[0]) <= float(held.lag_m[0]) + 1e-9
    # (the entry's transient lag is larger than the steady one, and the target's clearance not the same there)
    assert nominal - float(held.clearance_m[0]) >= min(lag_there, want) - 1e-6 - 0.02 * want


def test_falling_terrain_is_not_credited_and_other_autopilots_are_unchanged(tmp_path):
    terrain = open_terrain(_ramp(tmp_path, 0.3))
    down = _leg(LON0 + 0.09, LON0 + 0.02)   # the same ramp flown downhill: the vehicle is above its target
    assert lg.evaluate(terrain, down).lag_m[0] == 0.0
    same = lg.evaluate(terrain, replace(down, follower=None)).clearance_m[0]
    assert lg.evaluate(terrain, down).clearance_m[0] == same
    up = _leg(LON0 + 0.02, LON0 + 0.09)
    px4 = replace(up, ground_grid_m=None, follower=None)     # the DTM, no lag
    straight = replace(up, follow=np.array([False]), z0=np.array([3000.0]), z1=np.array([3000.0]))
    assert lg.evaluate(terrain, px4).lag_m[0] == 0.0 and lg.evaluate(terrain, straight).lag_m[0] == 0.0


def test_the_lag_outlives_the_crest_and_relaxes_as_the_square_root_law_closes_it(tmp_path):
    """Past the crest the terrain stops rising, the lag does not: the offset closes it at the sqrt law's
    rate (u = sqrt(a (e - linear/2)) falls at a / 2 per second), here within about 5 s (60 m at 12 m/s)."""
    terrain = open_terrain(_ramp(tmp_path, 0.3, crest_m=6000.0))
    lon_crest = LON0 + 6000.0 / M_PER_DEG_LON
    legs = _leg(lon_crest - 0.02, lon_crest + 0.02)
    s = lg.sample(terrain, legs, step_cells=0.1)
    crest = float(np.interp(lon_crest, s.lon_deg, s.dist_m))
    past = s.dist_m - crest
    at = lambda d: float(s.lag_m[np.argmin(np.abs(past - d))])   # noqa: E731
    assert at(-300) == pytest.approx(_closed_form_lag(0.3), rel=0.02)
    # past the crest (the held grid flattens 50 m later: its 100 m cells round the kink) it is still carried,
    # shrinking, and then gone (the tracking allowance with it)
    assert at(60) > 2.0 and at(60) > at(80) > at(100) > 0.0
    assert at(200) == 0.0 and at(300) == 0.0
    # a lag of 6.3 m closes, by the sqrt law from rest of the terrain, in 2 (sqrt(a e) - u_lin) / a + the tail
    e0 = 6.3
    assert F.relaxed_m(e0, 0.0, 2.0 * math.sqrt(e0), 5.0) < 0.1
    assert F.relaxed_m(e0, 0.0, 1.0, 5.0) == pytest.approx((math.sqrt(e0 - 0.04) - 0.5) ** 2 + 0.04, abs=1e-6)
    # onto a gentler rise it relaxes towards that rise's lag, never below it
    assert F.relaxed_m(e0, 1.0, 60.0, 5.0) >= 1.0 + 0.04 - 1e-9


_Z = st.one_of(st.floats(-1e3, 1e3), st.floats(-1e8, 1e8), st.floats(-1e-6, 1e-6))


@settings(max_examples=2000, deadline=None)
@given(_Z)
def test_the_closed_form_omega_is_an_upper_bound_of_wrights_omega(z):
    """The proof's stand-in for scipy.special.wrightomega (not imported by validate) is never below it (to
    float rounding) and, tightened twice, within 1.4e-3 of it (plus 1e-12 absolute near omega = 0)."""
    exact = float(np.real(wrightomega(z)))
    bound = float(lg.wright_omega_bound(z))
    assert bound >= exact * (1.0 - 1e-12)
    assert bound <= exact * (1.0 + 1.4e-3) + 1e-12


@settings(max_examples=2000, deadline=None)
@given(st.floats(0.0, 12.0), st.floats(0.0, 12.0), st.floats(-4.0, 4.0), st.floats(0.0, 120.0),
       st.floats(0.1, 6.0))
def test_the_relaxation_bounds_the_exact_one_which_grows_with_the_lag_it_starts_from(e0, e1, rate, t, climb):
    """TerrainFollower.relaxed_m with the closed-form omega is never below the exact relaxation (Wright's omega
    from scipy.special) and within 0.05 m of it; the exact relaxation grows with the lag it starts from, which
    is what lets terrain_lag_m chain the bounds stretch after stretch and stay a bound."""
    exact = float(F.relaxed_m(e0, rate, t, climb, omega=wrightomega))
    bound = float(F.relaxed_m(e0, rate, t, climb))
    assert exact - 1e-9 <= bound <= exact + 0.05
    lo, hi = sorted((e0, e1))
    assert float(F.relaxed_m(lo, rate, t, climb, omega=wrightomega)) <= \
        float(F.relaxed_m(hi, rate, t, climb, omega=wrightomega)) + 1e-9


@pytest.mark.parametrize("slope", [0.1, 0.3])
def test_the_referees_offset_lags_a_steady_rise_by_the_square_root_law(slope):
    """The referee's time-stepped offset (independent.TerrainOffset, its own constants) settles on a constant
    rise at the lag of AC_PosControl's square-root law, inv_sqrt_controller of the rate at the speed the
    scaler leaves (0.3: slowed), plus at most the terrain's rise over one step (it reads the lag after the
    step): 1.48 m at 1.2 m/s; 6.48 m at 2.54 m/s, the track slowed to 8.46 m/s."""
    from independent import TerrainOffset

    off = TerrainOffset()
    a, m, j, track = off.ACCEL_Z, off.MARGIN, off.JERK_Z, 12.0
    dist = np.linspace(0.0, 4000.0, 2001)
    lag = off.lags(dist, 1000.0 + slope * dist, track, track, 5.0, 3.0)
    v = track
    if (track * slope) ** 2 / a > 0.5 * m:   # v = track (2 - 2 e / m), e = (v slope)^2 / a + a^3 / j^2
        k = 2.0 * track * slope ** 2 / (a * m)
        v = (math.sqrt(1.0 + 8.0 * k * (track - a ** 3 / j ** 2 * track / m)) - 1.0) / (2.0 * k)
    want = (v * slope) ** 2 / a + a ** 3 / j ** 2
    steady = lag[dist > 2000.0]
    assert steady.max() - steady.min() < 1e-6
    assert want - 0.01 <= float(np.median(steady)) <= want + v * slope * off.dt + 0.01


def test_a_mission_safe_only_without_the_lag_is_refused_by_the_gate_and_the_referee(tmp_path):
    """A terrain-frame ArduCopter mission up the 30 % ramp whose ground + AGL clears S_d by 3 m is 3.5 m short
    where it flies, below its target by the lag: the gate and the independent referee both refuse it; were
    the lag not subtracted, the gate would pass it."""
    from independent import check_plan
    from nica_mission.flight import Limits, validate
    from nica_mission.flight.model import fly
    from nica_mission.formats import write_mission
    from nica_mission.mission import Waypoint, items_from_waypoints

    dtm = _ramp(tmp_path, 0.3)
    terrain = open_terrain(dtm)
    a, b = (LAT, LON0 + 0.02), (LAT, LON0 + 0.09)
    probe = lg.evaluate(terrain, replace(_leg(a[1], b[1], 0.0), follower=None))
    limit = 60.0
    agl = limit + 3.0 - float(probe.clearance_m[0])
    wps = [Waypoint(*a, 0.0, agl), Waypoint(*a, 0.0, agl), Waypoint(*b, 0.0, agl)]
    mission = items_from_waypoints(wps, frame="terrain", autopilot="ardupilot", vehicle_type="multirotor",
                                   home=(*a, float(terrain.height_at_latlon(*a))),
                                   landing=(*b, float(terrain.height_at_latlon(*b))), cruise_speed_mps=SPEEDS[0],
                                   climb_rate_mps=SPEEDS[1], descent_rate_mps=SPEEDS[2], name="ramp")
    legs, _ = fly(mission, terrain).legs()
    assert legs.follower is F and legs.speeds_mps[legs.follow][0].tolist() == list(SPEEDS)
    unlagged = lg.evaluate(terrain, replace(legs, follower=None))
    assert unlagged.clearance_m[legs.follow].min() >= limit + 2.9
    rep = validate(mission, terrain, Limits(clearance_m=limit))
    short = [v for v in rep.violations if v.kind == "clearance" and "terrain-following" in v.message]
    # short by the lag bound: the steady lag, or more where the leg is entered (the offset at rest, the track
    # at full speed: flight/legs.py _entry_transient_m)
    # (validate takes the leg on its own, entered at full speed: the gate's path drops the repeated waypoint)
    k = int(np.flatnonzero(legs.follow)[-1])
    lag = float(lg.evaluate(terrain, legs.take([k])).lag_m[0])
    assert lag >= _closed_form_lag(0.3) - 0.15
    assert short and limit + 3.0 - lag - 0.15 <= rep.min_clearance_m <= limit + 3.0 - _closed_form_lag(0.3) + 0.15
    path = tmp_path / "ramp.plan"
    write_mission(path, mission)
    problems = check_plan(path, dtm, clearance_m=limit, max_turn_deg=180.0, ceiling_amsl_m=1e4)
    assert any("clearance" in p for p in problems), problems
    # the referee's simulated lag is within the proof's bound: with 8 m more AGL both pass
    wps = [replace(w, alt_agl_m=agl + 8.0) for w in wps]
    mission = items_from_waypoints(wps, frame="terrain", autopilot="ardupilot", vehicle_type="multirotor",
                                   home=mission.home, landing=(*b, float(terrain.height_at_latlon(*b))),
                                   cruise_speed_mps=SPEEDS[0], climb_rate_mps=SPEEDS[1],
                                   descent_rate_mps=SPEEDS[2], name="ramp")
    assert validate(mission, terrain, Limits(clearance_m=limit)).ok
    write_mission(path, mission)
    assert check_plan(path, dtm, clearance_m=limit, max_turn_deg=180.0, ceiling_amsl_m=1e4) == []


def test_the_conversion_lifts_where_the_lag_eats_clearance(planned, planned_mission):
    """damavand_band (S_d 30 m, 30-120 m band) planned in the terrain frame for ArduCopter: the lag makes
    legs short that the lag-free proof passed, and the conversion lifts them; the mission is then proven
    (the session's plan and conversion: conftest.planned, planned_mission)."""
    from conftest import MISSIONS
    from nica_mission.flight import Limits, validate

    spec_path = f"{MISSIONS}/damavand_band.toml"
    result = planned(spec_path, frame="terrain", autopilot="ardupilot")
    spec = result.spec
    mission = planned_mission(spec_path, frame="terrain", autopilot="ardupilot")
    assert mission.metadata["lag_lifts"] > 0
    report = validate(mission, result.terrain, Limits.from_spec(spec))
    assert report.ok and report.min_clearance_m >= spec.constraints.clearance_m - 0.01
