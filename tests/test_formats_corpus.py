"""A corpus of the constructs real mission files hold (issue 11), each written here as a small equivalent of a
public file: QGC's test plans (TerrainTest-ArduCopter, SectionTest, a Survey), ArduPilot's autotest WPL
missions (comment lines, out-of-sequence indexes), pymavlink's fence-110 / rally-110 files, PX4 DO_JUMPs,
ArduPlane and VTOL missions. Each gives the items QGC / pymavlink read, and the CLI its exit code."""

from __future__ import annotations

import json
import math
import os

import pytest

from conftest import DEFAULT_DTM
from nica_mission.cli import main
from nica_mission.errors import FormatError
from nica_mission.fence import FenceCircle, FencePolygon, Geofence, RallyPoint
from nica_mission.formats import read_mission, write_mission
from nica_mission.formats.plan import loads_plan
from nica_mission.flight import Limits, validate

HOME = [35.8, 51.5, 1601.75]


@pytest.fixture(scope="module")
def terrain():
    from nica_mission.terrain import open_terrain

    return open_terrain(DEFAULT_DTM)


def run(capsys, *argv):
    code = main(list(argv))
    out, err = capsys.readouterr()
    return code, out, err


def simple(cmd, frame, lat=0.0, lon=0.0, alt=0.0, p=(0, 0, 0, 0), mode=None, **extra):
    d = {"autoContinue": True, "command": cmd, "frame": frame, "params": [*p, lat, lon, alt], "type": "SimpleItem"}
    mode = mode if mode is not None else {3: 1, 0: 2, 10: 4}.get(frame)
    if mode is not None:
        d.update({"AMSLAltAboveTerrain": None, "Altitude": alt, "AltitudeMode": mode})
    d.update(extra)
    return d


def plan_doc(items, *, firmware=3, vehicle=2, fence=None, rally=None, home=HOME):
    for n, it in enumerate(items, start=1):
        it.setdefault("doJumpId", n)
    return {"fileType": "Plan", "geoFence": fence or {"circles": [], "polygons": [], "version": 2},
            "groundStation": "QGroundControl",
            "mission": {"cruiseSpeed": 15, "firmwareType": firmware, "globalPlanAltitudeMode": 1, "hoverSpeed": 5,
                        "items": items, "plannedHomePosition": home, "vehicleType": vehicle, "version": 2},
            "rallyPoints": rally or {"points": [], "version": 2}, "version": 1}


def write(tmp_path, name, doc) -> str:
    path = tmp_path / name
    path.write_text(json.dumps(doc) if isinstance(doc, dict) else doc)
    return str(path)


# ----- 1. QGC's "calculated above terrain" (TerrainTest-ArduCopter.plan) -----------------------------------
def terrain_calc_plan():
    wp = simple(16, 0, 35.79, 51.47, None, mode=3)
    wp["Altitude"] = 300
    return plan_doc([simple(22, 3, *HOME[:2], 400), wp, simple(21, 3, 35.79, 51.47, 0)])


