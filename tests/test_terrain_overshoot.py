"""Over falling terrain ArduCopter's shaped terrain offset leaves the vehicle above its target (flight/legs.py
``terrain_offset_bounds_m``: the lag law over the mirrored terrain, at the descent rate): the ceiling and the
band's upper edge are proven at the target plus that overshoot. On Damavand's DTM (a leg down its south flank),
on falling ramps against the independent referee's simulation (tests/independent.py ``TerrainOffset``), and on
the shipped specs; other frames and autopilots unchanged."""

from __future__ import annotations

import math
import tempfile
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from conftest import MISSIONS, REPO
from nica_mission.flight import legs as lg
from nica_mission.terrain import open_terrain
from test_terrain_lag import LAT, LON0, _ramp

DAMAVAND = f"{REPO}/dtm/damavand_south_srtm1.tif"
F = lg.ARDUCOPTER_TERRAIN
SPEEDS = (12.0, 4.0, 2.5)                      # damavand_band's speed, climb and descent rate
DOWN = ((35.915, 52.118), (35.895, 52.128))    # 2.4 km down the south flank, 826 m lower (34 %)


def _downhill_mission(terrain, agl_m, end_agl_m=None, a=DOWN[0], b=DOWN[1]):
    from nica_mission.mission import Waypoint, items_from_waypoints

    end = agl_m if end_agl_m is None else end_agl_m
    wps = [Waypoint(*a, 0.0, agl_m), Waypoint(*a, 0.0, agl_m), Waypoint(*b, 0.0, end)]
    return items_from_waypoints(wps, frame="terrain", autopilot="ardupilot", vehicle_type="multirotor",
                                home=(*a, float(terrain.height_at_latlon(*a))),
                                landing=(*b, float(terrain.height_at_latlon(*b))), cruise_speed_mps=SPEEDS[0],
                                climb_rate_mps=SPEEDS[1], descent_rate_mps=SPEEDS[2], name="down")


def test_a_leg_down_damavand_near_the_band_top_passes_at_its_target_and_is_refused_where_it_flies(tmp_path):
    """Flown down Damavand's south flank, the target stays 3 m inside the band's top (what the proof took
    before) but the vehicle flies up to the overshoot above it: validate and the referee both refuse it; and,
    its AGL target rising as the ground falls (the target level in AMSL), under a ceiling 3 m above the
    target's highest. Lowered by the overshoot bound, both pass."""
    from independent import check_plan
    from nica_mission.flight import Limits, validate
    from nica_mission.flight.model import fly
    from nica_mission.formats import write_mission

    terrain = open_terrain(DAMAVAND)
    band, probe = 120.0, 80.0
    legs, _ = fly(_downhill_mission(terrain, probe), terrain).legs()
    k = int(np.flatnonzero(legs.follow)[-1])
    target = lg.evaluate(terrain, replace(legs, follower=None))
    agl = probe + band - 3.0 - float(target.max_agl_m[k])
    mission = _downhill_mission(terrain, agl)
    legs, _ = fly(mission, terrain).legs()
    flown, target = lg.evaluate(terrain, legs), lg.evaluate(terrain, replace(legs, follower=None))
    over = float(flown.overshoot_m[k])
    assert over > 5.0 and float(flown.lag_m[k]) == 0.0    # all downhill: above its target, never below
    assert float(target.max_agl_m[k]) == pytest.approx(band - 3.0, abs=0.01)
    assert float(flown.max_agl_m[k]) > band + 2.0
    limits = Limits(clearance_m=30.0, max_agl_m=band)
    kinds = {v.kind for v in validate(mission, terrain, limits).violations}
    assert kinds == {"max_agl"}, kinds
    path = tmp_path / "down.plan"

    def referee(m, **limit):
        write_mission(path, m)
        return check_plan(path, DAMAVAND, clearance_m=30.0, max_turn_deg=180.0, **limit)

    ref = referee(mission, ceiling_amsl_m=1e4, max_agl_m=band)
    assert ref and all("max AGL" in p for p in ref), ref
    # lowered by the bound (and a little), both pass: the referee's simulated overshoot is within the bound
    lowered = _downhill_mission(terrain, agl - (float(flown.max_agl_m[k]) - band) - 0.05)
    assert validate(lowered, terrain, limits).ok
    assert referee(lowered, ceiling_amsl_m=1e4, max_agl_m=band) == []
    # the ceiling: the AGL target rises by the ground's fall, so the target is level in AMSL
    g = [float(lg.followed_ground_m(terrain, 100.0, *p)) for p in DOWN]
    level = _downhill_mission(terrain, 80.0, 80.0 + g[0] - g[1])
    legs, _ = fly(level, terrain).legs()
    flown, target = lg.evaluate(terrain, legs), lg.evaluate(terrain, replace(legs, follower=None))
    ceiling = float(target.max_alt_m[k]) + 3.0
    assert float(flown.overshoot_m[k]) > 5.0 and float(flown.max_alt_m[k]) > ceiling + 2.0
    kinds = {v.kind for v in validate(level, terrain, Limits(clearance_m=30.0, ceiling_amsl_m=ceiling)).violations}
    assert kinds == {"ceiling"}, kinds
    ref = referee(level, ceiling_amsl_m=ceiling)
    assert ref and all("ceiling" in p for p in ref), ref
    drop = float(flown.max_alt_m[k]) - ceiling + 0.05
    lowered = _downhill_mission(terrain, 80.0 - drop, 80.0 + g[0] - g[1] - drop)
    assert validate(lowered, terrain, Limits(clearance_m=30.0, ceiling_amsl_m=ceiling)).ok
    assert referee(lowered, ceiling_amsl_m=ceiling) == []


