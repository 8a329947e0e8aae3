"""Mission file readers and writers: exact round trips, QGC-made input, one-line errors, `convert`."""

from __future__ import annotations

import json
import math
import os
from dataclasses import replace

import pytest

from conftest import items_equal
from nica_mission.cli import main
from nica_mission.errors import FormatError
from nica_mission.formats import read_mission, write_mission
from nica_mission.formats.plan import dumps_plan, loads_plan, read_plan
from nica_mission.formats.wpl import dumps_wpl, loads_wpl


# ----- round trips ----------------------------------------------------------------------------------------
def test_plan_round_trip_default_mission_is_equal(default_mission, tmp_path):
    path = tmp_path / f"{default_mission.name}.plan"
    write_mission(path, default_mission)
    back = read_mission(path)
    assert back == default_mission  # name comes from the file name; NaN params compare equal
    assert back.items[0].command == 16 and back.items[0].frame == 0  # ArduPilot home at seq 0
    assert dumps_plan(back) == path.read_text()


@pytest.mark.parametrize("autopilot,frame", [("ardupilot", "terrain"), ("ardupilot", "relative"),
                                             ("px4", "amsl"), ("px4", "relative")])
def test_plan_and_wpl_round_trips_are_exact(make_mission, tmp_path, autopilot, frame):
    m = make_mission(40, autopilot=autopilot, frame=frame)
    p = tmp_path / "synthetic.plan"
    write_mission(p, m)
    assert read_mission(p) == m
    w = tmp_path / "synthetic.waypoints"
    write_mission(w, m)
    back = read_mission(w, autopilot=autopilot)
    assert back.items == m.items and back.home == m.home and back.autopilot == autopilot
    # and the whole chain .plan -> .waypoints -> .plan gives the same file, speeds aside (WPL has none)
    w2p = tmp_path / "again.plan"
    write_mission(w2p, replace(back, cruise_speed_mps=m.cruise_speed_mps, hover_speed_mps=m.hover_speed_mps))
    assert w2p.read_text() == p.read_text()


def test_wpl_writes_8_decimals_and_home_line(make_mission):
    m = make_mission(3, autopilot="px4", frame="amsl")
    lines = dumps_wpl(m).splitlines()
    assert lines[0] == "QGC WPL 110"
    assert len(lines) == 1 + 1 + len(m.items)  # header, home line, items
    home = lines[1].split("\t")
    assert home[:4] == ["0", "1", "0", "16"] and home[8] == "35.80000000"
    lat = lines[3].split("\t")[8]
    assert len(lat.split(".")[1]) == 8
    assert round(float(lat) * 1e7) == m.items[1].x


def test_wpl_reads_mission_planner_style_file():
    text = ("QGC WPL 110\r\n0\t1\t0\t16\t0\t0\t0\t0\t-35.363262\t149.165237\t584.090000\t1\r\n"
            "1 0 3 22 0 0 0 0 -35.3632621 149.1652374 20.000000 1\r\n"
            "2\t0\t3\t16\t0.000000\t0.000000\t0.000000\t0.000000\t-35.36\t149.16\t100\t1\r\n\r\n")
    m = loads_wpl(text)
    assert m.autopilot == "ardupilot" and len(m.items) == 3
    assert m.home == (-35.363262, 149.165237, 584.09)
    assert (m.items[1].x, m.items[1].y, m.items[1].z) == (-353632621, 1491652374, 20.0)
    assert [it.current for it in m.items] == [1, 0, 0]


QGC_PX4_PLAN = {
    "fileType": "Plan", "groundStation": "QGroundControl", "version": 1,
    "geoFence": {"circles": [], "polygons": [], "version": 2},
    "rallyPoints": {"points": [], "version": 2},
    "mission": {
        "cruiseSpeed": 15, "firmwareType": 12, "globalPlanAltitudeMode": 1, "hoverSpeed": 5,
        "plannedHomePosition": [47.3977419, 8.5455938, 488.1], "vehicleType": 2, "version": 2,
        "items": [
            {"AMSLAltAboveTerrain": None, "Altitude": 50, "AltitudeMode": 1, "autoContinue": True, "command": 22,
             "doJumpId": 1, "frame": 3, "params": [15, 0, 0, None, 47.3977419, 8.5455938, 50],
             "type": "SimpleItem"},
            {"autoContinue": True, "command": 178, "doJumpId": 2, "frame": 2,
             "params": [1, 8.5, -1, 0, 0, 0, 0], "type": "SimpleItem"},
            {"AMSLAltAboveTerrain": 612.34, "Altitude": 612.34, "AltitudeMode": 3, "autoContinue": True,
             "command": 16, "doJumpId": 3, "frame": 0,
             "params": [0, 0, 0, None, 47.3990123, 8.5471234, 612.34], "type": "SimpleItem"},
            {"autoContinue": False, "command": 20, "doJumpId": 4, "frame": 2,
             "params": [0, 0, 0, 0, None, None, None], "type": "SimpleItem"},
        ],
    },
}