def test_calculated_above_terrain_is_flown_at_the_dtm_plus_altitude(terrain, tmp_path, capsys):
    m = loads_plan(json.dumps(terrain_calc_plan()))
    wp = m.items[2]
    assert wp.frame == 0 and math.isnan(wp.z) and m.metadata["above_terrain_m"] == {2: 300.0}
    rep = validate(m, terrain, Limits(clearance_m=150))
    assert rep.ok, [v.describe() for v in rep.violations]
    flown = [p for p in rep.paths[0] if p.seq == 2][0]
    ground = float(terrain.height_at_latlon(35.79, 51.47))
    assert flown.alt_amsl_m == pytest.approx(ground + 300.0) and flown.frame == "amsl"
    assert any("calculated-above-terrain" in n for n in rep.notes)
    # .plan -> .plan keeps the mode; a .waypoints file cannot hold an altitude QGC has not computed yet
    src = write(tmp_path, "terrain.plan", terrain_calc_plan())
    assert run(capsys, "convert", src, str(tmp_path / "again.plan"))[0] == 0
    again = json.loads((tmp_path / "again.plan").read_text())["mission"]["items"][1]
    assert again["AltitudeMode"] == 3 and again["Altitude"] == 300 and again["params"][6] is None
    code, _, err = run(capsys, "convert", src, str(tmp_path / "t.waypoints"))
    assert code == 2 and "item seq 2" in err and "AltitudeMode 3" in err and not (tmp_path / "t.waypoints").exists()
    from nica_mission.errors import MissionError
    from nica_mission.link.items import items_for_autopilot

    with pytest.raises(MissionError, match="item seq 2: the altitude is missing .*AltitudeMode 3.*nothing sent"):
        items_for_autopilot(m, "ardupilot")
    # with QGC's computed value in the file, that value is flown (what an upload sends), a gap to the DTM noted
    doc = terrain_calc_plan()
    doc["mission"]["items"][1]["params"][6] = ground + 280.0
    m2 = loads_plan(json.dumps(doc))
    rep2 = validate(m2, terrain, Limits(clearance_m=150))
    assert [p for p in rep2.paths[0] if p.seq == 2][0].alt_amsl_m == pytest.approx(ground + 280.0)
    assert any("differs from the DTM height + 300 m" in n for n in rep2.notes)
    assert items_for_autopilot(m2, "ardupilot")[2].z == pytest.approx(ground + 280.0)


# ----- 2. WPL comments and out-of-sequence indexes (ArduPilot autotest missions, pymavlink's save) ----------
AUTOTEST_WPL = """QGC WPL 110
# written by MAVWPLoader.save: a comment before an item
0\t1\t0\t0\t0\t0\t0\t0\t-35.363262\t149.165237\t584.090000\t1
1\t0\t3\t22\t0.000000\t0.000000\t0.000000\t0.000000\t-35.363262\t149.165237\t20.000000\t1
#another comment
2\t0\t3\t16\t0.000000\t0.000000\t0.000000\t0.000000\t-35.36\t149.16\t40.000000\t1

5\t0\t3\t115\t90.000000\t0.000000\t1.000000\t0.000000\t0.000000\t0.000000\t0.000000\t1
3\t0\t3\t21\t0.000000\t0.000000\t0.000000\t0.000000\t-35.36\t149.16\t0.000000\t1
"""


def test_wpl_comments_and_indexes_read_as_pymavlink_reads_them(tmp_path):
    from pymavlink import mavwp

    path = write(tmp_path, "weathervane.waypoints", AUTOTEST_WPL)
    ref = mavwp.MAVWPLoader()
    ref.load(path)
    m = read_mission(path)
    assert len(m.items) == ref.count() == 5
    for ours, theirs in zip(m.items, (ref.wp(i) for i in range(ref.count()))):
        assert (ours.seq, ours.frame, ours.command) == (theirs.seq, theirs.frame, theirs.command)
        assert (ours.param1, ours.param3, ours.z) == pytest.approx((theirs.param1, theirs.param3, theirs.z))
        assert (ours.x, ours.y) == (round(theirs.x * 1e7), round(theirs.y * 1e7))
    assert m.items[0].command == 16   # Mission Planner's command-0 home is a NAV_WAYPOINT (mavwp.py)


# ----- 3. QGC's older item layouts (SectionTest.plan) --------------------------------------------------------
def test_older_qgc_layouts_read_as_the_current_one():
    now = simple(16, 3, 35.79, 51.47, 100, p=(5, 0, 0, 0))
    v2 = {"autoContinue": True, "command": 16, "frame": 3, "coordinate": [35.79, 51.47, 100],
          "params": [5, 0, 0, 0], "type": "SimpleItem"}
    v1 = {"autoContinue": True, "command": 16, "frame": 3, "coordinate": [35.79, 51.47, 100],
          "param1": 5, "param2": 0, "param3": 0, "param4": 0, "type": "missionItem"}
    got = [loads_plan(json.dumps(plan_doc([simple(22, 3, *HOME[:2], 50), it]))).items for it in (now, v2, v1)]
    assert got[0] == got[1] == got[2]
    with pytest.raises(FormatError, match="mission item 2: coordinate must be"):
        loads_plan(json.dumps(plan_doc([simple(22, 3, *HOME[:2], 50), {**v2, "coordinate": [1, 2]}])))


