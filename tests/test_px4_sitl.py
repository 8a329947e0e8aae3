"""Against the real PX4 1.15 SITL (SIH quadrotor, tests/px4_sitl.py): the PX4 rules we rely on, and every
mission we write for PX4 uploaded, verified and downloaded (AMSL and relative frames, DO_ commands, DO_JUMP,
DO_CHANGE_SPEED, through the .plan file as QGC numbers it). One PX4 for the module, at the shipped PX4
mission's launch; skipped where the SITL is absent."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from dataclasses import replace

import pytest

import px4_sitl
from conftest import MISSIONS, REPO
from nica_mission.errors import LinkError
from nica_mission.link import LinkOptions, PymavlinkSession, download, upload
from nica_mission.mission import MissionItem, renumber

pytestmark = pytest.mark.skipif(px4_sitl.px4_root() is None, reason=px4_sitl.MISSING)

WHITE_MOUNTAINS = os.path.join(MISSIONS, "white_mountains.toml")
OPTIONS = LinkOptions(heartbeat_timeout_s=20.0)


@pytest.fixture(scope="module")
def px4_missions(planned_mission):
    """{frame: Mission}: the shipped PX4 mission planned once (conftest.planned), built in the frames PX4 takes."""
    return {frame: planned_mission(WHITE_MOUNTAINS, frame=frame) for frame in ("amsl", "relative")}


@pytest.fixture(scope="module")
def px4(px4_missions):
    """One PX4 at the mission's home (SIH_LOC_H0 = the launch's terrain height); stopped by PID."""
    s = px4_sitl.start_px4(px4_missions["amsl"].home)
    try:
        yield s
    finally:
        s.stop()


def _raw_upload(url, items):
    """Items sent as they are (no PX4 adaptation), to see PX4's own answer."""
    with PymavlinkSession(url, OPTIONS) as session:
        return session.upload_items(renumber(items))


def test_px4_rules_as_measured(px4, px4_missions):
    mission = px4_missions["amsl"]
    with PymavlinkSession(px4.url, OPTIONS) as session:
        assert session.vehicle.autopilot == "px4"
        session.clear()
        assert session.download_items() == []          # an empty mission: MISSION_COUNT 0
    # terrain frame: refused by PX4 itself with UNSUPPORTED_FRAME when the item is requested
    takeoff, wp = (next(it for it in mission.mission_items if it.command == c) for c in (22, 16))
    with pytest.raises(LinkError, match="after item 1: MAV_MISSION_UNSUPPORTED_FRAME"):
        _raw_upload(px4.url, [takeoff, replace(wp, frame=10, z=120.0), wp])
    # RTL / DO_CHANGE_SPEED in a global frame: MAV_MISSION_UNSUPPORTED; the uploader sends them in frame 2
    rtl = MissionItem(0, 0, 20)
    with pytest.raises(LinkError, match="MAV_MISSION_UNSUPPORTED\\b"):
        _raw_upload(px4.url, [takeoff, rtl])
    speed = MissionItem(0, 3, 178, param1=1.0, param2=9.0, param3=-1.0)
    rep = upload(px4.url, replace(mission, items=renumber([takeoff, speed, wp, rtl])), OPTIONS)
    assert rep.verified, rep.differences
    assert [it.frame for it in rep.items] == [0, 2, 0, 2]
    # no home item: seq 0 is the takeoff; the read-back is in frames 5, and download gives 0 again
    with PymavlinkSession(px4.url, OPTIONS) as session:
        back = session.download_items()
    assert [(it.seq, it.frame, it.command) for it in back] == [(0, 5, 22), (1, 2, 178), (2, 5, 16), (3, 2, 20)]
    assert [it.frame for it in download(px4.url, OPTIONS).items] == [0, 2, 0, 2]


def test_px4_normalisations_verify_and_nothing_else(px4, px4_missions):
    """PX4 zeroes the NAV parameters it does not store; verify forgives exactly those."""
    mission = px4_missions["relative"]
    items = list(mission.mission_items)
    t, w = (next(k for k, it in enumerate(items) if it.command == c) for c in (22, 16))
    items[t] = replace(items[t], param1=15.0)                    # takeoff pitch: not stored by PX4
    items[w] = replace(items[w], param3=5.0, param1=2.0)         # pass radius not stored, hold time is
    items[-1] = replace(items[-1], param1=30.0, param2=1.0)      # land abort alt not stored, precision is
    jump = MissionItem(0, 2, 177, param1=float(w), param2=-1.0)  # repeat "forever": a uint16 on PX4
    rep = upload(px4.url, replace(mission, items=renumber([*items[:-1], jump, items[-1]])), OPTIONS)
    assert rep.verified, rep.differences
    with PymavlinkSession(px4.url, OPTIONS) as session:
        back = session.download_items()
    assert (back[t].param1, back[w].param3, back[w].param1, back[-1].param1, back[-1].param2) == (0, 0, 2, 0, 1)
    assert back[-2].param2 == 65535.0
    # a parameter PX4 keeps that comes back different is a difference: a NaN yaw sent as 90 degrees
    from nica_mission.link import compare_items

    sent = list(rep.items)
    sent[w] = replace(sent[w], param4=90.0)
    assert compare_items(sent, back, "px4") == [f"item {w}: param4 90.0 -> nan"]