def test_reads_qgc_made_px4_plan():
    m = loads_plan(json.dumps(QGC_PX4_PLAN))
    assert m.autopilot == "px4" and m.vehicle_type == "multirotor" and m.cruise_speed_mps == 15
    assert [it.command for it in m.items] == [22, 178, 16, 20]  # no home item for PX4
    assert [it.seq for it in m.items] == [0, 1, 2, 3] and m.items[0].current == 1
    assert m.items[0].z == 50 and m.items[0].frame == 3 and math.isnan(m.items[0].param4)
    assert m.items[1].frame == 2 and m.items[1].param2 == 8.5
    assert (m.items[2].x, m.items[2].y, m.items[2].z) == (473990123, 85471234, 612.34)
    assert m.items[3].autocontinue == 0 and m.items[3].x == 0 and math.isnan(m.items[3].z)


def test_plan_file_name_is_mission_name(tmp_path):
    p = tmp_path / "qgc_made.plan"
    p.write_text(json.dumps(QGC_PX4_PLAN))
    assert read_plan(p).name == "qgc_made"


# ----- errors ---------------------------------------------------------------------------------------------
def _plan_with(**changes):
    doc = json.loads(json.dumps(QGC_PX4_PLAN))
    for path, value in changes.items():
        *parents, last = path.split("__")
        obj = doc
        for key in parents:
            obj = obj[int(key)] if key.isdigit() else obj[key]
        if value is _DELETE:
            del obj[int(last) if last.isdigit() else last]
        else:
            obj[int(last) if last.isdigit() else last] = value
    return json.dumps(doc)


_DELETE = object()
_GOOD = json.dumps(QGC_PX4_PLAN, indent=2)



# DO_DIGICAM_CONTROL (203): param5 is the shooting command, param6 the command id (MAV_CMD in common.xml).
_DIGICAM_PLAN = _plan_with(mission__items__3={"autoContinue": True, "command": 203, "doJumpId": 4, "frame": 2,
                                              "params": [0, 0, 0, 0, 1, 4000, 0], "type": "SimpleItem"})


def test_frame_2_param5_param6_travel_unscaled_through_plan_and_wpl(tmp_path):
    """MAV_FRAME_MISSION items carry plain numbers in MISSION_ITEM_INT x/y (QGC PlanManager, MAVSDK
    mission_import.cpp, ArduPilot AP_Mission): 1 stays 1, and 4000 (> 214.7, once refused) fits."""
    m = loads_plan(_DIGICAM_PLAN)
    cam = m.items[3]
    assert (cam.frame, cam.command, cam.x, cam.y) == (2, 203, 1, 4000)
    assert json.loads(dumps_plan(m))["mission"]["items"][3]["params"][4:6] == [1, 4000]
    path = tmp_path / "cam.waypoints"
    write_mission(path, replace(m, autopilot="ardupilot", items=(m.items[0], *m.items)))
    line = [ln for ln in path.read_text().splitlines() if "\t203\t" in ln][0].split("\t")
    assert line[8:10] == ["1.0", "4000.0"]
    back = read_mission(path)
    assert (back.items[4].x, back.items[4].y) == (1, 4000)


def test_frame_2_fractional_param5_is_refused():
    with pytest.raises(FormatError, match=r"mission item 4: param5 0\.5 in frame 2 \(MISSION\) travels unscaled"):
        loads_plan(_DIGICAM_PLAN.replace('"params": [0, 0, 0, 0, 1, 4000, 0]', '"params": [0, 0, 0, 0, 0.5, 4000, 0]'))