# ----- 4. PX4 DO_JUMP (QGC counts home as 0 and subtracts 1 for PX4) ----------------------------------------
def test_px4_plan_do_jump_targets_the_vehicle_seq(tmp_path):
    items = [simple(22, 3, *HOME[:2], 50), simple(16, 3, 35.79, 51.47, 60), simple(16, 3, 35.78, 51.46, 60),
             simple(177, 2, p=(2, 3, 0, 0))]
    m = loads_plan(json.dumps(plan_doc(items, firmware=12)))
    assert m.items[3].param1 == 1.0   # doJumpId 2 is the second listed item: PX4 seq 1
    w = tmp_path / "px4.waypoints"
    write_mission(w, m)
    assert w.read_text().splitlines()[5].split("\t")[4] == "2.0"   # line 0 is home: the WPL counts from it
    assert read_mission(w, autopilot="px4").items == m.items


# ----- 5. vehicle types of files that do not record them ----------------------------------------------------
PLANE_WPL = ("QGC WPL 110\n0\t1\t0\t16\t0\t0\t0\t0\t35.8\t51.5\t1601.75\t1\n"
             "1\t0\t3\t22\t15\t0\t0\t0\t35.8\t51.5\t400\t1\n"
             "2\t0\t3\t31\t0\t0\t0\t0\t35.79\t51.47\t400\t1\n"
             "3\t0\t3\t21\t0\t0\t0\t0\t35.79\t51.46\t0\t1\n")


def test_vehicle_flag_for_wpl_files(tmp_path, capsys):
    src = write(tmp_path, "plane.waypoints", PLANE_WPL)
    code, out, _ = run(capsys, "validate", src, "--dtm", DEFAULT_DTM, "--vehicle", "fixed_wing")
    assert code == 0 and "ArduPlane's default WP_LOITER_RAD" in out
    code, out, _ = run(capsys, "validate", src, "--dtm", DEFAULT_DTM)
    assert code == 0 and "WP_LOITER_RAD" not in out
    for flag, mav_type in (("fixed_wing", 1), ("vtol", 20), (None, 2)):
        dst = tmp_path / f"{flag}.plan"
        assert run(capsys, "convert", src, str(dst), *(["--vehicle", flag] if flag else []))[0] == 0
        assert json.loads(dst.read_text())["mission"]["vehicleType"] == mav_type


# ----- 6. follow on a mission file (QGC's 100Waypoints: home far from the first item, DO_ commands) ---------
def follow_source():
    return plan_doc([simple(178, 2, p=(1, 12, -1, 0)),
                     simple(22, 3, 35.79, 51.47, 400),
                     simple(203, 2, p=(0, 0, 0, 0)),                  # DO_DIGICAM_CONTROL
                     simple(16, 3, 35.78, 51.45, 400, p=(3, 0, 0, 0)),  # 3 s hold
                     simple(115, 2, p=(90, 0, 1, 0)),                  # CONDITION_YAW
                     simple(19, 3, 35.77, 51.44, 400, p=(20, 0, 0, 0)),  # LOITER_TIME 20 s
                     simple(177, 2, p=(6, 1, 0, 0)),                   # DO_JUMP to the loiter, once
                     simple(21, 3, 35.77, 51.43, 0)])


