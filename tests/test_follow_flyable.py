"""``follow``'s terrain-frame missions as ArduCopter 4.7 takes and flies them: within the items it stores, without
the legs it nearly stops at, and proven by a terrain-offset bound the independent referee's simulation does not
exceed on what follow emits; the batch short-leg merge (mission.merge_short_legs) that serves follow and the
planner's conversion keeps whatever proof it is given passing."""

from __future__ import annotations

import os

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from conftest import REPO
from nica_mission.cli import main
from nica_mission.flight import Limits, validate
from nica_mission.flight import legs as lg
from nica_mission.follow import follow_route
from nica_mission.formats.route import read_route
from nica_mission.mission import MIN_LEG_M, merge_short_legs
from nica_mission.terrain import open_terrain
from nica_mission.wire import TYPICAL_CAPACITY

ROUTES = os.path.join(REPO, "tests", "data", "routes")
DTM = os.path.join(REPO, "dtm")
SPEED, CLIMB, DESCENT = 15.0, 5.0, 3.0

#: The shortest leg follow may leave where the proof holds both of its ends (the merge drops every other one
#: shorter than MIN_LEG_M, 60 m). Measured on ArduCopter 4.7 SITL: legs of 2-9 m nearly stop the vehicle
#: (1.8-3.7 s against 0.3-1.6 s modelled, their neighbours 2.7-3.5 s more; mission.MIN_LEG_M), while follow's
#: mt_washington terrain mission flew its two legs under 60 m, of 26 and 38 m, in 15.5 s against 11.9 s
#: modelled (README, "Make your own route terrain-safe"): the floor lies between, 1.3 s at 15 m/s. Before the
#: merge and the AGL profile, that mission's shortest leg was 8.3 m (743 legs of median 9.8 m).
SHORTEST_LEG_FLOOR_M = 20.0

FLYABLE = [("mt_washington.kml", "white_mountains_nh_srtm3.tif", 100.0),
           ("franconia_to_washington.geojson", "n44w072_srtm3.tif", 100.0)]


def _follow(route_file, dtm, clearance, **kw):
    route = read_route(os.path.join(ROUTES, route_file))
    terrain = open_terrain(os.path.join(DTM, dtm), center_latlon=(float(route.lat_deg[0]), float(route.lon_deg[0])))
    res = follow_route(route, terrain, clearance_m=clearance, frame="terrain", speed_mps=SPEED,
                       climb_rate_mps=CLIMB, descent_rate_mps=DESCENT, **kw)
    report = validate(res.mission, terrain, Limits(clearance_m=clearance, speed_mps=SPEED, climb_rate_mps=CLIMB,
                                                    descent_rate_mps=DESCENT))
    legs, _ = report.flown.legs()
    return res, terrain, report, legs


@pytest.mark.parametrize("route_file,dtm,clearance", FLYABLE, ids=[f[0].split(".")[0] for f in FLYABLE])
def test_terrain_mission_fits_arducopter_and_has_no_leg_it_stops_at(route_file, dtm, clearance):
    """Before: mt_washington 749 items (ArduCopter 4.7 SITL refused them: "Only 650 items are supported"),
    franconia_to_washington 2,568, both of ~9 m legs."""
    res, terrain, report, legs = _follow(route_file, dtm, clearance)
    assert report.ok and res.figures["min_clearance_m"] >= clearance
    assert len(res.mission.items) <= TYPICAL_CAPACITY["ardupilot"][0] == 650
    h = lg.horizontal_lengths_m(terrain, legs)
    flown = h[h > 1.0]   # (the vertical takeoff and landing are no legs along the route)
    assert flown.min() >= SHORTEST_LEG_FLOOR_M, np.sort(flown)[:5]
    assert np.median(flown) >= 2 * MIN_LEG_M


@pytest.mark.parametrize("route_file,dtm,clearance", FLYABLE, ids=[f[0].split(".")[0] for f in FLYABLE])
def test_lag_bound_is_not_below_the_referee_on_follow_missions(route_file, dtm, clearance):
    """The offset referee (tests/offset_referee.py: ArduCopter's terrain offset simulated from its sources at
    0.05 s) against the lag bound the proof subtracted, on follow's own mission: within the referee's step
    tolerance. Before: 1.48 m (mt_washington) and 3.17 m (franconia_to_washington) above the bound, on legs
    of ~9 m the bound's transient rules were never checked on."""
    from offset_referee import STEP_TOLERANCE_M, against_referee

    res, terrain, _, legs = _follow(route_file, dtm, clearance)
    row = against_referee(terrain, legs, res.mission, os.path.join(DTM, dtm))
    assert row["referee_samples"] > 1000 and row["referee_max_lag_m"] > 5.0   # the lag is there to be bounded
    assert row["referee_lag_over_bound_max_m"] <= STEP_TOLERANCE_M, row


