"""A short PX4 mission rehearsed on the real PX4 1.15 SITL (SIH) in AUTO.MISSION (nica_mission.rehearse, its
PX4 adapter rehearse/px4.py): uploaded and verified, the simulator checked and configured, flown, landed,
and judged against the plan. The shipped PX4 mission is flown in full by benchmarks/rehearse_px4.py.
Skipped where the SITL is absent."""

from __future__ import annotations

import os

import numpy as np
import pytest

import px4_sitl
from conftest import MISSIONS
from nica_mission.link import LinkOptions, PymavlinkSession
from nica_mission.mission import Waypoint, items_from_waypoints
from nica_mission.trajectory import segment_times_s

pytestmark = pytest.mark.skipif(px4_sitl.px4_root() is None, reason=px4_sitl.MISSING)

# PX4's mission-protocol timeouts run on the lockstep clock: at 20x an upload on the loaded 2-core machine was
# dropped ("Operation timeout"); 5x leaves our answers a second of wall time.
SPEEDUP = 5.0


@pytest.fixture(scope="module")
def short_px4_mission(planned, planned_mission):
    """The first 30 % of the shipped PX4 mission's first leg (a piece of a proven leg), landing below its end.

    Returns (mission, spec, terrain, planned_s, landing ground height).
    """
    result = planned(os.path.join(MISSIONS, "white_mountains.toml"))
    spec = result.spec
    full = planned_mission(os.path.join(MISSIONS, "white_mountains.toml"))
    a, b = full.metadata["waypoints"][:2]
    f = 0.3
    lat, lon = a.lat_deg + f * (b.lat_deg - a.lat_deg), a.lon_deg + f * (b.lon_deg - a.lon_deg)
    alt = a.alt_amsl_m + f * (b.alt_amsl_m - a.alt_amsl_m)
    ground = float(result.terrain.height_at_latlon(lat, lon))
    v = spec.vehicle
    mission = items_from_waypoints([a, Waypoint(lat, lon, alt, alt - ground)], frame="amsl", autopilot="px4",
                                   vehicle_type=v.type, home=full.home, landing=(lat, lon, ground),
                                   cruise_speed_mps=v.cruise_speed_mps, climb_rate_mps=v.climb_rate_mps,
                                   descent_rate_mps=v.descent_rate_mps)
    x, y = result.terrain.local_from_latlon(np.array([a.lat_deg, lat]), np.array([a.lon_deg, lon]))
    leg = segment_times_s(np.column_stack([x, y, [a.alt_amsl_m, alt]]), v.cruise_speed_mps, v.climb_rate_mps,
                          v.descent_rate_mps).sum()
    # the landing's last 5 m (MPC_LAND_ALT2) at MPC_LAND_SPEED 0.7 m/s, the rest at the descent rate
    planned = a.alt_agl_m / v.climb_rate_mps + float(leg) + (alt - ground - 5.0) / v.descent_rate_mps + 5.0 / 0.7
    return mission, spec, result.terrain, planned, ground


def test_short_px4_mission_flies_clear_and_on_time(short_px4_mission):
    from nica_mission.rehearse import rehearse
    from nica_mission.rehearse.planned import Speeds

    mission, spec, terrain, planned_s, landing_ground = short_px4_mission
    v = spec.vehicle
    sitl = px4_sitl.start_px4(mission.home, speedup=SPEEDUP)
    notes = []
    try:
        r = rehearse(sitl.url, mission, terrain, clearance_m=spec.constraints.clearance_m, speedup=SPEEDUP,
                     options=LinkOptions(heartbeat_timeout_s=20.0), notify=notes.append,
                     rates=Speeds(v.cruise_speed_mps, v.climb_rate_mps, v.descent_rate_mps))
    finally:
        sitl.stop()
    assert r.autopilot == "px4" and r.upload.verified and r.terrain is None
    assert r.configured["MPC_Z_V_AUTO_UP"] == v.climb_rate_mps and "SIH_KDV" in r.configured, r.configured
    assert r.planned_time_s == pytest.approx(planned_s, abs=0.5)   # the flight model, the spec's rates
    assert r.completed, notes
    assert len(r.track) > 50 and r.figures.below == 0, r.figures
    assert r.figures.min_clearance_m >= spec.constraints.clearance_m
    # the takeoff climbed at the plan's rate, not PX4's default 3 m/s (median over the ramp up and down)
    assert 0.75 * v.climb_rate_mps < r.figures.climb_median_mps < 1.1 * v.climb_rate_mps, r.figures
    # this landing station lies below SIH's flat ground (the home's height): the flight ends on SIH's ground
    assert landing_ground < mission.home[2] and r.track.alt_amsl_m[-1] == pytest.approx(mission.home[2], abs=3.0)
    # a short flight is dominated by PX4's takeoff and landing; the full mission is benchmarks/rehearse_px4.py
    assert abs(r.time_error) < 0.25, (r.flown_time_s, r.planned_time_s)