def test_follow_keeps_home_and_every_command(tmp_path, capsys):
    src = write(tmp_path, "survey.plan", follow_source())
    out = tmp_path / "followed.plan"
    code, _, err = run(capsys, "follow", src, "--dtm", DEFAULT_DTM, "--clearance", "150", "--speed", "12",
                       "-o", str(out))
    assert code == 0, err
    m = read_mission(out)
    assert m.home[:2] == tuple(HOME[:2])                 # home stays home (not moved to the first item)
    cmds = [it.command for it in m.mission_items]
    for cmd in (178, 203, 115, 19, 177, 22, 21):
        assert cmd in cmds, (cmd, cmds)
    assert cmds.index(178) < cmds.index(22) < cmds.index(203) < cmds.index(115) < cmds.index(19) < cmds.index(177)
    assert any(it.command == 16 and it.param1 == 3.0 for it in m.mission_items)   # the 3 s hold is kept
    jump = next(it for it in m.mission_items if it.command == 177)
    loiter = m.items[int(jump.param1)]
    assert loiter.command == 19 and loiter.param1 == 20.0   # the DO_JUMP still lands on the 20 s loiter
    rep = validate(m, __import__("nica_mission.terrain", fromlist=["x"]).open_terrain(DEFAULT_DTM),
                   Limits(clearance_m=150))
    assert rep.ok and rep.paths[0][0].lat_deg == HOME[0]  # the first leg flies from home
    wpl = tmp_path / "plane.waypoints"
    write_mission(wpl, read_mission(src))
    code, _, err = run(capsys, "follow", str(wpl), "--dtm", DEFAULT_DTM, "--clearance", "150", "--speed", "12",
                       "--vehicle", "vtol", "-o", str(tmp_path / "vtol.plan"))
    # a VTOL flies its loiter as a fixed wing: a 60 m circle (WP_LOITER_RAD) off the route, which the proof names
    assert code == 2 and "item seq 6: the loiter circle (radius 60 m) is not on the route" in err
    doc = follow_source()
    doc["mission"]["items"][5]["command"] = 16              # the loiter as a plain waypoint
    write_mission(wpl, read_mission(write(tmp_path, "noloiter.plan", doc)))
    code, _, err = run(capsys, "follow", str(wpl), "--dtm", DEFAULT_DTM, "--clearance", "150", "--speed", "12",
                       "--vehicle", "vtol", "-o", str(tmp_path / "vtol.plan"))
    # flown as a fixed wing, NAV_LAND is a glide from the last waypoint (flight/model.py): from overhead it
    # cannot be flown, and follow says so in one line (the last waypoint 0.25 m higher since the proof's
    # tracking allowance, flight/legs.py TRACKING_M: 163.4 m before)
    assert code == 2 and "glides to NAV_LAND from its last one" in err and "descends 163.6 m over 0 m" in err
    code, _, err = run(capsys, "follow", str(wpl), "--dtm", DEFAULT_DTM, "--clearance", "150", "--speed", "12",
                       "--vehicle", "vtol", "--no-land", "-o", str(tmp_path / "vtol.plan"))
    assert code == 0, err
    assert json.loads((tmp_path / "vtol.plan").read_text())["mission"]["vehicleType"] == 20


def test_follow_refuses_what_it_cannot_prove(tmp_path, capsys):
    doc = follow_source()
    doc["mission"]["items"][-1] = simple(20, 2)          # RTL instead of the landing
    src = write(tmp_path, "rtl.plan", doc)
    code, _, err = run(capsys, "follow", src, "--dtm", DEFAULT_DTM, "--clearance", "150", "--speed", "12",
                       "-o", str(tmp_path / "x.plan"))
    assert code == 2 and "item seq 8: NAV_RETURN_TO_LAUNCH" in err and not (tmp_path / "x.plan").exists()
    src = write(tmp_path, "fast.plan", follow_source())
    code, _, err = run(capsys, "follow", src, "--dtm", DEFAULT_DTM, "--clearance", "150", "--speed", "10",
                       "-o", str(tmp_path / "x.plan"))
    assert code == 2 and "item seq 1: DO_CHANGE_SPEED 12 m/s" in err and "--speed 12" in err
    doc = follow_source()
    doc["mission"]["items"][6]["params"][0] = 4            # DO_JUMP back to the hold: a leg off the route
    src = write(tmp_path, "jump.plan", doc)
    code, _, err = run(capsys, "follow", src, "--dtm", DEFAULT_DTM, "--clearance", "150", "--speed", "12",
                       "-o", str(tmp_path / "x.plan"))
    assert code == 2 and "item seq 7: the DO_JUMP flies the leg" in err and "not on the route" in err