def _ramp_down(tmp: Path, slope: float):
    """tests/test_terrain_lag.py's ramp (rising east at ``slope``), flown west: falling all along."""
    path = _ramp(tmp, slope)
    a, b = LON0 + 0.09, LON0 + 0.01
    return path, lg.Legs(np.array([LAT]), np.array([a]), np.array([80.0]), np.array([LAT]), np.array([b]),
                         np.array([80.0]), np.array([True]), 100.0, F, None)


@settings(max_examples=25, deadline=None, derandomize=True)   # (reproducible in CI)
@given(st.floats(0.02, 0.6), st.floats(4.0, 15.0), st.floats(1.0, 4.0))
def test_on_a_falling_ramp_the_bound_is_above_the_referees_overshoot_all_along(slope, cruise, descent):
    """The steady and carried law (flight/legs.py) against the referee's time-stepped offset at ArduCopter's
    defaults, its own code: all along the leg (its entry at full speed, with its transient, too) the bound
    is never below the simulated overshoot (less the referee's step tolerance), and never more than the
    tracking allowance plus 0.3 m above it on the steady part."""
    import independent as ind
    from offset_referee import STEP_TOLERANCE_M

    with tempfile.TemporaryDirectory() as tmp:
        path, legs = _ramp_down(Path(tmp), slope)
        speeds = (cruise, 5.0, descent)
        legs = replace(legs, speeds_mps=np.array([speeds]))
        terrain = open_terrain(path)
        n = 1500
        t = np.linspace(0.0, 1.0, n)
        below, above = lg.terrain_offset_bounds_m(terrain, legs, np.zeros(n, np.int64), t)
        grid = ind.ApGrid(ind.Raster(str(path)))
        _, simulated = ind._leg_lag(ind.TerrainOffset(), grid, float(legs.lat0[0]), float(legs.lon0[0]),
                                    float(legs.lat1[0]), float(legs.lon1[0]), 80.0, 80.0, speeds, n)
    assert not below.any()
    assert np.all(above >= simulated - STEP_TOLERANCE_M), float((simulated - above).max())
    steady = (t > 0.5) & (t < 0.9)
    if cruise * slope < descent - 0.05:
        # (plus the entry's turn-round term: the offset starts at rest; where it closes its entry transient at
        # less than 0.05 m/s -- the limit less the terrain's rate -- the known looseness below applies: at 12 m/s
        # down a 0.082 slope with a 1 m/s descent limit, 0.016 m/s, the bound stays ~4 m above the referee's on
        # the steady part, which Hypothesis found; at 0.05 m/s and more it is within the tracking allowance)
        turn = cruise * slope * 2.0 * F.accel_z_mps2 / F.jerk_z_mps3 + 0.04
        assert float(np.median(above[steady] - simulated[steady])) <= F.tracking_m + 0.3 + turn
    # Where the offset runs at its descent limit the entry's transient bound stays carried: the relaxation
    # closes a lag at the limit less the terrain's rate, 0 there, and does not credit the scaler's slowing of
    # the track, which closes it in flight (a known looseness, not a gap)


