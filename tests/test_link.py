"""Mission upload, download and verification over MAVLink, on 127.0.0.1 only.

The vehicle is mavsdk 4's MissionRawServer (MAVLINK.md) on the happy paths and a small pymavlink vehicle
(:class:`conftest.FakeVehicle`) where an error or an ArduPilot behaviour has to be injected.
"""

from __future__ import annotations

import math
import struct
import time

import pytest

from conftest import LossyRelay, MissionServer, set_mavsdk_timeout
from nica_mission.cli import main
from nica_mission.errors import LinkError, MissionError
from nica_mission.formats import read_mission, write_mission
from nica_mission.link import (LinkOptions, compare_items, download, items_for_autopilot, parse_connection,
                               signing_key_bytes, upload)
from nica_mission.link import mavsdk_url
from nica_mission.mavlink import MAV_CMD_NAV_WAYPOINT
from nica_mission.mission import Mission, MissionItem, deg_e7, renumber

BACKENDS = ["pymavlink", "mavsdk"]
FAST = LinkOptions(heartbeat_timeout_s=5.0)


def f32(v):
    return struct.unpack("<f", struct.pack("<f", v))[0]


def assert_server_has(server: MissionServer, items):
    """The last mission MissionRawServer received is exactly ``items`` (floats as the float32 they travel as)."""
    assert server.wait_missions(1)
    result, got = server.missions[-1]
    assert result.name == "SUCCESS"
    assert len(got) == len(items)
    for g, it in zip(got, items):
        assert (g.seq, g.frame, g.command, g.current, g.autocontinue, g.x, g.y, g.mission_type) == \
               (it.seq, it.frame, it.command, it.current, it.autocontinue, it.x, it.y, it.mission_type)
        for name in ("param1", "param2", "param3", "param4", "z"):
            a, b = getattr(g, name), f32(getattr(it, name))
            assert a == b or (math.isnan(a) and math.isnan(b)), (it.seq, name, a, b)


def one_item_mission():
    wp = MissionItem(0, 3, MAV_CMD_NAV_WAYPOINT, x=deg_e7(35.8123457), y=deg_e7(51.4987651), z=123.456)
    return Mission(items=renumber([wp]), home=(35.8, 51.5, 1600.0), autopilot="px4")


# ----- happy paths against MissionRawServer -------------------------------------------------------------
@pytest.mark.parametrize("backend", BACKENDS)
@pytest.mark.parametrize("kind", ["default", "700", "1"])
def test_upload_and_verify(mission_server, default_mission, make_mission, backend, kind):
    mission = {"default": default_mission, "700": make_mission(697), "1": one_item_mission()}[kind]
    notes = []
    t0 = time.monotonic()
    report = upload(mission_server.url, mission, FAST, backend=backend, notify=notes.append)
    assert time.monotonic() - t0 < 10
    assert report.verified is True and report.differences == []
    expected = items_for_autopilot(mission, mission.autopilot)
    assert report.items == expected
    assert len(expected) == {"default": len(default_mission.items), "700": 700, "1": 1}[kind]
    assert_server_has(mission_server, expected)
    # MissionRawServer announces MAV_AUTOPILOT_GENERIC: the mission file's autopilot decides, and we say so
    assert any("from the mission file" in n for n in notes)


@pytest.mark.parametrize("backend", BACKENDS)
def test_clear_then_upload_and_download(mission_server, make_mission, tmp_path, backend):
    mission = make_mission(30, autopilot="px4", frame="amsl")
    report = upload(mission_server.url, mission, FAST, backend=backend, clear=True)
    assert report.verified
    assert mission_server.wait_clears(1) and mission_server.clears == 1
    got = download(mission_server.url, LinkOptions(heartbeat_timeout_s=5.0, autopilot="px4"), backend=backend)
    assert got.autopilot == "px4"
    assert not compare_items(mission.items, got.items, "px4")
    out = tmp_path / "onboard.waypoints"
    write_mission(out, got)
    again = read_mission(out, autopilot="px4")
    assert [(i.x, i.y, i.command) for i in again.items] == [(i.x, i.y, i.command) for i in mission.items]