# ----- 7. WPL fence and rally files (pymavlink's fence-110.txt, rally-110.txt) -----------------------------
FENCE_110 = """QGC WPL 110
0\t0\t0\t5001\t4.000000\t0.000000\t0.000000\t0.000000\t35.790000\t51.440000\t0.000000\t0
1\t0\t0\t5001\t4.000000\t0.000000\t0.000000\t0.000000\t35.790000\t51.520000\t0.000000\t0
2\t0\t0\t5001\t4.000000\t0.000000\t0.000000\t0.000000\t35.810000\t51.520000\t0.000000\t0
3\t0\t0\t5001\t4.000000\t0.000000\t0.000000\t0.000000\t35.810000\t51.440000\t0.000000\t0
4\t0\t0\t5004\t300.000000\t0.000000\t0.000000\t0.000000\t35.800000\t51.480000\t0.000000\t0
"""
RALLY_110 = """QGC WPL 110
0\t0\t3\t5100\t0.000000\t0.000000\t0.000000\t0.000000\t35.801\t51.501\t60.000000\t0
"""


def test_wpl_fence_and_rally_files(tmp_path, capsys):
    from nica_mission.link.pymavlink_backend import _mavutil
    from pymavlink import mavwp

    _mavutil()   # pymavlink's MAVLink 2 dialect: mavwp's fence loader needs mission_type

    fence_path = write(tmp_path, "fence-110.txt", FENCE_110)
    f = read_mission(fence_path)
    assert not f.items and f.fence == Geofence(
        (FencePolygon(((35.79, 51.44), (35.79, 51.52), (35.81, 51.52), (35.81, 51.44)), True),),
        (FenceCircle((35.8, 51.48), 300.0, False),))
    ref = mavwp.MissionItemProtocol_Fence()
    ref.load(fence_path)
    assert ref.count() == 5 and [ref.wp(i).command for i in range(5)] == [5001] * 4 + [5004]
    assert read_mission(write(tmp_path, "rally-110.txt", RALLY_110)).rally == (RallyPoint(35.801, 51.501, 60.0),)
    dst = tmp_path / "fence.plan"
    assert run(capsys, "convert", fence_path, str(dst))[0] == 0
    gf = json.loads(dst.read_text())["geoFence"]
    assert gf["polygons"][0]["inclusion"] is True and len(gf["polygons"][0]["polygon"]) == 4
    assert gf["circles"] == [{"circle": {"center": [35.8, 51.48], "radius": 300}, "inclusion": False, "version": 1}]
    code, _, err = run(capsys, "validate", fence_path, "--dtm", DEFAULT_DTM)
    assert code == 2 and "geofence or rally-point file" in err
    # QGC's fence-only PX4 plan (no mission items) reads, and converts back to a WPL fence file
    doc = plan_doc([], firmware=12)
    doc["geoFence"] = gf
    fence_only = write(tmp_path, "fence_only.plan", doc)
    assert read_mission(fence_only).fence == f.fence
    assert run(capsys, "convert", fence_only, str(tmp_path / "fence_only.txt"))[0] == 0
    assert read_mission(tmp_path / "fence_only.txt").fence == f.fence


# ----- 8. NaN and exact home through .waypoints -------------------------------------------------------------
def test_ardupilot_wpl_has_no_nan_and_home_is_exact(tmp_path):
    doc = plan_doc([simple(22, 3, *HOME[:2], 50, p=(0, 0, 0, None)), simple(16, 3, 35.79, 51.47, 60)],
                   home=[35.800000012345, 51.50000004321, 1601.75])
    src = write(tmp_path, "h.plan", doc)
    m = read_mission(src)
    w = tmp_path / "h.waypoints"
    write_mission(w, m)
    assert "nan" not in w.read_text()
    back = read_mission(w)
    assert back.home == m.home == (35.800000012345, 51.50000004321, 1601.75)


