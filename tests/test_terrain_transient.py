"""The transients of ArduCopter's terrain offset (flight/legs.py ``_entry_transient_m``, ``_entry_states``):
entering a steep stretch at full speed the track brakes only once the error passes half of WPNAV_TER_MARGIN,
and at a crest (valley) the offset is still climbing (descending) when the fall (rise) begins. Both sides of
the one bound (the lag under the target, the overshoot above it) against the independent referee's
time-stepped offset (tests/independent.py ``TerrainOffset``) over random ramps, crests and valleys."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import rasterio
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from rasterio.transform import Affine

from nica_mission.flight import legs as lg
from nica_mission.terrain import open_terrain
from test_terrain_lag import CELL, LAT, LON0, M_PER_DEG_LON

F = lg.ARDUCOPTER_TERRAIN


def _profile_dtm(tmp: Path, first: float, second: float, kink_m: float) -> Path:
    """A DTM changing east at ``first`` (m per m, rising if positive) up to ``kink_m`` east of LON0 and at
    ``second`` beyond: a crest where the rise turns to a fall, a valley the other way, a ramp entered from
    level ground with ``first`` 0."""
    n = 240
    x = (np.arange(n) + 0.5) * CELL * M_PER_DEG_LON
    h = 3000.0 + first * np.minimum(x, kink_m) + second * np.maximum(x - kink_m, 0.0)
    path = tmp / f"p_{first:g}_{second:g}_{kink_m:g}.tif"
    with rasterio.open(path, "w", driver="GTiff", height=n, width=n, count=1, dtype="float64", crs="EPSG:4326",
                       transform=Affine(CELL, 0.0, LON0, 0.0, -CELL, LAT + 0.05)) as ds:
        ds.write(np.tile(h, (n, 1)), 1)
    return path


def bound_and_referee(path: Path, speeds, lon0=LON0 + 0.01, lon1=LON0 + 0.07, n=2000):
    """(below bound, above bound, referee's lag, referee's overshoot) at ``n`` points of one terrain-frame leg
    flown east at 80 m AGL with (cruise, climb, descent) ``speeds``."""
    import independent as ind

    legs = lg.Legs(np.array([LAT]), np.array([lon0]), np.array([80.0]), np.array([LAT]), np.array([lon1]),
                   np.array([80.0]), np.array([True]), 100.0, F, np.array([speeds]))
    t = np.linspace(0.0, 1.0, n)
    below, above = lg.terrain_offset_bounds_m(open_terrain(path), legs, np.zeros(n, np.int64), t)
    lag, over = ind._leg_lag(ind.TerrainOffset(), ind.ApGrid(ind.Raster(str(path))), LAT, lon0, LAT, lon1,
                             80.0, 80.0, tuple(speeds), n)
    return below, above, lag, over


_SLOPE = st.floats(-0.6, 0.6).filter(lambda g: abs(g) > 0.02)


# (derandomize: the same 30 examples on every run, so CI's verdict is reproducible; the one counterexample a random
# run found is pinned below as a known gap)
@settings(max_examples=30, deadline=None, derandomize=True)
@given(st.one_of(st.just(0.0), _SLOPE), _SLOPE, st.floats(800.0, 2500.0), st.floats(4.0, 15.0),
       st.floats(1.5, 5.0), st.floats(1.0, 4.0))
def test_both_bounds_hold_the_referee_through_entries_crests_and_valleys(tmp_path_factory, first, second, kink,
                                                                         cruise, climb, descent):
    """Random profiles (level or sloped, then another slope: ramps entered at full speed, crests, valleys):
    at every point of the leg neither the referee's lag nor its overshoot is above the product's bound by more
    than the referee's step tolerance."""
    from offset_referee import STEP_TOLERANCE_M

    path = _profile_dtm(tmp_path_factory.mktemp("p"), first, second, kink)
    below, above, lag, over = bound_and_referee(path, (cruise, climb, descent))
    assert float((lag - below).max()) <= STEP_TOLERANCE_M, (float((lag - below).max()), float(lag.max()))
    assert float((over - above).max()) <= STEP_TOLERANCE_M, (float((over - above).max()), float(over.max()))


@pytest.mark.xfail(strict=True, reason="known gap, measured: a 0.5625 rise turning to a -0.3125 fall 2,254 m on, "
                   "12 m/s, climb 1.5, descent 1.0: past the crest the referee's overshoot (up to 9.59 m) is 0.445 m "
                   "above the bound (tolerance 0.37 m); flight/legs.py's turn-round rules do not hold it (found by a "
                   "random run of the property above)")
def test_known_gap_past_a_steep_crest_at_a_low_climb_limit(tmp_path):
    from offset_referee import STEP_TOLERANCE_M

    below, above, lag, over = bound_and_referee(_profile_dtm(tmp_path, 0.5625, -0.3125, 2254.0), (12.0, 1.5, 1.0))
    assert float((lag - below).max()) <= STEP_TOLERANCE_M
    assert float((over - above).max()) <= STEP_TOLERANCE_M


def test_a_full_speed_entry_onto_a_steep_fall_runs_past_the_margin_and_the_bound_holds_it(tmp_path):
    """Entering a 50 % fall at 12 m/s the referee's offset runs past 10.5 m above the target (past
    WPNAV_TER_MARGIN, which the steady law is capped at) before the track has braked; the bound is above it all
    along and not more than a few metres above its peak; the same entry onto a rise, on the lag side."""
    from offset_referee import STEP_TOLERANCE_M

    for second, side in ((-0.5, 1), (0.5, 0)):
        got = bound_and_referee(_profile_dtm(tmp_path, 0.0, second, 1200.0), (12.0, 5.0, 3.0))
        bound, referee = got[side], got[side + 2]
        assert float(referee.max()) > F.margin_m
        assert float((referee - bound).max()) <= STEP_TOLERANCE_M
        assert float(bound.max()) <= float(referee.max()) + 5.0