def test_cli_upload_and_download(mission_server, default_mission, tmp_path, capsys):
    plan = tmp_path / "north_tehran.plan"
    write_mission(plan, default_mission)
    args = ["--connect", mission_server.url, "--heartbeat-timeout", "5"]
    assert main(["upload", str(plan), *args]) == 0
    out = capsys.readouterr().out
    assert f"verified {len(default_mission.items)} items" in out
    onboard = tmp_path / "onboard.plan"
    assert main(["download", *args, "--autopilot", "ardupilot", "-o", str(onboard)]) == 0
    back = read_mission(onboard)
    assert back.items[1:] == default_mission.items[1:]
    assert main(["upload", str(plan), *args, "--backend", "mavsdk", "--no-verify"]) == 0
    assert "not verified" in capsys.readouterr().out


def test_lossy_link_small(default_mission, make_mission):
    """20 % of datagrams lost each way (seeded relay): uploads still succeed and verify.

    MissionRawServer gives up a transfer after 5 tries of one item (MAVSDK's fixed count), which a 100-item
    transfer meets about every other time at this loss rate: the uploader restarts. The full 100 x 100 run
    is ``benchmarks/lossy_link.py``; here a few short uploads with the vehicle's timeout at 50 ms.
    """
    server = MissionServer()
    set_mavsdk_timeout(server.mavsdk, 0.05)
    relay = LossyRelay(server.port, drop=0.2, seed=4)
    options = LinkOptions(heartbeat_timeout_s=10.0, ack_timeout_s=0.015, retries=40, restarts=20)
    try:
        from nica_mission.link import open_session

        mission = make_mission(27)
        with open_session(relay.url, options) as session:
            for _ in range(3):
                report = upload(None, mission, options, session=session)
                assert report.verified, report.differences
        assert relay.dropped["up"] > 0 and relay.dropped["down"] > 0
    finally:
        relay.close()
        server.close()


# ----- failures -----------------------------------------------------------------------------------------
@pytest.mark.parametrize("backend", BACKENDS)
def test_silent_vehicle_times_out_clearly(backend, make_mission):
    import socket

    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as mute:  # receives, never answers
        mute.bind(("127.0.0.1", 0))
        port = mute.getsockname()[1]
        t0 = time.monotonic()
        with pytest.raises(LinkError) as exc:
            upload(f"udpout:127.0.0.1:{port}", make_mission(3), LinkOptions(heartbeat_timeout_s=1.0),
                   backend=backend)
        elapsed = time.monotonic() - t0
    assert 1.0 <= elapsed < 4.0
    msg = str(exc.value)
    assert "no HEARTBEAT from a vehicle" in msg and "within 1 s" in msg and f"127.0.0.1:{port}" in msg


@pytest.mark.parametrize("backend", BACKENDS)
def test_wrong_target_system_names_it(mission_server, make_mission, backend):
    t0 = time.monotonic()
    with pytest.raises(LinkError) as exc:
        upload(mission_server.url, make_mission(3), LinkOptions(heartbeat_timeout_s=1.5, target_system=42),
               backend=backend)
    assert time.monotonic() - t0 < 5.0
    assert "system 42" in str(exc.value) and "heard system 1" in str(exc.value)
    assert not mission_server.missions


@pytest.mark.parametrize("code,name", [(2, "MAV_MISSION_UNSUPPORTED_FRAME"), (14, "MAV_MISSION_DENIED"),
                                       (10, "MAV_MISSION_INVALID_PARAM5_X")])
def test_error_ack_is_named(fake_vehicle, make_mission, code, name):
    v = fake_vehicle(autopilot=12, on_count=lambda n, attempt: code)
    with pytest.raises(LinkError) as exc:
        upload(v.url, make_mission(3, autopilot="px4", frame="amsl"), FAST)
    assert name in str(exc.value) and "system 1 rejected the mission" in str(exc.value)


def test_error_ack_is_named_by_mavsdk_backend(fake_vehicle, make_mission):
    v = fake_vehicle(autopilot=12, on_count=lambda n, attempt: 14)
    with pytest.raises(LinkError, match="MAV_MISSION_DENIED"):
        upload(v.url, make_mission(3, autopilot="px4", frame="amsl"), FAST, backend="mavsdk")