# ----- 9. messages -----------------------------------------------------------------------------------------
def test_dtm_folder_messages_name_the_mission(tmp_path, capsys):
    import shutil

    folder = tmp_path / "dtms"
    folder.mkdir()
    shutil.copy(os.path.join(os.path.dirname(DEFAULT_DTM), "white_mountains_nh_srtm3.tif"), folder)
    a = write(tmp_path, "a.plan", plan_doc([simple(22, 3, *HOME[:2], 50), simple(16, 3, 35.79, 51.47, 60)]))
    b = write(tmp_path, "b.plan", plan_doc([simple(22, 3, *HOME[:2], 50), simple(16, 3, 35.78, 51.46, 60)]))
    code, _, err = run(capsys, "validate", a, b, "--dtm", str(folder))
    lines = err.strip().splitlines()
    assert code == 2 and len(lines) == 2 and lines[0] != lines[1]
    assert lines[0].startswith(f"nica-mission: error: {a}: ") and "around 35.7" in lines[0]
    nothing = write(tmp_path, "n.waypoints", "QGC WPL 110\n0\t1\t0\t16\t0\t0\t0\t0\t0\t0\t0\t1\n"
                                             "1\t0\t2\t115\t90\t0\t1\t0\t0\t0\t0\t1\n")
    assert run(capsys, "validate", nothing, "--dtm", str(folder))[0] == run(capsys, "validate", nothing, "--dtm",
                                                                               DEFAULT_DTM)[0] == 0


# ----- 10. Survey, CorridorScan, StructureScan (TransectStyleComplexItem) -----------------------------------
def survey(lat0=35.775, lon0=51.44, rows=3, alt=400, width_deg=0.03, spacing_deg=0.004):
    """A QGC Survey complex item: its polygon, and the lawnmower items QGC stored for it (with camera triggers)."""
    items = []
    for r in range(rows):
        lat = lat0 + r * spacing_deg
        ends = (lon0, lon0 + width_deg) if r % 2 == 0 else (lon0 + width_deg, lon0)
        for lon in ends:
            items.append({"autoContinue": True, "command": 16, "doJumpId": 0, "frame": 3,
                          "params": [0, 0, 0, None, lat, lon, alt], "type": "SimpleItem"})
        items.append({"autoContinue": True, "command": 206, "doJumpId": 0, "frame": 2,
                      "params": [25, 0, 1, 0, 0, 0, 0], "type": "SimpleItem"})
    return {"type": "ComplexItem", "complexItemType": "survey", "version": 5,
            "polygon": [[lat0, lon0], [lat0, lon0 + width_deg], [lat0 + rows * spacing_deg, lon0 + width_deg],
                        [lat0 + rows * spacing_deg, lon0]],
            "TransectStyleComplexItem": {"Items": items, "CameraCalc": {}, "version": 1}}


def survey_plan(fence=None, rally=None):
    return plan_doc([simple(22, 3, *HOME[:2], 400), survey(), simple(21, 3, 35.783, 51.44, 0)], fence=fence,
                    rally=rally)


def test_survey_items_are_read_as_flown(terrain):
    m = loads_plan(json.dumps(survey_plan()))
    cmds = [it.command for it in m.mission_items]
    assert cmds == [22] + [16, 16, 206] * 3 + [21]
    rep = validate(m, terrain, Limits(clearance_m=150))
    assert rep.ok and rep.n_legs >= 7
    doc = plan_doc([simple(22, 3, *HOME[:2], 400), {**survey(), "complexItemType": "CorridorScan"}])
    assert [it.command for it in loads_plan(json.dumps(doc)).mission_items] == cmds[:-1]


def _fence(exclusion_center):
    return {"version": 2, "polygons": [{"inclusion": True, "version": 1, "polygon": [
        [35.76, 51.42], [35.76, 51.52], [35.81, 51.52], [35.81, 51.42]]}],
        "circles": [{"circle": {"center": exclusion_center, "radius": 250}, "inclusion": False, "version": 1}]}


RALLY = {"points": [[35.79, 51.45, 80]], "version": 2}


