"""validate() on plans as QGC and Mission Planner write them: mixed frames, DO_ commands, home handling,
jumps, loiters, and each kind of violation."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from conftest import DEFAULT_DTM
from nica_mission.errors import FormatError, TerrainError
from nica_mission.formats.plan import loads_plan
from nica_mission.flight import Limits, validate
from nica_mission.flight.checks import disc_terrain_bounds
from nica_mission.flight.legs import TRACKING_M

HOME = [35.8, 51.5, 1601.75]   # Niavaran, north Tehran: the DTM's own height there


@pytest.fixture(scope="module")
def terrain():
    from nica_mission.terrain import open_terrain

    return open_terrain(DEFAULT_DTM)


def item(cmd, frame, lat=0.0, lon=0.0, alt=0.0, p=(0, 0, 0, None)):
    """A SimpleItem as QGC writes it (QGC's own Altitude fields included; readers must ignore them)."""
    mode = {3: 1, 0: 2, 10: 4}.get(frame)
    d = {"autoContinue": True, "command": cmd, "doJumpId": 0, "frame": frame,
         "params": [*p, lat, lon, alt], "type": "SimpleItem"}
    if mode is not None:
        d.update({"AMSLAltAboveTerrain": None, "Altitude": alt, "AltitudeMode": mode})
    return d


def plan_text(items, *, firmware=3, vehicle=2, home=HOME, cruise=15, hover=5):
    for n, it in enumerate(items, start=1):
        it["doJumpId"] = n
    return json.dumps({
        "fileType": "Plan", "geoFence": {"circles": [], "polygons": [], "version": 2},
        "groundStation": "QGroundControl",
        "mission": {"cruiseSpeed": cruise, "firmwareType": firmware, "globalPlanAltitudeMode": 1,
                    "hoverSpeed": hover, "items": items, "plannedHomePosition": home, "vehicleType": vehicle,
                    "version": 2},
        "rallyPoints": {"points": [], "version": 2}, "version": 1})


def mission(items, **kw):
    return loads_plan(plan_text(items, **kw), where="test.plan", name="test")


def kinds(rep):
    return sorted({v.kind for v in rep.violations})


# A safe QGC-style ArduCopter mission south of the Alborz, mixing all three frames and DO_ commands.
def qgc_mixed():
    return [
        item(22, 3, 35.8, 51.5, 400),                              # takeoff, relative
        item(178, 2, p=(1, 12, -1, 0)),                            # DO_CHANGE_SPEED 12 m/s
        item(16, 10, 35.79, 51.47, 350),                           # terrain frame
        item(206, 2, p=(25, 0, 1, 0)),                             # DO_SET_CAM_TRIGG_DIST
        item(201, 0, 35.78, 51.44, 1500, p=(0, 0, 0, 0)),          # DO_SET_ROI (has a position, no flight)
        item(16, 0, 35.78, 51.44, 2000),                           # absolute
        item(115, 2, p=(90, 0, 1, 0)),                             # CONDITION_YAW
        item(16, 3, 35.77, 51.42, 450),                            # relative
        item(21, 3, 35.77, 51.42, 0),                              # land
    ]


def test_qgc_mixed_frames_pass_and_do_commands_are_skipped(terrain):
    m = mission(qgc_mixed())
    rep = validate(m, terrain, Limits(clearance_m=150, max_turn_deg=120, ceiling_amsl_m=4000))
    assert rep.ok, [v.describe() for v in rep.violations]
    assert rep.n_items == 9 and rep.n_skipped == 3   # camera, ROI, yaw; DO_CHANGE_SPEED is read
    frames = [p.frame for p in rep.paths[0]]
    assert frames == ["relative", "terrain", "amsl", "relative", "amsl"]  # landing transit: level, straight
    assert rep.touchdowns and rep.touchdowns[0].seq == 9
    # the terrain-frame waypoint sits 350 m above the DTM, the relative one 450 m above home
    assert rep.paths[0][1].alt_agl_m == pytest.approx(350)
    assert rep.paths[0][3].alt_amsl_m == pytest.approx(HOME[2] + 450)


def test_frames_are_read_by_their_meaning(terrain):
    """The same 3-D point written in each frame gives the same clearance. ArduPilot's terrain frame is above
    the ground the vehicle holds, its AP_Terrain grid (ap_terrain.py), not above the DTM."""
    from nica_mission.ap_terrain import grid_height_m

    lat, lon = 35.79, 51.47
    g = float(terrain.height_at_latlon(lat, lon))
    held = float(grid_height_m(terrain, lat, lon))
    assert abs(held - g) > 0.01   # the two grounds differ here: the test tells them apart
    results = []
    for frame, z in ((0, g + 400), (3, g + 400 - HOME[2]), (10, 400 + g - held)):
        m = mission([item(22, 3, *HOME[:2], 400), item(16, frame, lat, lon, z), item(21, 3, lat, lon, 0)])
        rep = validate(m, terrain, Limits(clearance_m=100))
        assert rep.ok
        results.append(rep.paths[0][1].alt_amsl_m)
    assert results == pytest.approx([g + 400] * 3)


def test_terrain_frame_follows_terrain_where_a_straight_leg_hits_it(terrain):
    """Across the ridge: a terrain-following leg clears the conservative terrain by its AGL less the largest
    gap between the quad maximum and the ground it follows (ArduPilot's terrain grid, ap_terrain.py; up to
    ~490 m on 30" GLOBE cells); the same ends as a straight AMSL leg cut the ridge."""
    from nica_mission.ap_terrain import grid_height_m

    a, b = (35.80, 51.42), (35.94, 51.42)
    items = lambda f, za, zb: [item(22, 3, *HOME[:2], 300), item(16, f, *a, za), item(16, f, *b, zb),
                               item(21, 3, *b, 0)]
    t = np.linspace(0.0, 1.0, 20001)
    lat, lon = a[0] + (b[0] - a[0]) * t, a[1] + (b[1] - a[1]) * t
    u, v = terrain.pixel_from_latlon(lat, lon)
    gap = float(np.max(terrain.quad_max_at_pixel(u, v) - grid_height_m(terrain, lat, lon)))
    assert gap > 100
    # an ArduCopter flies below ground + AGL by its terrain offset's lag; this mission sets no climb rate, so
    # the proof takes the most AC_WPNav allows, WPNAV_TER_MARGIN (flight/legs.py terrain_lag_m)
    from nica_mission.flight.legs import ARDUCOPTER_TERRAIN

    lag = ARDUCOPTER_TERRAIN.margin_m
    short = validate(mission(items(10, 300, 300)), terrain, Limits(clearance_m=200))
    bad = [v for v in short.violations if v.kind == "clearance"]
    assert bad and bad[0].leg == (2, 3) and abs(bad[0].margin - (300 - gap - lag - 200)) < 1.0
    high = 200 + gap + lag + 1.0
    safe = validate(mission(items(10, high, high)), terrain, Limits(clearance_m=200))
    assert safe.ok, [v.describe() for v in safe.violations]
    assert 0.0 < safe.min_clearance_m - 200 < 1.1
    ga, gb = (float(terrain.height_at_latlon(*p)) for p in (a, b))
    rep = validate(mission(items(0, ga + high, gb + high)), terrain, Limits(clearance_m=200))
    bad = [v for v in rep.violations if v.kind == "clearance"]
    assert bad and bad[0].leg == (2, 3) and bad[0].margin < -1000   # under the ~3800 m crest
    assert 35.84 < bad[0].lat_deg < 35.92


def test_relative_frame_needs_the_home_altitude(terrain):
    from nica_mission.formats.wpl import loads_wpl

    text = ("QGC WPL 110\n0\t1\t0\t16\t0\t0\t0\t0\t0\t0\t0\t1\n"
            "1\t0\t3\t22\t0\t0\t0\t0\t35.8\t51.5\t400\t1\n2\t0\t3\t16\t0\t0\t0\t0\t35.79\t51.47\t400\t1\n")
    m = loads_wpl(text, where="nohome.waypoints")
    with pytest.raises(FormatError, match="home"):
        validate(m, terrain, Limits())


def test_a_home_altitude_off_the_dtm_is_noted(terrain):
    m = mission(qgc_mixed(), home=[35.8, 51.5, 0.0])   # QGC writes 0 without terrain data
    rep = validate(m, terrain, Limits(clearance_m=150))
    assert any("home altitude" in n for n in rep.notes)
    assert "clearance" in kinds(rep)   # relative altitudes above 0 m AMSL are under the ground: reported


def test_missing_takeoff_is_a_violation_for_arducopter_only(terrain):
    items = [item(16, 3, 35.79, 51.47, 400), item(21, 3, 35.79, 51.47, 0)]
    rep = validate(mission(items), terrain, Limits(clearance_m=100))
    assert [v.kind for v in rep.violations] == ["takeoff"] and rep.violations[0].seq == 1
    px4 = validate(mission([dict(i) for i in items], firmware=12), terrain, Limits(clearance_m=100))
    assert px4.ok and px4.paths[0][0].role == "climb"   # climbs at home, then flies the leg


def test_takeoff_below_the_ground(terrain):
    rep = validate(mission([item(22, 0, *HOME[:2], 1500), item(16, 0, 35.79, 51.47, 2200),
                            item(21, 3, 35.79, 51.47, 0)]), terrain, Limits())
    assert "takeoff" in kinds(rep)


def test_px4_rejects_the_terrain_frame(terrain):
    rep = validate(mission([item(22, 3, *HOME[:2], 400), item(16, 10, 35.79, 51.47, 400),
                            item(21, 3, 35.79, 51.47, 0)], firmware=12), terrain, Limits())
    assert [v.kind for v in rep.violations] == ["unsupported"] and "PX4" in rep.violations[0].message


def test_px4_flies_to_the_takeoff_position(terrain):
    rep = validate(mission([item(22, 3, 35.79, 51.48, 400), item(16, 3, 35.78, 51.46, 400),
                            item(21, 3, 35.78, 51.46, 0)], firmware=12), terrain, Limits())
    first, second = rep.paths[0][:2]
    assert (first.lat_deg, first.lon_deg) == (HOME[0], HOME[1]) and (second.lat_deg, second.lon_deg) == (35.79, 51.48)
    ardu = validate(mission([item(22, 3, 35.79, 51.48, 400), item(16, 3, 35.78, 51.46, 400),
                             item(21, 3, 35.78, 51.46, 0)]), terrain, Limits())
    assert len(ardu.paths[0]) == len(rep.paths[0]) - 1   # ArduPilot ignores the takeoff's position


def test_rtl_and_spline_are_unsupported_not_ignored(terrain):
    items = qgc_mixed()[:-1] + [item(82, 3, 35.76, 51.40, 450), item(20, 2)]
    rep = validate(mission(items), terrain, Limits(clearance_m=150))
    unsupported = [v for v in rep.violations if v.kind == "unsupported"]
    assert [v.seq for v in unsupported] == [9, 10]
    assert "RTL" in unsupported[1].message
    assert any("ends in flight" in n for n in rep.notes)


def test_known_but_unmodelled_command_is_unsupported_and_unknown_is_bad_input(terrain):
    rep = validate(mission(qgc_mixed()[:-1] + [item(34, 3, 35.77, 51.42, 400), item(21, 3, 35.77, 51.42, 0)]),
                   terrain, Limits())
    assert [v.kind for v in rep.violations] == ["unsupported"] and "DO_ORBIT" in rep.violations[0].message
    with pytest.raises(FormatError, match="unknown command 31337"):
        validate(mission([item(22, 3, *HOME[:2], 400), item(31337, 2)]), terrain, Limits())


def test_lat_lon_zero_means_here(terrain):
    rep = validate(mission([item(22, 3, 0, 0, 400), item(16, 3, 35.79, 51.47, 400), item(21, 3, 0, 0, 0)]),
                   terrain, Limits(clearance_m=100))
    assert rep.ok
    assert (rep.touchdowns[0].lat_deg, rep.touchdowns[0].lon_deg) == (35.79, 51.47)


def test_do_jump_checks_the_leg_back_to_its_target(terrain):
    """A over the Tehran plain, B above the Tochal crest, C in the valley beyond; the jump C -> A cuts the ridge."""
    items = [item(22, 3, *HOME[:2], 400), item(16, 0, 35.78, 51.42, 2000), item(16, 0, 35.88, 51.42, 4400),
             item(16, 0, 35.94, 51.42, 3000), item(177, 2, p=(2, 1, 0, 0)), item(21, 3, 35.94, 51.42, 0)]
    rep = validate(mission(items), terrain, Limits(clearance_m=100))
    assert [(v.kind, v.leg) for v in rep.violations] == [("clearance", (4, 2))]
    no_jump = [dict(i) for i in items]
    no_jump[4]["params"][1] = 0   # repeat 0: no jump
    assert validate(mission(no_jump), terrain, Limits(clearance_m=100)).ok


def test_do_jump_to_nowhere(terrain):
    items = [item(22, 3, *HOME[:2], 400), item(16, 3, 35.79, 51.47, 400), item(177, 2, p=(40, 1, 0, 0)),
             item(21, 3, 35.79, 51.47, 0)]
    rep = validate(mission(items), terrain, Limits())
    assert [v.kind for v in rep.violations] == ["unsupported"] and "DO_JUMP" in rep.violations[0].message


def test_loiter_circle_is_checked_over_its_radius(terrain):
    lat, lon = 35.90, 51.47   # 4 km east of the 3870 m crest
    top0 = disc_terrain_bounds(terrain, lat, lon, 0.0)[0]
    top3 = disc_terrain_bounds(terrain, lat, lon, 3000.0)[0]
    assert top3 > top0 + 300
    alt = top0 + 200
    items = lambda cmd, p: [item(22, 3, *HOME[:2], 2700), item(16, 0, lat, lon, alt + 1500),
                            item(cmd, 0, lat, lon, alt, p=p), item(16, 0, lat, lon, alt + 1500),
                            item(16, 0, *HOME[:2], 4300), item(21, 3, *HOME[:2], 0)]
    turns = validate(mission(items(18, (3, 0, 3000, 0))), terrain, Limits(clearance_m=100))
    assert [(v.kind, v.seq) for v in turns.violations] == [("clearance", 3)]
    assert "loiter circle" in turns.violations[0].message
    # a copter holds position for LOITER_UNLIM: its radius does not apply
    hold = validate(mission(items(17, (0, 0, 3000, 0))), terrain, Limits(clearance_m=100))
    assert hold.ok, [v.describe() for v in hold.violations]
    # a fixed wing circles it
    plane = validate(mission(items(17, (0, 0, 3000, 0)), vehicle=1), terrain, Limits(clearance_m=100))
    assert ("clearance", 3) in [(v.kind, v.seq) for v in plane.violations]


def test_ceiling_turn_and_outside(terrain):
    items = [item(22, 3, *HOME[:2], 400), item(16, 0, 35.78, 51.45, 2100), item(16, 0, 35.80, 51.47, 2100),
             item(16, 0, 35.78, 51.47, 5200), item(16, 0, 34.0, 51.47, 5200), item(21, 3, 35.78, 51.45, 0)]
    rep = validate(mission(items), terrain, Limits(clearance_m=100, max_turn_deg=45, ceiling_amsl_m=4800))
    got = {(v.kind, v.seq) for v in rep.violations}
    assert ("turn", 3) in got            # back on itself at seq 3
    assert ("ceiling", 4) in got
    assert ("outside", 5) in got         # 34 N is south of the DTM
    ceiling = next(v for v in rep.violations if v.kind == "ceiling")
    # (the leg at 5,200 m flown up to TRACKING_M higher: the vehicle's own deviation from it)
    assert ceiling.margin == pytest.approx(4800 - 5200 - TRACKING_M) and ceiling.unit == "m"
    turn = next(v for v in rep.violations if v.kind == "turn")
    assert turn.unit == "deg" and turn.margin < -90


def test_gradients_for_fixed_wing_and_when_asked(terrain):
    items = [item(22, 3, *HOME[:2], 400), item(16, 0, 35.79, 51.48, 2100), item(16, 0, 35.77, 51.46, 3100),
             item(21, 3, 35.77, 51.46, 0)]
    limits = Limits(clearance_m=100, climb_rate_mps=4.0, descent_rate_mps=4.0, speed_mps=22.0)
    assert validate(mission(items), terrain, limits).ok             # a multirotor slows down
    plane = validate(mission(items, vehicle=1), terrain, limits)
    climb = [v for v in plane.violations if v.kind == "climb"]
    assert len(climb) == 1 and climb[0].leg == (2, 3)
    horiz = climb[0].message.split(" over ")[1].split(" m")[0]
    assert climb[0].margin == pytest.approx(float(horiz) * 4 / 22 - 1000, abs=1.0)
    from dataclasses import replace

    asked = validate(mission(items), terrain, replace(limits, check_gradients=True))
    assert [v.kind for v in asked.violations] == ["climb"]


def test_dtm_not_covering_the_mission_is_bad_input():
    from nica_mission.terrain import open_terrain

    other = open_terrain(DEFAULT_DTM.replace("north_tehran_globe30s", "damavand_south_srtm1"))
    with pytest.raises(TerrainError, match="does not cover the mission"):
        validate(mission(qgc_mixed()), other, Limits())


def test_empty_mission_is_bad_input(terrain):
    with pytest.raises(FormatError, match="no items"):
        validate(mission([]), terrain, Limits())


def test_report_json_is_plain_and_finite(terrain):
    rep = validate(mission(qgc_mixed()), terrain, Limits(clearance_m=5000))
    d = rep.to_dict()
    text = json.dumps(d, allow_nan=False)
    assert d["ok"] is False and d["violations"][0]["unit"] == "m"
    assert all(isinstance(v["seq"], int) and v["margin"] < 0 for v in d["violations"])
    assert json.loads(text)["limits"]["clearance_m"] == 5000


def test_limits_from_spec():
    from nica_mission.spec import load_spec
    from conftest import DEFAULT_SPEC

    spec = load_spec(DEFAULT_SPEC)
    lim = Limits.from_spec(spec, clearance_m=10.0)
    assert lim.clearance_m == 10.0 and lim.max_turn_deg == spec.constraints.max_turn_deg
    assert lim.vehicle_type == spec.vehicle.type and math.isclose(lim.speed_mps, spec.vehicle.cruise_speed_mps)