def test_the_entry_onto_a_steep_fall_is_bounded_past_the_margin(tmp_path):
    """Entering a 50 % fall at 12 m/s the referee's offset runs past WPNAV_TER_MARGIN (the track decelerates
    at WPNAV_ACCEL only once the error passes half of it; the offset turns at WPNAV_ACCEL_Z), which the steady
    law alone missed by 4-6 m: the transient term (flight/legs.py _entry_transient_m) bounds it all along,
    within the referee's step tolerance, and stays above it after."""
    import independent as ind
    from offset_referee import STEP_TOLERANCE_M

    path, legs = _ramp_down(tmp_path, 0.5)
    legs = replace(legs, speeds_mps=np.array([(12.0, 5.0, 3.0)]))
    terrain = open_terrain(path)
    n = 1500
    t = np.linspace(0.0, 1.0, n)
    _, above = lg.terrain_offset_bounds_m(terrain, legs, np.zeros(n, np.int64), t)
    _, simulated = ind._leg_lag(ind.TerrainOffset(), ind.ApGrid(ind.Raster(str(path))), float(legs.lat0[0]),
                                float(legs.lon0[0]), float(legs.lat1[0]), float(legs.lon1[0]), 80.0, 80.0,
                                (12.0, 5.0, 3.0), n)
    assert float(simulated.max()) > F.margin_m
    gap = simulated - above
    assert float(gap.max()) <= STEP_TOLERANCE_M
    assert float(gap[t > 0.1].max()) < 0.0


_MULTIROTOR = ["damavand", "damavand_band", "north_tehran", "north_tehran_nofly", "white_mountains",
               "white_mountains_inspection"]
@pytest.mark.parametrize("name", _MULTIROTOR)
def test_on_the_shipped_specs_the_overshoot_bound_is_never_below_the_referees(name, planned, planned_mission):
    """Every shipped multirotor spec (each has a ceiling; damavand_band a band) planned in the terrain frame
    for ArduCopter: at every 2 m the referee simulates, the product's overshoot bound within 3 m is not below
    the simulated overshoot less the referee's step tolerance; and the referee passes the plan (its ceiling
    and band judged at its own overshoot)."""
    from independent import check_plan
    from nica_mission.flight import Limits, validate
    from nica_mission.formats import write_mission
    from nica_mission.spec import load_spec
    from offset_referee import STEP_TOLERANCE_M, against_referee

    spec_path = f"{MISSIONS}/{name}.toml"
    result = planned(spec_path, frame="terrain", autopilot="ardupilot")
    spec = load_spec(spec_path)
    mission = planned_mission(spec_path, frame="terrain", autopilot="ardupilot")
    report = validate(mission, result.terrain, Limits.from_spec(spec))
    assert report.ok
    legs, _ = report.flown.legs()
    c = spec.constraints
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "m.plan"
        write_mission(path, mission)
        assert check_plan(path, spec.mission.dtm, clearance_m=c.clearance_m, max_turn_deg=c.max_turn_deg,
                          ceiling_amsl_m=c.ceiling_amsl_m, max_agl_m=c.max_agl_m) == []
    row = against_referee(result.terrain, legs, mission, spec.mission.dtm)
    assert row["referee_samples"] > 1000
    assert row["referee_overshoot_over_bound_max_m"] <= STEP_TOLERANCE_M, row