@pytest.mark.parametrize("backend", BACKENDS)
def test_ardupilot_no_space_after_boot_is_retried_and_said(fake_vehicle, make_mission, backend):
    v = fake_vehicle(autopilot=3, on_count=lambda n, attempt: 4 if attempt <= 2 else None, legacy_requests=True)
    notes = []
    report = upload(v.url, make_mission(5), FAST, notify=notes.append, backend=backend)
    assert report.verified
    assert v.counts == 3
    assert any("MAV_MISSION_NO_SPACE" in n and "retrying" in n for n in notes)
    if backend == "pymavlink":
        assert "legacy MISSION_REQUEST" in report.notes


def test_ardupilot_no_space_gives_up(fake_vehicle, make_mission):
    v = fake_vehicle(autopilot=3, on_count=lambda n, attempt: 4)
    with pytest.raises(LinkError, match="MAV_MISSION_NO_SPACE.*retried for 2 s"):
        upload(v.url, make_mission(5), LinkOptions(heartbeat_timeout_s=5.0, no_space_retry_s=2.0))


def _ardupilot_storage(it: MissionItem) -> MissionItem:
    """What AP_Mission gives back: altitude in cm, NAV_LAND param4 as its sign, unstored NaN params as 0."""
    from dataclasses import replace

    p4 = it.param4
    if it.command == 21:
        p4 = -1.0 if math.copysign(1.0, p4) < 0 else 1.0
    elif math.isnan(p4):
        p4 = 0.0
    return replace(it, z=round(it.z * 100) / 100, param4=p4, current=0)


@pytest.mark.parametrize("backend", BACKENDS)
def test_ardupilot_readback_normalisations_verify(fake_vehicle, default_mission, backend):
    home = MissionItem(0, 0, 16, x=deg_e7(35.7), y=deg_e7(51.4), z=1234.5)
    v = fake_vehicle(autopilot=3, legacy_requests=True, stored=_ardupilot_storage, home=home)
    report = upload(v.url, default_mission, FAST, backend=backend)
    assert report.autopilot == "ardupilot"
    assert report.verified, report.differences
    assert report.vehicle_home.x == home.x


def test_readback_difference_is_reported(fake_vehicle, make_mission, tmp_path, capsys):
    from dataclasses import replace

    v = fake_vehicle(autopilot=3, stored=lambda it: replace(it, x=it.x + 1) if it.seq == 2 else it)
    report = upload(v.url, make_mission(4), FAST)
    assert report.verified is False
    assert report.differences == [f"item 2: x {report.items[2].x} -> {report.items[2].x + 1}"]
    plan = tmp_path / "m.plan"
    write_mission(plan, make_mission(4))
    assert main(["upload", str(plan), "--connect", v.url]) == 1
    assert "item 2: x" in capsys.readouterr().err


def test_px4_terrain_frame_refused_before_upload(fake_vehicle, make_mission):
    v = fake_vehicle(autopilot=12)
    with pytest.raises(MissionError, match="--frame amsl"):
        upload(v.url, make_mission(4, frame="terrain"), FAST)
    assert v.counts == 0


def test_px4_gets_no_home_item_ardupilot_gets_one(fake_vehicle, make_mission):
    px4 = make_mission(4, autopilot="px4", frame="amsl")
    v = fake_vehicle(autopilot=3)
    report = upload(v.url, px4, FAST)
    assert report.verified and len(report.items) == len(px4.items) + 1 and report.items[0].command == 16
    ap = make_mission(4, autopilot="ardupilot", frame="amsl")
    w = fake_vehicle(autopilot=12)
    report = upload(w.url, ap, FAST)
    assert report.verified and len(report.items) == len(ap.items) - 1 and report.items[0].command == 22


def test_autopilot_flag_must_match_heartbeat(fake_vehicle, make_mission):
    v = fake_vehicle(autopilot=3)
    with pytest.raises(LinkError, match="is ardupilot .* --autopilot px4"):
        upload(v.url, make_mission(3), LinkOptions(heartbeat_timeout_s=5.0, autopilot="px4"))


