"""The PX4 rules measured on PX4 1.15 SITL (README "PX4 rules"), checked without a vehicle: what verify
forgives and what it does not, what is sent in frame 2, and DO_JUMP numbering in .plan and .waypoints files
(QGC counts the planned home as item 0; PX4's mission has no home item). test_px4_sitl.py checks the same
rules against PX4 itself."""

from __future__ import annotations

import copy
import json
from dataclasses import replace

import pytest

from nica_mission.errors import FormatError
from nica_mission.formats.plan import dumps_plan, loads_plan
from nica_mission.formats.wpl import dumps_wpl, loads_wpl
from nica_mission.link import compare_items, items_for_autopilot, mission_from_items
from nica_mission.mission import MissionItem, renumber
from conftest import items_equal
from test_formats import QGC_PX4_PLAN

def _px4_readback(items):
    """What PX4 1.15 returns for ``items`` (measured): frames 0/3 as 5/6, unstored NAV params as 0."""
    kept = {16: (1, 2, 4), 22: (4,), 21: (2, 4)}
    out = []
    for it in items:
        p = list(it.params)
        if it.command in kept:
            p = [v if i + 1 in kept[it.command] else 0.0 for i, v in enumerate(p)]
        out.append(replace(it, frame={0: 5, 3: 6}.get(it.frame, it.frame), param1=p[0], param2=p[1],
                           param3=p[2], param4=p[3]))
    return out


def test_px4_readback_verifies(make_mission):
    m = make_mission(6, autopilot="px4", frame="relative")
    items = list(m.items)
    items[0] = replace(items[0], param1=15.0)       # takeoff pitch: PX4 keeps only yaw for a takeoff
    items[2] = replace(items[2], param3=-3.0)       # pass-by radius: not stored for a waypoint
    sent = renumber(items)
    assert compare_items(sent, _px4_readback(sent), "px4") == []


def test_px4_differences_stay_differences(make_mission):
    sent = make_mission(3, autopilot="px4", frame="amsl").items
    back = _px4_readback(sent)
    changed = [back[0], replace(back[1], frame=6), *back[2:]]
    assert compare_items(sent, changed, "px4") == ["item 1: frame 0 -> 6"]
    bad = list(back)
    bad[1] = replace(bad[1], param1=3.0)            # hold time is kept by PX4: a change is a difference
    bad[2] = replace(bad[2], z=bad[2].z + 0.01)     # PX4 keeps float32 altitudes exactly
    assert compare_items(sent, bad, "px4") == ["item 1: param1 0.0 -> 3.0", f"item 2: z {sent[2].z!r} -> "
                                                                           f"{bad[2].z!r}"]
    # ArduPilot's normalisations are not PX4's: frame 5 back for 0 is ArduPilot's difference
    assert compare_items(sent, back, "ardupilot")


def test_do_jump_repeat_minus_one_reads_65535_and_nothing_else():
    jump = MissionItem(0, 2, 177, param1=1.0, param2=-1.0)
    assert compare_items([jump], [replace(jump, param2=65535.0)], "px4") == []
    assert compare_items([jump], [replace(jump, param2=65534.0)], "px4")
    speed = MissionItem(0, 2, 178, param1=1.0, param2=9.0, param3=-1.0)
    assert compare_items([speed], [replace(speed, param3=0.0)], "px4")    # frame-2 items come back as sent


def test_rtl_jump_and_speed_go_to_px4_in_frame_2(make_mission):
    m = make_mission(2, autopilot="px4", frame="amsl")
    extra = [MissionItem(0, 3, 178, param1=1.0, param2=9.0, param3=-1.0), MissionItem(0, 0, 177, param1=1.0,
                                                                                     param2=1.0),
             MissionItem(0, 0, 20)]
    m = replace(m, items=renumber([*m.items[:-1], *extra, m.items[-1]]))
    sent = items_for_autopilot(m, "px4")
    assert [it.frame for it in sent] == [0, 0, 0, 2, 2, 2, 0]
    assert [it.frame for it in items_for_autopilot(m, "ardupilot")][4:7] == [3, 0, 0]  # ArduPilot: as given


def test_px4_download_gives_frames_0_and_3(make_mission):
    sent = make_mission(2, autopilot="px4", frame="relative").items
    back = mission_from_items(_px4_readback(sent), "px4")
    assert [it.frame for it in back.items] == [3] * len(sent)


