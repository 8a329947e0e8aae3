"""A short PX4 mission flown on the real PX4 1.15 SITL (SIH) in AUTO.MISSION (nica_mission.rehearse_px4):
uploaded and verified, the simulator checked and configured, flown, landed, and judged against the plan.
The shipped PX4 mission is flown in full by benchmarks/rehearse_px4.py. Skipped where the SITL is absent."""

from __future__ import annotations

import os

import numpy as np
import pytest

import px4_sitl
from conftest import MISSIONS
from nica_mission.errors import LinkError
from nica_mission.link import LinkOptions, PymavlinkSession, upload
from nica_mission.mission import MAV_CMD_NAV_LAND, MAV_CMD_NAV_TAKEOFF, Waypoint, items_from_waypoints
from nica_mission.trajectory import segment_times_s

pytestmark = pytest.mark.skipif(px4_sitl.px4_root() is None, reason=px4_sitl.MISSING)

# PX4's mission-protocol timeouts run on the lockstep clock: at 20x an upload on the loaded 2-core machine was
# dropped ("Operation timeout"); 5x leaves our answers a second of wall time.
SPEEDUP = 5.0


@pytest.fixture(scope="module")
def short_px4_mission():
    """The first 30 % of the shipped PX4 mission's first leg (a piece of a proven leg), landing below its end.

    Returns (mission, spec, terrain, planned_s, landing ground height).
    """
    from nica_mission.mission import build_mission
    from nica_mission.planner import plan
    from nica_mission.spec import load_spec

    spec = load_spec(os.path.join(MISSIONS, "white_mountains.toml"))
    result = plan(spec)
    full = build_mission(result)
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
    planned = a.alt_agl_m / v.climb_rate_mps + float(leg) + (alt - ground) / v.descent_rate_mps
    return mission, spec, result.terrain, planned, ground


def test_short_px4_mission_flies_clear_and_on_time(short_px4_mission):
    from nica_mission.rehearse_px4 import Px4Vehicle, check_home, configure, fly, rehearsal, sih_home

    mission, spec, terrain, planned_s, landing_ground = short_px4_mission
    sitl = px4_sitl.start_px4(mission.home, speedup=SPEEDUP)
    try:
        options = LinkOptions(heartbeat_timeout_s=20.0)
        with PymavlinkSession(sitl.url, options) as session:
            rep = upload(sitl.url, mission, options, session=session, clear=True)
            assert rep.verified, rep.differences
            v = Px4Vehicle(session.link, session.vehicle.system, session.vehicle.component)
            home = sih_home(v)
            check_home(home, mission.home)
            with pytest.raises(LinkError, match="simulator's home"):
                check_home(home, (mission.home[0] + 0.001, *mission.home[1:]))
            notes = configure(v, cruise_speed_mps=spec.vehicle.cruise_speed_mps,
                              climb_rate_mps=spec.vehicle.climb_rate_mps,
                              descent_rate_mps=spec.vehicle.descent_rate_mps)
            assert any(n.startswith("MPC_Z_V_AUTO_UP 3 -> 5") for n in notes), notes
            commands = [it.command for it in rep.items]
            takeoff_seq, land_seq = commands.index(MAV_CMD_NAV_TAKEOFF), commands.index(MAV_CMD_NAV_LAND)
            track = fly(v, land_seq=land_seq, timeout_s=150.0)
    finally:
        sitl.stop()
    r = rehearsal(track, terrain, clearance_m=spec.constraints.clearance_m, planned_s=planned_s,
                  takeoff_seq=takeoff_seq, land_seq=land_seq, landing_ground_m=landing_ground)
    assert r.completed, track.notes
    assert r.samples > 50 and r.samples_below == 0, r
    assert r.min_clearance_m >= spec.constraints.clearance_m
    # a short flight is dominated by PX4's takeoff and landing phases; the full mission is within 10 %
    assert abs(r.time_error) < 0.25, r
