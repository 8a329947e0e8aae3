"""A fixed wing's takeoff and landing as ArduPlane flies them (flight/model.py): the climb-out from the ground at
home towards the next waypoint at the takeoff pitch (capped by the climb rate), and the glide slope from the
last waypoint to the ground at the landing point; both judged against the terrain, the glide's gradient too."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from nica_mission.flight import Limits, validate
from nica_mission.flight.model import PLANE_DEFAULT_TAKEOFF_PITCH_DEG, climb_out_gradient, fly


@pytest.fixture(scope="module")
def default_report(default_mission):
    from conftest import DEFAULT_SPEC
    from nica_mission.planner import load_terrain_for
    from nica_mission.spec import load_spec

    spec = load_spec(DEFAULT_SPEC)
    terrain = load_terrain_for(spec)
    return terrain, validate(default_mission, terrain, Limits.from_spec(spec))


def test_climb_out_gradient_is_the_pitch_capped_by_the_climb_rate():
    assert climb_out_gradient(15.0, 4.0, 22.0) == pytest.approx(4.0 / 22.0)
    assert climb_out_gradient(5.0, 4.0, 22.0) == pytest.approx(math.tan(math.radians(5.0)))
    assert climb_out_gradient(0.0, None, None) == pytest.approx(math.tan(math.radians(PLANE_DEFAULT_TAKEOFF_PITCH_DEG)))


def _fixed_wing(mission):
    return replace(mission, vehicle_type="fixed_wing")


def test_the_climb_out_runs_towards_the_next_waypoint_to_the_takeoff_altitude(default_mission, default_report):
    terrain, _ = default_report
    m = _fixed_wing(default_mission)
    flown = fly(m, terrain, speed_mps=12.0, climb_rate_mps=2.0, descent_rate_mps=2.0)
    ground, top, nxt = flown.paths[0][:3]
    assert ground.role == "ground" and ground.alt_agl_m == 0.0
    assert (ground.lat_deg, ground.lon_deg) == m.home[:2]
    takeoff = next(it for it in m.mission_items if it.command == 22)
    assert top.seq == takeoff.seq and top.role == "takeoff"
    pitch_g = math.tan(math.radians(takeoff.param1)) if takeoff.param1 > 0 else math.tan(math.radians(4.0))
    g = min(pitch_g, 2.0 / 12.0)
    x0, y0 = terrain.local_from_latlon(ground.lat_deg, ground.lon_deg)
    x1, y1 = terrain.local_from_latlon(top.lat_deg, top.lon_deg)
    x2, y2 = terrain.local_from_latlon(nxt.lat_deg, nxt.lon_deg)
    run = math.hypot(x1 - x0, y1 - y0)
    assert run == pytest.approx((top.alt_amsl_m - ground.alt_amsl_m) / g, rel=1e-9)
    # on the line from home to the next waypoint
    cross = (x1 - x0) * (y2 - y0) - (y1 - y0) * (x2 - x0)
    assert abs(cross) / math.hypot(x2 - x0, y2 - y0) < 1e-6
    assert ((x1 - x0) * (x2 - x0) + (y1 - y0) * (y2 - y0)) > 0


def test_the_glide_runs_straight_from_the_last_waypoint_to_the_ground(default_mission, default_report):
    terrain, _ = default_report
    flown = fly(_fixed_wing(default_mission), terrain)
    *_, before, td = flown.paths[-1]
    land = default_mission.items[-1]
    assert land.command == 21 and td.role == "touchdown" and td.seq == land.seq
    assert (td.lat_deg, td.lon_deg) == (land.lat_deg, land.lon_deg) and td.alt_agl_m == 0.0
    assert flown.touchdowns == (td,)
    assert before.role == "waypoint"


def test_a_glide_from_overhead_breaks_the_descent_gradient(default_mission, default_report):
    """The default mission's last waypoint is above the landing point: a fixed wing cannot glide from there."""
    terrain, report = default_report
    fw = validate(_fixed_wing(default_mission), terrain, Limits(**{**report.limits.to_dict(),
                                                                   "vehicle_type": "fixed_wing"}))
    land_seq = default_mission.items[-1].seq
    assert any(v.kind == "descent" and v.leg is not None and v.leg[1] == land_seq for v in fw.violations)


def test_a_climb_out_into_a_ridge_is_a_violation(default_mission, default_report):
    """A 1-degree takeoff pitch towards the Tochal ridge drags the climb-out into the terrain."""
    terrain, report = default_report
    items = tuple(replace(it, param1=1.0) if it.command == 22 else it for it in default_mission.items)
    m = _fixed_wing(replace(default_mission, items=items))
    fw = validate(m, terrain, Limits(**{**report.limits.to_dict(), "vehicle_type": "fixed_wing",
                                        "check_gradients": False}))
    hits = [v for v in fw.violations if "climb-out" in v.message]
    assert hits and hits[0].margin < -report.limits.clearance_m
    assert "into the conservative terrain on the climb-out" in hits[0].message


def test_the_en_route_minimum_leaves_out_the_legs_that_meet_the_ground(default_mission, default_report):
    terrain, report = default_report
    fw = validate(_fixed_wing(default_mission), terrain, Limits(**{**report.limits.to_dict(),
                                                                   "vehicle_type": "fixed_wing",
                                                                   "check_gradients": False}))
    first, *_, last = fw.leg_clearance_m[0]
    en_route = fw.leg_clearance_m[0][1:-1]
    assert fw.min_clearance_m == pytest.approx(float(np.min(en_route)))
    assert fw.paths[0][0].role == "ground" and fw.paths[0][-1].role == "touchdown"