def _jump_mission(make_mission, autopilot):
    m = make_mission(4, autopilot=autopilot, frame="relative")
    items = list(m.items)
    target = 2 if autopilot == "px4" else 3          # the second waypoint
    jump = MissionItem(0, 2, 177, param1=float(target), param2=2.0)
    return replace(m, items=renumber([*items[:-1], jump, items[-1]])), target


@pytest.mark.parametrize("autopilot", ["px4", "ardupilot"])
def test_do_jump_in_a_plan_names_the_targets_doJumpId(make_mission, autopilot):
    m, target = _jump_mission(make_mission, autopilot)
    doc = json.loads(dumps_plan(m))
    listed = doc["mission"]["items"]
    jump = next(it for it in listed if it["command"] == 177)
    target_entry = listed[target - (1 if autopilot == "ardupilot" else 0)]
    assert jump["params"][0] == target_entry["doJumpId"] == target + (1 if autopilot == "px4" else 0)
    back = loads_plan(json.dumps(doc))
    assert next(it for it in back.items if it.command == 177).param1 == target


def test_do_jump_in_a_qgc_plan_resolves_its_doJumpId():
    doc = copy.deepcopy(QGC_PX4_PLAN)
    items = doc["mission"]["items"]
    for k, it in enumerate(items):
        it["doJumpId"] = 10 + k                           # QGC's ids need not be 1..N
    items.insert(3, {"autoContinue": True, "command": 177, "doJumpId": 20, "frame": 2,
                     "params": [12, 3, 0, 0, 0, 0, 0], "type": "SimpleItem"})
    m = loads_plan(json.dumps(doc))
    assert m.items[3].command == 177 and m.items[3].param1 == 2.0   # doJumpId 12 is the third item: seq 2
    items[3]["params"][0] = 99                            # no item has it: kept by position, for validate
    assert loads_plan(json.dumps(doc)).items[3].param1 == 98.0
    items[3]["params"][0] = 11.5
    with pytest.raises(FormatError, match="DO_JUMP target 11.5 is not a whole number"):
        loads_plan(json.dumps(doc))


def test_do_jump_in_a_waypoints_file_counts_line_0_as_home(make_mission):
    m, target = _jump_mission(make_mission, "px4")
    text = dumps_wpl(m)
    jump_line = next(line for line in text.splitlines() if line.split("\t")[3:4] == ["177"])
    assert float(jump_line.split("\t")[4]) == target + 1       # line numbers: home is line 0
    back = loads_wpl(text, autopilot="px4")
    assert next(it for it in back.items if it.command == 177).param1 == target
    a, _ = _jump_mission(make_mission, "ardupilot")       # ArduPilot's seq is its line number already
    assert items_equal(loads_wpl(dumps_wpl(a)).items, a.items)


def test_px4_adapter_refuses_a_vehicle_without_sih_parameters(fake_vehicle):
    from nica_mission.link import LinkOptions, PymavlinkSession
    from nica_mission.rehearse import NotASimulator
    from nica_mission.rehearse.px4 import Px4Sih

    v = fake_vehicle()   # answers no parameter
    with PymavlinkSession(v.url, LinkOptions(heartbeat_timeout_s=5.0)) as session:
        with pytest.raises(NotASimulator, match="no SIH_ parameters"):
            Px4Sih().check_simulator(session.link, session.vehicle)


def test_px4_flight_ends_at_the_landing_stations_height():
    """SIH's ground is flat at home: over a higher landing station the touchdown is where the vehicle reaches
    the station's terrain height while landing, not SIH's ground below it."""
    from types import SimpleNamespace

    import numpy as np

    from nica_mission.rehearse.px4 import Px4Sih

    terrain = SimpleNamespace(height_at_latlon=lambda lat, lon: 600.0)
    land = MissionItem(5, 0, 21, x=442570000, y=-712530000, z=600.0)
    t = np.arange(10) * 1000
    alt = np.array([700, 690, 660, 630, 605, 600.4, 590, 560, 520, 507.0])
    track = SimpleNamespace(time_boot_ms=t, alt_amsl_m=alt, seq=np.array([4, 4] + [5] * 8))
    assert Px4Sih().touchdown_ms(track, land, 5, terrain, end_ms=9000) == 5000
    low = SimpleNamespace(height_at_latlon=lambda lat, lon: 480.0)   # below SIH's ground: it lands there
    assert Px4Sih().touchdown_ms(track, land, 5, low, end_ms=9000) == 9000