def test_a_route_that_cannot_fit_is_refused_in_one_line(tmp_path, capsys):
    out = tmp_path / "x.plan"
    code = main(["follow", os.path.join(ROUTES, "mt_washington.kml"), "--dtm",
                 os.path.join(DTM, "white_mountains_nh_srtm3.tif"), "--clearance", "100", "--frame", "terrain",
                 "--max-items", "12", "-o", str(out)])
    err = capsys.readouterr().err.strip()
    assert code == 2 and not out.exists()
    assert "\n" not in err and "mt_washington.kml: the mission needs" in err and "more than the 12 of --max-items" in err


def test_a_mission_over_the_limit_is_merged_until_it_fits():
    """The limit is met by asking for longer legs (twice the shortest, again), still proven, not by refusing."""
    res, _, report, _ = _follow(*FLYABLE[0], max_items=40)
    assert len(res.mission.items) <= 40 and report.ok


#: 2.2 km of franconia_to_washington across the ridge at 44.187 N (tests/test_follow_routes.py's CUT)
CUT = [(44.1837083, -71.6024017, None), (44.1907917, -71.5796183, None)]


def test_a_terrain_mission_flies_on_arducopter_never_below_the_clearance(arducopter_sitl):
    """follow's terrain-frame mission of a steep ridge crossing, at its defaults, on ArduCopter 4.7 SITL (about
    20 s of wall time at 20x): taken, flown to its landing, and no track segment below S_d over the
    conservative terrain (rehearse's measurement). Measured: 25 items, at least 103.1 m above the terrain
    (S_d 100), 333.5 s flown against 281.2 s planned."""
    from nica_mission.formats.route import make_route
    from nica_mission.rehearse import rehearse

    terrain = open_terrain(os.path.join(DTM, "n44w072_srtm3.tif"))
    res = follow_route(make_route(CUT, alt_ref=None, source="cut"), terrain, clearance_m=100.0, frame="terrain")
    assert res.figures["min_leg_m"] >= SHORTEST_LEG_FLOOR_M
    flight = rehearse(arducopter_sitl(res.mission.home).url, res.mission, terrain, clearance_m=100.0)
    assert flight.completed and flight.upload is not None
    assert flight.figures.below == 0 and flight.figures.min_clearance_m >= 100.0, flight.figures.stretches


#: 45 waypoints of follow's old mt_washington terrain mission (commit 4895793) around 44.2757 N, -71.2906 E:
#: legs of about 12.7 m whose AGL target mirrored the terrain (falling 5-10 m a leg, so each leg's S-curve
#: was slowed to ~4.5 m/s by its descent), then a 114 m one at full speed (lat, lon, AGL m)
OLD_SHORT_LEGS = [
    (44.2748276, -71.2900345, 241.978),
    (44.2748448, -71.289931, 248.783),
    (44.2748621, -71.2898276, 255.635),
    (44.2748793, -71.2897241, 262.554),
    (44.2748966, -71.2896207, 269.361),
    (44.2749138, -71.2895172, 276.018),
    (44.274931, -71.2894138, 282.583),
    (44.2749483, -71.2893103, 289.065),
    (44.2749655, -71.2892069, 295.459),
    (44.2749828, -71.2891034, 301.77),
    (44.275, -71.289, 307.808),
    (44.2751038, -71.289066, 295.492),
    (44.2752075, -71.2891321, 283.32),
    (44.2753113, -71.2891981, 271.483),
    (44.2754151, -71.2892642, 262.339),
    (44.2755189, -71.2893302, 257.921),
    (44.2756226, -71.2893962, 253.836),
    (44.2757264, -71.2894623, 250.076),
    (44.2758302, -71.2895283, 245.731),
    (44.275934, -71.2895943, 240.37),
    (44.2760377, -71.2896604, 235.091),
    (44.2761415, -71.2897264, 229.903),
    (44.2762453, -71.2897925, 224.795),
    (44.2763491, -71.2898585, 219.778),
    (44.2764528, -71.2899245, 214.85),
    (44.2765566, -71.2899906, 210.0),
    (44.2766604, -71.2900566, 205.242),
    (44.2767642, -71.2901226, 195.694),
    (44.2768679, -71.2901887, 186.666),
    (44.2769717, -71.2902547, 178.131),
    (44.2770755, -71.2903208, 175.597),
    (44.2771792, -71.2903868, 167.805),
    (44.277283, -71.2904528, 160.081),
    (44.278217, -71.2910472, 151.02),
    (44.2783208, -71.2911132, 145.184),
    (44.2784245, -71.2911792, 139.364),
    (44.2791509, -71.2916415, 123.379),
    (44.2805, -71.2925, 141.837),
    (44.2812264, -71.2929623, 153.507),
    (44.2819528, -71.2934245, 171.592),
    (44.2821604, -71.2935566, 177.173),
    (44.282783, -71.2939528, 195.295),
    (44.2828868, -71.2940189, 198.52),
    (44.2829906, -71.2940849, 202.165),
    (44.2830943, -71.2941509, 206.687)
]