def test_validate_survey_fence_rally_verdict(terrain, tmp_path, capsys):
    # exclusion circle away from every leg: the plan passes
    ok = write(tmp_path, "ok.plan", survey_plan(_fence([35.805, 51.43]), RALLY))
    code, out, _ = run(capsys, "validate", ok, "--dtm", DEFAULT_DTM, "--clearance", "150")
    assert code == 0 and "geofence: 1 polygons and 1 circles checked" in out
    # the same survey with the exclusion circle on its second row: the legs through it are fence violations
    bad = write(tmp_path, "bad.plan", survey_plan(_fence([35.779, 51.462]), RALLY))
    code, out, _ = run(capsys, "validate", bad, "--dtm", DEFAULT_DTM, "--clearance", "150")
    assert code == 1 and "fence: the leg" in out and "enters exclusion circle 1" in out
    m = read_mission(bad)
    rep = validate(m, terrain, Limits(clearance_m=150))
    hits = [v for v in rep.violations if v.kind == "fence"]
    assert len(hits) == 1 and hits[0].leg == (5, 6) and hits[0].margin < 0
    # the inclusion polygon drawn short of the last row: the row leaves it; a rally point outside is reported
    short = _fence([35.805, 51.43])
    short["polygons"][0]["polygon"] = [[35.76, 51.42], [35.76, 51.52], [35.781, 51.52], [35.781, 51.42]]
    m = loads_plan(json.dumps(survey_plan(short, {"points": [[35.795, 51.45, 80]], "version": 2})))
    rep = validate(m, terrain, Limits(clearance_m=150))
    msgs = [v.message for v in rep.violations if v.kind == "fence"]
    assert any("leaves inclusion polygon 1" in s for s in msgs) and any("rally point 1" in s for s in msgs)


def test_plan_wpl_round_trip_is_exact_with_fence_rally_and_vehicle(tmp_path):
    fence = _fence([35.805, 51.43])
    fence["breachReturn"] = [35.79, 51.46, 50]
    doc = plan_doc([simple(22, 3, *HOME[:2], 400), simple(16, 3, 35.79, 51.47, 400), simple(21, 3, 35.79, 51.46, 0)],
                   firmware=12, vehicle=20, fence=fence, rally=RALLY, home=[35.800000012345, 51.5, 1601.75])
    m = read_mission(write(tmp_path, "vtol.plan", doc))
    assert m.mav_type == 20 and m.vehicle_type == "fixed_wing" and m.fence.breach_return == (35.79, 51.46, 50.0)
    w = tmp_path / "vtol.waypoints"
    write_mission(w, m)
    assert (tmp_path / "vtol.fence.waypoints").exists() and (tmp_path / "vtol.rally.waypoints").exists()
    back = read_mission(w, autopilot="px4", vehicle="vtol")
    p2 = tmp_path / "back.plan"
    write_mission(p2, back)
    again = read_mission(p2)
    for field in ("items", "home", "autopilot", "vehicle_type", "mav_type", "fence", "rally"):
        assert getattr(again, field) == getattr(m, field), field
    assert json.loads(p2.read_text())["geoFence"] == json.loads((tmp_path / "vtol.plan").read_text())["geoFence"] \
        or json.loads(p2.read_text())["geoFence"]["polygons"] == fence["polygons"]
    # a mission written again without a fence removes the stale fence file beside it
    from dataclasses import replace

    (tmp_path / "vtol.rally.waypoints").write_text(w.read_text())   # a mission where its rally file should be
    with pytest.raises(FormatError, match="vtol.rally.waypoints: read beside .* as its rally file, but it holds "
                                          "mission items"):
        read_mission(w, autopilot="px4")
    write_mission(w, replace(m, fence=Geofence(), rally=()))
    assert not (tmp_path / "vtol.fence.waypoints").exists() and read_mission(w, autopilot="px4").fence.empty


def test_follow_renumbers_a_jump_to_a_kept_command(tmp_path, capsys):
    doc = follow_source()
    doc["mission"]["items"][6]["params"][0] = 5             # DO_JUMP to CONDITION_YAW (doJumpId 5)
    src = write(tmp_path, "yawjump.plan", doc)
    out = tmp_path / "f.plan"
    code, _, err = run(capsys, "follow", src, "--dtm", DEFAULT_DTM, "--clearance", "150", "--speed", "12",
                       "-o", str(out))
    assert code == 0, err
    m = read_mission(out)
    jump = next(it for it in m.mission_items if it.command == 177)
    target = int(jump.param1)
    assert m.items[target].command == 115   # the yaw; then (past follow's added waypoints) the 20 s loiter
    assert next(it for it in m.items[target:] if it.command in (19, 177)).command == 19
