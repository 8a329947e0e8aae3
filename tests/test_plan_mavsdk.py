"""Our .plan files load in MAVSDK's own QGC plan importer with the same items.

``MissionRaw.import_qgroundcontrol_mission`` is an independent .plan parser (MAVSDK C++). It needs a System,
made offline here: a ``raw://`` connection fed one HEARTBEAT packed with pymavlink (MAVLINK.md).
"""

from __future__ import annotations

import os
import time

import pytest

from nica_mission.formats import write_mission

# MAV_FRAME_GLOBAL_INT (5) is MAVSDK's frame for the planned home it inserts; it means the same as GLOBAL (0).
_TWIN = {5: 0, 6: 3, 11: 10}


@pytest.fixture
def offline_system():
    """``offline_system(autopilot_code)`` -> a mavsdk System (sysid 1) that has only heard one HEARTBEAT."""
    os.environ["MAVLINK20"] = "1"
    from mavsdk import ComponentType, Configuration, Mavsdk, log_subscribe
    from pymavlink import mavutil

    mavutil.set_dialect("ardupilotmega")
    log_subscribe(lambda *a: True)
    made = []

    def make(autopilot_code: int):
        m = Mavsdk(Configuration.create_with_component_type(ComponentType.GROUND_STATION))
        made.append(m)
        assert int(m.add_any_connection("raw://")) == 0
        packer = mavutil.mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
        m.pass_received_raw_bytes(bytes(packer.heartbeat_encode(2, autopilot_code, 0, 0, 4).pack(packer)))
        deadline = time.monotonic() + 5
        while not m.get_systems() and time.monotonic() < deadline:
            time.sleep(0.01)
        systems = m.get_systems()
        assert systems, "mavsdk did not make a System from the HEARTBEAT"
        return systems[0]

    yield make
    for m in made:
        m.destroy()


def _assert_same(ours, theirs):
    assert len(theirs) == len(ours)
    for a, b in zip(ours, theirs):
        assert b.command == a.command, a.seq
        assert _TWIN.get(b.frame, b.frame) == _TWIN.get(a.frame, a.frame), a.seq
        assert abs(b.x - a.x) <= 1 and abs(b.y - a.y) <= 1, a.seq      # 1e-7 degree
        assert abs(b.z - a.z) <= 0.01, a.seq                            # 1 cm


@pytest.mark.parametrize("autopilot", ["ardupilot", "px4"])
def test_mavsdk_imports_our_plan_with_the_same_items(offline_system, default_mission, make_mission, tmp_path,
                                                      autopilot):
    from mavsdk.plugins.mission_raw import MissionRaw

    if autopilot == "ardupilot":
        mission, code = default_mission, 3
    else:
        mission, code = make_mission(40, autopilot="px4", frame="amsl"), 12
    path = tmp_path / "m.plan"
    write_mission(path, mission)
    imported = MissionRaw(offline_system(code)).import_qgroundcontrol_mission(str(path))
    # For ArduPilot MAVSDK inserts plannedHomePosition as item 0, as our Mission holds it.
    _assert_same(mission.items, imported.mission_items)
    assert not imported.geofence_items and not imported.rally_items


def _shipped_specs():
    from conftest import shipped_specs

    return shipped_specs()


@pytest.mark.parametrize("spec_path", _shipped_specs(), ids=os.path.basename)
def test_every_shipped_spec_plan_loads_in_mavsdk(offline_system, spec_path, tmp_path, capsys):
    """Each shipped spec's .plan, as `nica-mission plan` writes it, imports with the same items."""
    from mavsdk.plugins.mission_raw import MissionRaw

    from nica_mission.cli import main
    from nica_mission.formats import read_mission
    from nica_mission.spec import load_spec

    out = tmp_path / "m.plan"
    assert main(["plan", spec_path, "-o", str(out), "--json"]) == 0
    capsys.readouterr()
    spec = load_spec(spec_path)
    code = {"ardupilot": 3, "px4": 12}[spec.output.autopilot]
    ours = read_mission(out)
    imported = MissionRaw(offline_system(code)).import_qgroundcontrol_mission(str(out))
    _assert_same(ours.items, imported.mission_items)
    positioned = [it for it in ours.mission_items if it.command != 178]   # DO_CHANGE_SPEED is in frame 2
    assert {it.frame for it in positioned} == {{"terrain": 10, "amsl": 0, "relative": 3}[spec.output.frame]}