def test_other_frames_and_autopilots_are_unchanged():
    """AMSL legs of an ArduCopter, terrain-frame legs of PX4 (no follower) and a plane: no overshoot, the
    highest altitude exactly the target's."""
    from nica_mission.flight.model import terrain_follower

    terrain = open_terrain(DAMAVAND)
    (la, oa), (lb, ob) = DOWN
    one = dict(lat0=np.array([la]), lon0=np.array([oa]), lat1=np.array([lb]), lon1=np.array([ob]))
    follow = lg.Legs(**one, z0=np.array([80.0]), z1=np.array([80.0]), follow=np.array([True]), ground_grid_m=100.0,
                     follower=F, speeds_mps=np.array([SPEEDS]))
    amsl = replace(follow, z0=np.array([4200.0]), z1=np.array([4000.0]), follow=np.array([False]))
    px4 = replace(follow, ground_grid_m=None, follower=terrain_follower("px4", "multirotor"))
    plane = replace(follow, follower=terrain_follower("ardupilot", "fixed_wing"))
    assert px4.follower is None and plane.follower is None
    for legs in (amsl, px4, plane):
        fig = lg.evaluate(terrain, legs)
        bare = lg.evaluate(terrain, replace(legs, follower=None))
        assert fig.overshoot_m[0] == 0.0 and fig.lag_m[0] == 0.0
        assert fig.max_alt_m[0] == bare.max_alt_m[0] and fig.max_agl_m[0] == bare.max_agl_m[0]
        s = lg.sample(terrain, legs, step_cells=1.0)
        assert not s.overshoot_m.any()
    # and the follower's own figures carry it
    assert float(lg.evaluate(terrain, follow).overshoot_m[0]) > 5.0
    assert math.isfinite(float(lg.evaluate(terrain, follow).max_agl_alt_m[0]))


def test_a_volume_is_proven_where_arducopter_flies_down_a_slope_not_at_its_target():
    """A no-fly volume over the middle of the leg down Damavand's flank, its floor 3 m above the highest
    target there: at the target the leg passes under it, but the vehicle flies up to the overshoot above its
    target (and the lag below it), so the airspace proof (airspace.leg_breaches, as validate and the
    conversion call it) refuses the leg; without ArduCopter's follower (other autopilots) it still passes."""
    from nica_mission.airspace import Airspace, Zone, leg_breaches
    from nica_mission.flight import Limits, validate
    from nica_mission.flight.model import fly

    terrain = open_terrain(DAMAVAND)
    mission = _downhill_mission(terrain, 100.0)
    legs, _ = fly(mission, terrain).legs()
    k = int(np.flatnonzero(legs.follow)[-1])
    (lat0, lon0), (lat1, lon1) = DOWN
    at = [(lat0 + (lat1 - lat0) * t, lon0 + (lon1 - lon0) * t) for t in (0.4, 0.6)]
    half = 0.002                                          # about 200 m either side of the track
    box = ((at[0][0], at[0][1] - half), (at[0][0], at[0][1] + half), (at[1][0], at[1][1] + half),
           (at[1][0], at[1][1] - half))
    probe = Airspace(exclusions=(Zone("probe", vertices=box, floor_amsl_m=0.0),))     # always inside it
    target_legs = replace(legs, follower=None)
    # the highest target over the footprint, from the proof's own message ("flies LO-HI m AMSL inside ...",
    # rounded to the metre)
    (hit,) = leg_breaches(terrain, target_legs, probe)
    high = float(hit.detail.split()[1].split("-")[1])
    floor = high + 2.0
    zone = Airspace(exclusions=(Zone("valley", vertices=box, floor_amsl_m=floor),))
    assert leg_breaches(terrain, target_legs, zone) == []
    over = float(lg.terrain_offset_bounds_m(terrain, legs, [k], [0.4], [0.6])[1][0])
    assert over > 4.0
    breaches = leg_breaches(terrain, legs, zone)
    assert [b.index for b in breaches] == [k] and "inside the footprint of" in breaches[0].detail
    kinds = {v.kind for v in validate(mission, terrain, Limits(clearance_m=30.0, airspace=zone)).violations}
    assert kinds == {"fence"}, kinds