def test_lag_bound_is_not_below_the_referee_on_short_legs_slowed_by_their_agl_change():
    """Into a leg whose S-curve is faster than the one before, the bound scales the track's speed up by their
    ratio, as the referee flies it (flight/legs.py ``_entry_states``). Before, it carried the speed over and
    accelerated it at WPNAV_ACCEL: the referee's lag was 1.47 m above the bound here (1.48 m and 3.17 m on
    the whole old missions of mt_washington and franconia_to_washington), past its 0.37 m step tolerance."""
    from offset_referee import STEP_TOLERANCE_M, against_referee

    from nica_mission.mission import Waypoint, items_from_waypoints

    dtm = os.path.join(DTM, "white_mountains_nh_srtm3.tif")
    terrain = open_terrain(dtm)
    lat, lon, agl = (np.array(c) for c in zip(*OLD_SHORT_LEGS))
    ground = terrain.height_at_latlon(lat, lon)
    wps = [Waypoint(a, o, float(g) + z, z) for a, o, z, g in zip(lat, lon, agl, ground)]
    mission = items_from_waypoints(wps, frame="terrain", autopilot="ardupilot", vehicle_type="multirotor",
                                   home=(lat[0], lon[0], round(float(ground[0]), 3)),
                                   landing=(lat[-1], lon[-1], float(ground[-1])), cruise_speed_mps=SPEED,
                                   climb_rate_mps=CLIMB, descent_rate_mps=DESCENT)
    report = validate(mission, terrain, Limits(clearance_m=100.0, speed_mps=SPEED, climb_rate_mps=CLIMB,
                                               descent_rate_mps=DESCENT))
    legs, _ = report.flown.legs()
    row = against_referee(terrain, legs, mission, dtm)
    assert row["referee_max_lag_m"] > 10.0   # the lag is there to be bounded
    assert row["referee_lag_over_bound_max_m"] <= STEP_TOLERANCE_M, row


# ----- the batch merge, on any proof ------------------------------------------------------------------------
def _chain_proof(needed, carry):
    """A proof over waypoint lists: a leg spanning a needed waypoint's place fails, and so do the ``carry`` legs
    after it (as ArduCopter's terrain offset carries a lag past the leg that caused it)."""
    def failing(k):
        bad = set()
        for j, (a, b) in enumerate(zip(k[:-1], k[1:])):
            if any(a < w < b for w in needed):
                bad.update(range(j, min(j + 1 + carry, len(k) - 1)))
        return sorted(bad)
    return failing


@settings(max_examples=60, deadline=None, derandomize=True)
@given(n=st.integers(5, 80), step=st.floats(1.0, 40.0), seed=st.integers(0, 2**31), carry=st.integers(0, 3))
def test_batch_merge_keeps_the_proof_passing(n, step, seed, carry):
    rng = np.random.default_rng(seed)
    along = np.cumsum(rng.uniform(0.2, 2.0, 4000)) * step / 2.0
    idx = sorted(set(rng.choice(np.arange(1, 3999), n, replace=False).tolist()) | {0, 3999})
    keep = set(rng.choice(idx, max(1, len(idx) // 10)).tolist())
    needed = set(rng.choice(idx[1:-1], max(1, len(idx) // 5)).tolist())
    failing = _chain_proof(needed, carry)
    calls = []
    out = merge_short_legs(idx, along, keep, lambda k: calls.append(1) or failing(k))
    assert failing(out) == []
    assert out[0] == idx[0] and out[-1] == idx[-1] and keep & set(idx) <= set(out) and needed <= set(out)
    assert set(out) <= set(idx)
    # what is left short is short only because dropping either end fails the proof or is not allowed
    for k in range(1, len(out) - 1):
        short = min(along[out[k]] - along[out[k - 1]], along[out[k + 1]] - along[out[k]]) < MIN_LEG_M
        if short and out[k] not in keep:
            assert failing(out[:k] + out[k + 1:]) != []


def test_batch_merge_judges_the_proof_far_fewer_times_than_it_drops_waypoints():
    """One at a time, the merge ran the whole proof per waypoint tried: fine for 40 legs, not for thousands."""
    along = np.arange(0.0, 40000.0, 1.0)
    idx = list(range(0, 40000, 10))          # 4,000 legs of 10 m
    calls = []
    out = merge_short_legs(idx, along, set(), lambda k: calls.append(1) or [])
    assert all(b - a >= MIN_LEG_M for a, b in zip(out[:-1], out[1:]))
    assert len(out) < len(idx) / 5 and len(calls) < 40