@pytest.mark.parametrize("frame", ["amsl", "relative"])
def test_every_px4_mission_round_trips_through_px4(px4, px4_missions, frame):
    mission = px4_missions[frame]
    rep = upload(px4.url, mission, OPTIONS, clear=True)
    assert rep.verified, rep.differences
    assert rep.autopilot == "px4" and len(rep.items) == len(mission.items)
    back = download(px4.url, OPTIONS)
    assert [(it.frame, it.command, it.x, it.y, it.z) for it in back.items] == \
        [(it.frame, it.command, it.x, it.y, it.z) for it in mission.items]
    # the home is PX4's HOME_POSITION: where SIH started it, at the launch's terrain height (estimated)
    assert abs(back.home[0] - mission.home[0]) < 1e-5 and abs(back.home[1] - mission.home[1]) < 1e-5
    assert abs(back.home[2] - mission.home[2]) < 3.0, (back.home, mission.home)


def _with_do_commands(mission):
    """``mission`` with another DO_CHANGE_SPEED after the takeoff and a DO_JUMP back to the second waypoint
    before landing; returns it and the jump's target seq."""
    items = list(mission.mission_items)
    t = next(k for k, it in enumerate(items) if it.command == 22)
    speed = MissionItem(0, 2, 178, param1=1.0, param2=12.0, param3=-1.0)
    items = [*items[:t + 1], speed, *items[t + 1:]]
    target = [k for k, it in enumerate(items) if it.command == 16][1]
    jump = MissionItem(0, 2, 177, param1=float(target), param2=1.0)
    return replace(mission, items=renumber([*items[:-1], jump, items[-1]])), target


def test_do_commands_and_do_jump_through_the_plan_file(px4, px4_missions, tmp_path):
    from nica_mission.formats import read_mission, write_mission

    mission, target = _with_do_commands(px4_missions["amsl"])
    path = tmp_path / "with_do.plan"
    write_mission(path, mission)
    listed = json.loads(path.read_text())["mission"]["items"]
    jump = next(it for it in listed if it["command"] == 177)
    # QGC numbers from the planned home: the file names the target by its doJumpId, seq + 1 on PX4
    assert jump["params"][0] == target + 1 == listed[target]["doJumpId"]
    back_from_file = read_mission(path)
    assert next(it for it in back_from_file.items if it.command == 177).param1 == target
    rep = upload(px4.url, back_from_file, OPTIONS, clear=True)
    assert rep.verified, rep.differences
    got = download(px4.url, OPTIONS)
    assert next(it for it in got.items if it.command == 177).param1 == target
    assert [it.param2 for it in got.items if it.command == 178][-1] == 12.0
    # and the downloaded mission written again names the same doJumpId
    again = tmp_path / "downloaded.plan"
    write_mission(again, got)
    listed = json.loads(again.read_text())["mission"]["items"]
    assert next(it for it in listed if it["command"] == 177)["params"][0] == target + 1


def test_cli_upload_of_the_shipped_px4_plan_exits_0(px4, tmp_path):
    """What a user runs: plan the shipped PX4 mission, upload it to PX4 with verification."""
    env = {**os.environ, "PYTHONPATH": REPO}
    run = lambda *a: subprocess.run([sys.executable, "-m", "nica_mission", *a], env=env, capture_output=True,  # noqa: E731
                                    text=True, timeout=120, cwd=tmp_path)
    r = run("plan", WHITE_MOUNTAINS, "-o", "white_mountains.plan")
    assert r.returncode == 0, r.stderr
    r = run("upload", "white_mountains.plan", "--connect", px4_sitl.GCS_URL)
    assert r.returncode == 0, r.stderr
    n = len(json.loads((tmp_path / "white_mountains.plan").read_text())["mission"]["items"])
    assert "(px4) in " in r.stdout and f"verified {n} items" in r.stdout, r.stdout
    r = run("download", "--connect", px4_sitl.GCS_URL, "-o", "back.plan")
    assert r.returncode == 0, r.stderr
    back = json.loads((tmp_path / "back.plan").read_text())["mission"]
    assert back["firmwareType"] == 12 and len(back["items"]) == n
    assert {it["frame"] for it in back["items"]} == {0, 2}     # the DO_CHANGE_SPEED in frame 2
    # an empty mission (PX4: MISSION_COUNT 0) is said so, and nothing is written
    with PymavlinkSession(px4.url, OPTIONS) as session:
        session.clear()
    r = run("download", "--connect", px4_sitl.GCS_URL, "-o", "empty.plan")
    assert r.returncode == 1 and "holds no mission" in r.stderr, r.stderr
    assert not (tmp_path / "empty.plan").exists()