def test_signing(fake_vehicle, make_mission):
    key = signing_key_bytes("correct horse battery staple")
    assert len(key) == 32 and signing_key_bytes("ab" * 32) == bytes.fromhex("ab" * 32)
    v = fake_vehicle(autopilot=3, signing_key=key)
    report = upload(v.url, make_mission(3), LinkOptions(heartbeat_timeout_s=5.0, signing_key=key))
    assert report.verified
    assert v.signed and all(v.signed)
    with pytest.raises(LinkError, match="mavsdk backend cannot sign"):
        upload(v.url, make_mission(3), LinkOptions(signing_key=key), backend="mavsdk")


# ----- pieces -------------------------------------------------------------------------------------------
def test_connection_strings():
    assert parse_connection("udp:127.0.0.1:14550") == ("udpin", "127.0.0.1:14550", None)
    assert parse_connection("udpin::14550") == ("udpin", "0.0.0.0:14550", None)
    assert parse_connection("udpout:192.168.1.10:14550") == ("udpout", "192.168.1.10:14550", None)
    assert parse_connection("tcp:127.0.0.1:5760") == ("tcp", "127.0.0.1:5760", None)
    assert parse_connection("/dev/ttyUSB0,115200") == ("serial", "/dev/ttyUSB0", 115200)
    assert parse_connection("/dev/ttyACM0") == ("serial", "/dev/ttyACM0", 57600)
    assert mavsdk_url("udp:127.0.0.1:14550") == "udpin://127.0.0.1:14550"
    assert mavsdk_url("tcp:127.0.0.1:5760") == "tcpout://127.0.0.1:5760"
    assert mavsdk_url("/dev/ttyUSB0,921600") == "serial:///dev/ttyUSB0:921600"
    for bad in ("udp:localhost", "udpout::14550", "http://x:1", "tcp:1.2.3.4:99999", "/dev/ttyUSB0,fast", ""):
        with pytest.raises(LinkError, match="--connect"):
            parse_connection(bad)


def test_cli_link_errors_are_one_line(tmp_path, make_mission, capsys):
    plan = tmp_path / "m.plan"
    write_mission(plan, make_mission(3))
    assert main(["upload", str(plan), "--connect", "udp:nonsense"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "expected udp:HOST:PORT" in err
    assert main(["download", "--connect", "udpout:127.0.0.1:9", "-o", str(tmp_path / "x.kmz")]) == 2
    assert "cannot write a .kmz" in capsys.readouterr().err
    assert not (tmp_path / "x.kmz").exists()


def test_compare_items_normalisations():
    nan = float("nan")
    home = MissionItem(0, 0, 16, x=1, y=2, z=3.0)
    land = MissionItem(1, 11, 21, param4=nan, x=10, y=20, z=0.0)
    wp = MissionItem(2, 10, 16, param4=nan, x=11, y=21, z=754.589)
    sent = [home, land, wp]
    from dataclasses import replace

    back = [replace(home, x=99), replace(land, frame=10, param4=1.0), replace(wp, param4=0.0, z=754.59)]
    assert compare_items(sent, back, "ardupilot") == []
    assert compare_items(sent, back, "px4") != []
    assert compare_items(sent, back[:2], "ardupilot") == ["item count: sent 3, vehicle has 2"]
    assert compare_items(sent, [home, land, replace(wp, z=754.7)], "ardupilot") == ["item 2: z 754.589 -> 754.7"]


def test_plan_then_upload(mission_server, tmp_path, capsys):
    from conftest import DEFAULT_SPEC

    out = tmp_path / "nt.plan"
    assert main(["plan", DEFAULT_SPEC, "-o", str(out), "--upload", mission_server.url]) == 0
    mission = read_mission(out)
    assert_server_has(mission_server, items_for_autopilot(mission, "ardupilot"))
    assert f"verified {len(mission.items)} items" in capsys.readouterr().out
    # with --json the summary stays the only thing on stdout
    assert main(["plan", DEFAULT_SPEC, "-o", str(out), "--json", "--upload", mission_server.url]) == 0
    captured = capsys.readouterr()
    import json

    assert json.loads(captured.out)["output"] == str(out)
    assert "verified" in captured.err