PLAN_ERRORS = [
    ("truncated", _GOOD[: len(_GOOD) // 2], "truncated JSON"),
    ("garbage", "{\"fileType\": \"Plan\",, }", "not valid JSON"),
    ("empty", "", "empty file"),
    ("nan literal", _GOOD.replace('"Altitude": 50', '"Altitude": NaN'), "NaN"),
    ("infinity literal", _GOOD.replace('"Altitude": 50', '"Altitude": Infinity'), "Infinity"),
    ("not an object", "[1, 2]", "not a JSON object"),
    ("wrong fileType", _plan_with(fileType="GeoFence"), "fileType is \"GeoFence\""),
    ("no fileType", _plan_with(fileType=_DELETE), "fileType is null"),
    ("wrong version", _plan_with(version=2), "unsupported version 2"),
    ("no mission", _plan_with(mission=_DELETE), "missing field mission"),
    ("no items", _plan_with(mission__items=_DELETE), "missing field mission.items"),
    ("no home", _plan_with(mission__plannedHomePosition=_DELETE), "missing field mission.plannedHomePosition"),
    ("short home", _plan_with(mission__plannedHomePosition=[47.0, 8.0]), "plannedHomePosition must be"),
    ("home lat", _plan_with(mission__plannedHomePosition=[95.0, 8.0, 400]), "latitude 95 is outside"),
    ("firmware", _plan_with(mission__firmwareType=7), "firmwareType 7 is not supported"),
    ("vehicle", _plan_with(mission__vehicleType=12), "vehicleType 12 is not supported"),
    ("lat 91", _plan_with(mission__items__2__params__4=91), "mission item 3: latitude 91 is outside"),
    ("lon 181", _plan_with(mission__items__2__params__5=181), "mission item 3: longitude 181 is outside"),
    ("lat null", _plan_with(mission__items__2__params__4=None), "mission item 3: latitude is missing"),
    ("unknown frame", _plan_with(mission__items__0__frame=42), "mission item 1: unknown or unsupported frame 42"),
    ("local frame", _plan_with(mission__items__0__frame=1), "unsupported frame 1"),
    ("frame string", _plan_with(mission__items__0__frame="3"), "frame must be an integer"),
    ("no command", _plan_with(mission__items__0__command=_DELETE), "mission item 1: missing field command"),
    ("command range", _plan_with(mission__items__0__command=70000), "command 70000 is out of range"),
    ("params short", _plan_with(mission__items__0__params=[0, 0, 0]), "params must be a list of 7"),
    ("param text", _plan_with(mission__items__0__params__0="x"), "param1 must be a number, not 'x'"),
    ("huge number", _GOOD.replace('"Altitude": 50', '"Altitude": 50').replace("488.1", "1e999"),
     "altitude is infinite"),
    ("autocontinue", _plan_with(mission__items__0__autoContinue=1), "autoContinue must be true or false"),
    ("survey without items", _plan_with(mission__items__1={"type": "ComplexItem", "complexItemType": "survey"}),
     "mission item 2: Survey complex item holds no generated items (TransectStyleComplexItem.Items)"),
    ("structure scan", _plan_with(mission__items__1={"type": "ComplexItem", "complexItemType": "StructureScan"}),
     "mission item 2: complex item 'StructureScan' cannot be read: QGC stores no items for a structure scan"),
    ("item type", _plan_with(mission__items__1={"type": "Waypoint"}), "unsupported item type \"Waypoint\""),
    ("fence of two vertices", _plan_with(geoFence__polygons=[{"polygon": [[1, 2], [3, 4]], "inclusion": True}]),
     "geoFence polygon 1: has 2 vertices; a fence polygon needs at least 3"),
    ("fence circle radius", _plan_with(geoFence__circles=[{"circle": {"center": [1, 2], "radius": 0},
                                                           "inclusion": False}]),
     "geoFence circle 1: radius 0 m must be positive"),
    ("rally short", _plan_with(rallyPoints__points=[[47.0, 8.0]]),
     "rally point 1: must be [latitude, longitude, altitude above home]"),
]



_GOOD_WPL = "QGC WPL 110\n0\t1\t0\t16\t0\t0\t0\t0\t35.8\t51.5\t1600\t1\n1\t0\t10\t22\t0\t0\t0\tnan\t35.8\t51.5\t50\t1\n"
WPL_ERRORS = [
    ("header", _GOOD_WPL.replace("110", "100"), "not a QGC WPL 110 file"),
    ("empty", "", "not a QGC WPL 110 file"),
    ("only header", "QGC WPL 110\n", "no items"),
    ("fields", _GOOD_WPL.replace("\t1\n1\t", "\n1\t", 1), "line 2: expected 12 fields (tab- or space-separated), found 11"),
    ("index text", _GOOD_WPL.replace("\n1\t0", "\nx\t0"), "line 3: index 'x' is not an integer"),
    ("fence in a mission", _GOOD_WPL + "2\t0\t0\t5001\t3\t0\t0\t0\t35.8\t51.5\t0\t1\n",
     "item 2 is a fence item (command 5001) in a mission file"),
    ("lat 91", _GOOD_WPL.replace("35.8\t51.5\t50", "91\t51.5\t50"), "line 3: latitude 91 is outside"),
    ("lon 181", _GOOD_WPL.replace("35.8\t51.5\t50", "35.8\t181\t50"), "line 3: longitude 181 is outside"),
    ("frame", _GOOD_WPL.replace("\t10\t22", "\t42\t22"), "line 3: unknown or unsupported frame 42"),
    ("number", _GOOD_WPL.replace("\t50\t", "\tfifty\t"), "altitude 'fifty' is not a number"),
    ("inf", _GOOD_WPL.replace("\t50\t", "\tinf\t"), "altitude is infinite"),
    ("lat nan", _GOOD_WPL.replace("35.8\t51.5\t50", "nan\t51.5\t50"), "latitude is missing"),
    ("autocontinue", _GOOD_WPL.replace("50\t1\n", "50\t2\n"), "autocontinue 2 is out of range"),
]


_FORMAT_ERRORS = [(".plan", *e) for e in PLAN_ERRORS] + [(".waypoints", *e) for e in WPL_ERRORS]


@pytest.mark.parametrize("ext,label,text,expected", _FORMAT_ERRORS, ids=[e[0] + ":" + e[1] for e in _FORMAT_ERRORS])
def test_format_errors_are_one_line_naming_the_problem(tmp_path, ext, label, text, expected):
    p = tmp_path / f"bad{ext}"
    p.write_text(text)
    with pytest.raises(FormatError) as exc:
        read_mission(p)
    msg = str(exc.value)
    assert "\n" not in msg and msg.startswith(str(p) + ": ")
    assert expected in msg


def test_unknown_extension_and_missing_file(tmp_path, make_mission):
    with pytest.raises(FormatError, match=r"cannot write a \.kmz mission file \(known: \.plan"):
        write_mission(tmp_path / "m.kmz", make_mission(2))
    with pytest.raises(FormatError, match="cannot read"):
        read_mission(tmp_path / "missing.plan")


# ----- convert --------------------------------------------------------------------------------------------
def test_convert_plan_to_waypoints_and_back(default_mission, tmp_path, capsys):
    src = tmp_path / "north_tehran.plan"
    write_mission(src, default_mission)
    wpl = tmp_path / "north_tehran.waypoints"
    assert main(["convert", str(src), str(wpl)]) == 0
    assert f"{len(default_mission.mission_items)} items (ardupilot)" in capsys.readouterr().out
    back = tmp_path / "back.plan"
    assert main(["convert", str(wpl), str(back)]) == 0
    m = read_mission(back)
    assert items_equal(m.items, default_mission.items) and m.home == default_mission.home


def test_convert_errors_exit_2_and_write_nothing(tmp_path, capsys):
    bad = tmp_path / "bad.plan"
    bad.write_text(_GOOD[:100])
    out = tmp_path / "out.waypoints"
    assert main(["convert", str(bad), str(out)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "truncated JSON" in err and "Traceback" not in err
    assert not out.exists() and not [f for f in os.listdir(tmp_path) if f.startswith(".nica-")]
    good = tmp_path / "good.plan"
    good.write_text(_GOOD)
    assert main(["convert", str(good), str(tmp_path / "x.kml2")]) == 2
    assert main(["convert", str(good), str(tmp_path / "nofolder" / "x.plan")]) == 2
    assert main(["convert", str(good), str(good)]) == 2
    assert "would overwrite" in capsys.readouterr().err
