"""Issue 12, link side: a faulty or hostile vehicle, and hostile link options, end with one clear line and the
right exit code within the stated bound (:mod:`nica_mission.link.policy`), never a traceback, a hang or a
half-written file. The vehicle is :mod:`misbehaving_vehicle` (pymavlink, 127.0.0.1 only); every test bounds
its time and closes what it starts.
"""

from __future__ import annotations

import contextlib
import io
import math
import os
import time
from dataclasses import replace

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from conftest import DEFAULT_DTM, synthetic_mission
from misbehaving_vehicle import Faults, MisbehavingVehicle
from nica_mission.cli import main
from nica_mission.errors import LinkError, MissionError
from nica_mission.formats import read_mission, write_mission
from nica_mission.link import LinkOptions, download, items_for_autopilot, signing_key_bytes, upload
from nica_mission.link.policy import RetryPolicy
from nica_mission.link.wire import wire_refusal
from nica_mission.mission import Mission

# fast link settings: 4 tries 50 ms apart (0.2 s of silence ends an exchange)
FAST = LinkOptions(heartbeat_timeout_s=3.0, ack_timeout_s=0.05, retries=3)
FAST_ARGS = ["--heartbeat-timeout", "3", "--ack-timeout", "50", "--retries", "3"]
POLICY = RetryPolicy.of(FAST)


def run_cli(argv):
    """``main(argv)`` in this process: (exit code, seconds, stdout, stderr). An exception is a traceback: the
    test fails on it."""
    out, err = io.StringIO(), io.StringIO()
    t0 = time.monotonic()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        rc = main(argv)
    return rc, time.monotonic() - t0, out.getvalue(), err.getvalue()


def assert_one_error_line(err: str):
    lines = [ln for ln in err.splitlines() if "error" in ln]
    assert len(lines) == 1, err
    assert "Traceback" not in err


def mission(n=3, autopilot="ardupilot", frame="amsl"):
    return synthetic_mission(n, autopilot=autopilot, frame=frame)


def upload_bound_s(n_items: int, options: LinkOptions = FAST) -> float:
    """The stated bound of an upload and its verification: the heartbeat wait, the two transfers."""
    p = RetryPolicy.of(options)
    return options.heartbeat_timeout_s + p.transfer_bound_s(n_items) * 2 + 2.0


def test_an_upload_a_late_clear_wiped_is_sent_again():
    """A loaded PX4 SITL once carried out a MISSION_CLEAR_ALL after the upload that followed it (the clear sent
    again while PX4 was slow to answer): the read-back found no mission. upload sends it once more and says so."""
    m = mission(5, autopilot="px4")
    with MisbehavingVehicle(Faults(late_clear=True), autopilot=12) as vehicle:
        rep = upload(vehicle.url, m, FAST, clear=True)
        assert rep.verified, rep.differences
        assert len(vehicle.uploads) == 2 and len(vehicle.items) == len(rep.items)
        assert any("late MISSION_CLEAR_ALL" in n for n in rep.notes)
    with MisbehavingVehicle(Faults(), autopilot=12) as vehicle:   # no late clear: one upload, no note
        rep = upload(vehicle.url, m, FAST, clear=True)
        assert rep.verified and len(vehicle.uploads) == 1
        assert not any("late MISSION_CLEAR_ALL" in n for n in rep.notes)


# ----- hangs past the stated timeouts -----------------------------------------------------------------
@pytest.mark.parametrize("backend", ["pymavlink", "mavsdk"])
def test_request_loop_upload_is_bounded(backend):
    """A vehicle that asks for item 0 again and again is not taking it: both backends give up, bounded."""
    with MisbehavingVehicle(Faults(request_loop=True), retry_s=0.02) as v:
        t0 = time.monotonic()
        with pytest.raises(LinkError) as exc:
            upload(v.url, mission(), FAST, backend=backend)
        elapsed = time.monotonic() - t0
    assert elapsed < upload_bound_s(6)
    if backend == "pymavlink":
        assert elapsed < 3.0 and "item 0" in str(exc.value)
        assert f"{POLICY.tries} times" in str(exc.value) or "no new item" in str(exc.value)


@pytest.mark.parametrize("what", ["upload", "download"])
def test_silent_vehicle_fails_within_one_silence(what):
    """A vehicle that heartbeats and answers nothing fails after (retries + 1) x ack timeout, once (no hidden
    restarts), and the message says what was tried."""
    options = LinkOptions(heartbeat_timeout_s=3.0, ack_timeout_s=0.2, retries=2)
    policy = RetryPolicy.of(options)
    with MisbehavingVehicle(Faults(silent_after=0)) as v:
        t0 = time.monotonic()
        with pytest.raises(LinkError) as exc:
            if what == "upload":
                upload(v.url, mission(), options)
            else:
                download(v.url, options)
        elapsed = time.monotonic() - t0
    assert policy.silence_s <= elapsed < policy.silence_s + 1.5, elapsed
    assert policy.tried() in str(exc.value)          # "3 tries 0.2 s apart (0.6 s)"


def test_vehicle_silent_after_the_count_is_not_restarted():
    """It answers MISSION_COUNT with a request for item 0 and then nothing: one silence, no restart."""
    options = LinkOptions(heartbeat_timeout_s=3.0, ack_timeout_s=0.2, retries=2)
    with MisbehavingVehicle(Faults(silent_after=1), retry_s=10.0) as v:
        t0 = time.monotonic()
        with pytest.raises(LinkError) as exc:
            upload(v.url, mission(), options)
        elapsed = time.monotonic() - t0
    assert elapsed < RetryPolicy.of(options).silence_s * 2 + 1.0
    assert "not started over" in str(exc.value)


def test_policy_bounds():
    p = RetryPolicy(ack_timeout_s=1.5, retries=5, restarts=5)
    assert p.tries == 6 and p.silence_s == 9.0
    assert p.tried() == "6 tries 1.5 s apart (9 s)"
    assert not p.may_restart(0, -1) and p.may_restart(0, 0) and not p.may_restart(5, 10)
    assert p.transfer_bound_s(0) == 9.0 and p.transfer_bound_s(3) == 6 * 4 * 9.0


@pytest.mark.parametrize("argv", [
    ["download", "-o", "{tmp}/x.plan", "--heartbeat-timeout", "inf"],
    ["download", "-o", "{tmp}/x.plan", "--heartbeat-timeout", "nan"],
    ["download", "-o", "{tmp}/x.plan", "--ack-timeout", "nan"],
    ["download", "-o", "{tmp}/x.plan", "--ack-timeout", "-1500"],
    ["download", "-o", "{tmp}/x.plan", "--ack-timeout", "1e400"],
    ["download", "-o", "{tmp}/x.plan", "--retries", "-1"],
    ["serve-terrain", "--dtm", DEFAULT_DTM, "--timeout", "inf"],
    ["serve-terrain", "--dtm", DEFAULT_DTM, "--timeout", "nan"],
    ["serve-terrain", "--dtm", DEFAULT_DTM, "--timeout", "-5"],
    ["upload", "{tmp}/m.plan", "--terrain-timeout", "inf"],
], ids=lambda a: " ".join(a[-2:]))
def test_timeouts_refuse_inf_nan_negative(tmp_path, argv, capsys):
    write_mission(tmp_path / "m.plan", mission())
    argv = [a.format(tmp=tmp_path) for a in argv] + ["--connect", "udpout:127.0.0.1:9"]
    t0 = time.monotonic()
    with pytest.raises(SystemExit) as exc:
        main(argv)
    assert exc.value.code == 2 and time.monotonic() - t0 < 5
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and ("expected a finite number" in err or "expected 0..100" in err), err
    assert not (tmp_path / "x.plan").exists()


@pytest.mark.parametrize("kind", ["file", "log", "folder", "fifo", "executable"])
def test_connect_to_something_not_a_device_is_refused(tmp_path, kind, capsys):
    path = tmp_path / {"file": "x", "log": "flight.tlog", "folder": "d", "fifo": "p", "executable": "bin/x.elf"}[kind]
    if kind == "folder":
        path.mkdir()
    elif kind == "fifo":
        os.mkfifo(path)
    else:
        path.parent.mkdir(exist_ok=True)
        path.write_bytes(b"\xfd\x09" * 100)
        if kind == "executable":
            path.write_text("#!/bin/sh\ntouch ran\n")
            path.chmod(0o755)
    t0 = time.monotonic()
    rc = main(["download", "--connect", str(path), "-o", str(tmp_path / "o.plan"), "--heartbeat-timeout", "2"])
    assert rc == 2 and time.monotonic() - t0 < 5
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "not a serial device" in err
    assert not (tmp_path / "o.plan").exists() and not os.path.exists("ran")


def test_tcp_peer_closing_mid_transfer_is_said(tmp_path):
    """The vehicle closes its TCP end after 3 mission messages: said at once, without spinning a core."""
    with MisbehavingVehicle(Faults(close_after=3), transport="tcp") as v:
        t0, cpu0 = time.monotonic(), time.process_time()
        with pytest.raises(LinkError) as exc:
            upload(v.url, mission(10), FAST)
        elapsed, cpu = time.monotonic() - t0, time.process_time() - cpu0
    assert "closed the TCP connection" in str(exc.value)
    assert elapsed < 3.0 and cpu < 2.0


def test_tcp_download_from_a_closing_vehicle(tmp_path):
    items = items_for_autopilot(mission(10), "ardupilot")
    with MisbehavingVehicle(Faults(close_after=4), transport="tcp", items=items) as v:
        rc, elapsed, _, err = run_cli(["download", "--connect", v.url, "-o", str(tmp_path / "d.plan"), *FAST_ARGS])
    assert rc == 2 and elapsed < 3.0 and "closed the TCP connection" in err
    assert_one_error_line(err)
    assert not (tmp_path / "d.plan").exists()


# ----- tracebacks -------------------------------------------------------------------------------------
def _vehicle_items(change: dict, seq: int = 2, autopilot="px4"):
    items = list(items_for_autopilot(mission(4, autopilot=autopilot), autopilot))
    items[seq] = replace(items[seq], **change)
    return items


class _LegacyNanVehicle(MisbehavingVehicle):
    """Answers item 2 with a legacy MISSION_ITEM whose latitude is ``bad``."""

    bad = math.nan

    def _item(self, it, src):
        if it.seq != 2:
            return super()._item(it, src)
        return self.conn.mav.mission_item_encode(*src, it.seq, it.frame, it.command, 0, 1, 0, 0, 0, 0, self.bad,
                                                 51.5, 100.0, 0)


@pytest.mark.parametrize("case", ["legacy-nan-lat", "legacy-1e30-lat", "z-inf", "lat-214.748", "z-null-global",
                                  "frame-99", "lon-int32-max"])
@pytest.mark.parametrize("ext", [".plan", ".waypoints"])
def test_download_of_unwritable_items_is_refused(tmp_path, case, ext):
    out = tmp_path / f"d{ext}"
    if case.startswith("legacy"):
        cls = type("V", (_LegacyNanVehicle,), {"bad": math.nan if "nan" in case else 1e30})
        vehicle = cls(autopilot=12, items=_vehicle_items({}))
    else:
        change = {"z-inf": dict(z=math.inf), "lat-214.748": dict(x=2**31 - 1), "z-null-global": dict(z=math.nan),
                  "frame-99": dict(frame=99), "lon-int32-max": dict(y=-2**31)}[case]
        vehicle = MisbehavingVehicle(autopilot=12, items=_vehicle_items(change))
    with vehicle as v:
        rc, elapsed, out_text, err = run_cli(["download", "--connect", v.url, "-o", str(out), *FAST_ARGS])
    assert rc in (1, 2) and elapsed < 5.0, err
    assert "Traceback" not in err and err.strip().splitlines()[-1].startswith("nica-mission:")
    assert "nothing written" in err or rc == 2
    assert not out.exists() and not out_text


def test_download_empty_px4_mission_writes_nothing(tmp_path):
    with MisbehavingVehicle(autopilot=12, items=()) as v:
        rc, _, _, err = run_cli(["download", "--connect", v.url, "-o", str(tmp_path / "d.plan"), *FAST_ARGS])
    assert rc == 1 and "holds no mission" in err and not (tmp_path / "d.plan").exists()


def test_download_of_a_good_mission_reads_back(tmp_path):
    items = items_for_autopilot(mission(5, autopilot="px4"), "px4")
    for ext in (".plan", ".waypoints"):
        out = tmp_path / f"d{ext}"
        with MisbehavingVehicle(autopilot=12, items=items, home=(35.8, 51.5, 1601.75)) as v:
            rc, _, text, err = run_cli(["download", "--connect", v.url, "-o", str(out), *FAST_ARGS])
        assert rc == 0, err
        back = read_mission(out, autopilot="px4")
        assert len(back.items) == len(items) and f"downloaded {len(items)} items" in text


@pytest.mark.parametrize("where", ["param", "z", "fence", "rally"])
def test_upload_of_numbers_float32_cannot_hold_sends_nothing(where):
    """1e39 in the last item (or in the fence/rally sent after the mission): refused before MISSION_COUNT."""
    m = mission(5)
    items = list(m.items)
    if where in ("param", "z"):
        items[-1] = replace(items[-1], **({"param1": 1e39} if where == "param" else {"z": 1e39}))
        m = replace(m, items=tuple(items))
    elif where == "rally":
        from nica_mission.fence import RallyPoint

        m = replace(m, rally=(RallyPoint(35.8, 51.5, 1e39),))
    else:
        from nica_mission.fence import FenceCircle, Geofence

        m = replace(m, fence=Geofence(circles=(FenceCircle((35.8, 51.5), 1e39, True),)))
    with MisbehavingVehicle() as v:
        with pytest.raises(MissionError) as exc:
            upload(v.url, m, FAST)
        time.sleep(0.1)
        assert v.mission_in == 0, "something was sent"
    assert "float32" in str(exc.value) and "nothing sent" in str(exc.value)


def test_upload_of_more_than_65535_items_sends_nothing():
    from nica_mission.mission import MissionItem, renumber

    wp = MissionItem(0, 0, 16, x=358000000, y=515000000, z=1700.0)
    m = Mission(items=tuple(renumber([wp] * 65536)), home=(35.8, 51.5, 1600.0), autopilot="px4")
    with MisbehavingVehicle(autopilot=12) as v:
        t0 = time.monotonic()
        with pytest.raises(MissionError, match="65,536 mission items: MAVLink.s MISSION_COUNT .a uint16. announces at most 65,535"):
            upload(v.url, m, FAST)
        assert time.monotonic() - t0 < 10 and v.mission_in == 0


def test_wire_refusal_cases():
    m = mission(2)
    ok = list(m.items)
    assert wire_refusal(ok) is None
    assert wire_refusal([replace(ok[0], param2=math.nan)]) is None      # NaN: "use the default"
    for change, text in ((dict(param3=math.inf), "param3 inf"), (dict(z=-3.5e38), "altitude -3.5e+38"),
                         (dict(x=91 * 10**7), "not a latitude in [-90, 90]"), (dict(y=2**31), "MISSION_ITEM_INT's y"),
                         (dict(command=70000), "command 70000 does not fit"), (dict(frame=256), "frame 256")):
        why = wire_refusal([replace(ok[1], **change)])
        assert why is not None and text in why, (change, why)


# ----- serve-terrain ------------------------------------------------------------------------------------
def test_serve_terrain_ignores_a_malformed_request_and_keeps_serving(tmp_path):
    good = (357000000, 513000000, 100, 0b11)
    with MisbehavingVehicle(terrain_requests=[(357000000, 513000000, 0, 1), (95 * 10**7, 0, 100, 1), good]) as v:
        rc, elapsed, out, err = run_cli(["serve-terrain", "--connect", v.url, "--dtm", DEFAULT_DTM, "--timeout", "10",
                                         *FAST_ARGS])
        data = v.terrain_data
    assert rc == 0, err
    assert "malformed TERRAIN_REQUEST (grid_spacing 0)" in err and "not on the globe" in err
    assert "2 malformed TERRAIN_REQUEST ignored" in out and data == 2


@settings(max_examples=200, deadline=None)
@given(lat=st.integers(-2**31, 2**31 - 1), lon=st.integers(-2**31, 2**31 - 1), spacing=st.integers(0, 65535),
       mask=st.integers(0, 2**64 - 1))
def test_terrain_server_never_raises(terrain_for_faults, lat, lon, spacing, mask):
    from nica_mission.link.terrain_server import TerrainServer

    class Msg:
        def __init__(self):
            self.lat, self.lon, self.grid_spacing, self.mask = lat, lon, spacing, mask

        def get_type(self):
            return "TERRAIN_REQUEST"

    sent = []

    class Link:
        class mav:
            @staticmethod
            def terrain_data_encode(*a):
                assert all(-32768 <= h <= 32767 for h in a[4]) and len(a[4]) == 16
                return a

        @staticmethod
        def send(m):
            sent.append(m)

    server = TerrainServer(Link, terrain_for_faults, fill_outside=bool(mask & 1))
    server.handle(Msg())
    assert server.stats.malformed == (0 if spacing > 0 and abs(lat) <= 90e7 and abs(lon) <= 180e7 else 1)


@pytest.fixture(scope="module")
def terrain_for_faults():
    from nica_mission.terrain import open_terrain

    return open_terrain(DEFAULT_DTM)


# ----- signing ------------------------------------------------------------------------------------------
def test_signing_key_forms():
    assert signing_key_bytes("ab" * 32) == bytes.fromhex("ab" * 32)
    assert signing_key_bytes("0x" + "AB" * 32) == bytes.fromhex("ab" * 32)
    import hashlib

    assert signing_key_bytes("correct horse") == hashlib.sha256(b"correct horse").digest()
    assert signing_key_bytes("deadbeef") == hashlib.sha256(b"deadbeef").digest()   # short hex: a passphrase
    for bad, text in (("", "empty"), ("   ", "empty"), ("a" * 63, "63 hex digits"), ("a" * 65, "65 hex digits"),
                      ("0x" + "a" * 62, "62 hex digits"), ("1" * 128, "128 hex digits")):
        with pytest.raises(LinkError, match=text):
            signing_key_bytes(bad)


@pytest.mark.parametrize("key", ["", "f" * 63, "f" * 65])
def test_cli_refuses_empty_and_near_hex_keys(tmp_path, key, capsys):
    write_mission(tmp_path / "m.plan", mission())
    rc = main(["upload", str(tmp_path / "m.plan"), "--connect", "udpout:127.0.0.1:9", "--signing-key", key])
    err = capsys.readouterr().err
    assert rc == 2 and err.count("\n") == 1 and "--signing-key" in err


@pytest.mark.parametrize("vehicle_key,text", [(None, "the vehicle answers unsigned"),
                                              (b"\x01" * 32, "signature does not match")],
                         ids=["unsigned-vehicle", "other-key"])
def test_signed_station_says_what_arrived(vehicle_key, text):
    options = LinkOptions(heartbeat_timeout_s=1.0, signing_key=b"\x02" * 32)
    with MisbehavingVehicle(signing_key=vehicle_key) as v:
        t0 = time.monotonic()
        with pytest.raises(LinkError) as exc:
            upload(v.url, mission(), options)
    assert time.monotonic() - t0 < 3.0
    assert text in str(exc.value) and "heard nothing" not in str(exc.value)


def test_signed_vehicle_and_station_agree():
    key = signing_key_bytes("a passphrase")
    with MisbehavingVehicle(signing_key=key) as v:
        report = upload(v.url, mission(), LinkOptions(heartbeat_timeout_s=3.0, ack_timeout_s=0.2, signing_key=key))
    assert report.verified


# ----- random faults ------------------------------------------------------------------------------------
FRACTION = st.sampled_from([0.0, 0.0, 0.05, 0.15, 0.3])
FAULTS = st.builds(Faults, drop=FRACTION, duplicate=FRACTION, reorder=FRACTION, wrong_seq=FRACTION,
                   bad_number=st.sampled_from([0.0, 0.0, 0.1, 0.5]), request_loop=st.booleans(),
                   silent_after=st.one_of(st.none(), st.integers(0, 12)),
                   close_after=st.one_of(st.none(), st.integers(0, 12)), legacy=st.booleans(),
                   seed=st.integers(0, 2**16))
SLOW = [HealthCheck.too_slow, HealthCheck.function_scoped_fixture]


@settings(max_examples=30, deadline=None, suppress_health_check=SLOW)
@given(faults=FAULTS, transport=st.sampled_from(["udp", "tcp"]), autopilot=st.sampled_from([3, 12, 0]),
       n=st.integers(1, 6), backend=st.sampled_from(["pymavlink", "pymavlink", "mavsdk"]))
def test_upload_against_random_faults(faults, transport, autopilot, n, backend):
    """Exit 0 with the vehicle holding exactly the mission, 1 with the differences, or 2 with one line; never
    a traceback, never past the stated bound (the mavsdk backend's with MAVSDK's own 5 retries)."""
    import tempfile

    name = {3: "ardupilot", 12: "px4", 0: "px4"}[autopilot]
    m = mission(n, autopilot=name)
    with tempfile.TemporaryDirectory() as tmp, MisbehavingVehicle(faults, transport=transport,
                                                                  autopilot=autopilot) as v:
        path = os.path.join(tmp, "m.plan")
        write_mission(path, m)
        rc, elapsed, out, err = run_cli(["upload", path, "--connect", v.url, "--backend", backend, *FAST_ARGS])
        held = list(v.items)
    sent = items_for_autopilot(m, name)
    options = replace(FAST, retries=5) if backend == "mavsdk" else FAST
    assert elapsed < upload_bound_s(len(sent), options), (elapsed, err)
    if rc == 0:
        assert "verified" in out
        assert [(h.seq, h.command, h.x, h.y) for h in held] == [(s.seq, s.command, s.x, s.y) for s in sent]
    elif rc == 1:
        assert "the read-back differs" in err and "Traceback" not in err
    else:
        assert rc == 2
        assert_one_error_line(err)


@settings(max_examples=25, deadline=None, suppress_health_check=SLOW)
@given(faults=FAULTS, transport=st.sampled_from(["udp", "tcp"]), autopilot=st.sampled_from([3, 12, 0]),
       n=st.integers(0, 6), ext=st.sampled_from([".plan", ".waypoints"]), give_home=st.booleans())
def test_download_against_random_faults(faults, transport, autopilot, n, ext, give_home):
    """Exit 0 with a file the tool reads back, 1 with the reason and nothing written, or 2 with one line and
    nothing written; never a traceback, never past the stated bound."""
    import tempfile

    name = {3: "ardupilot", 12: "px4", 0: "generic"}[autopilot]
    held = items_for_autopilot(mission(n, autopilot="px4" if name == "generic" else name), name) if n else ()
    home = (35.8, 51.5, 1601.75)
    with tempfile.TemporaryDirectory() as tmp, MisbehavingVehicle(faults, transport=transport, autopilot=autopilot,
                                                                  items=held, home=home if name == "px4" else None) as v:
        out = os.path.join(tmp, "d" + ext)
        extra = ["--home", "35.8,51.5,1601.75"] if give_home else []
        rc, elapsed, text, err = run_cli(["download", "--connect", v.url, "-o", out, *extra, *FAST_ARGS])
        assert elapsed < FAST.heartbeat_timeout_s + POLICY.transfer_bound_s(len(held)) + 3.0, (elapsed, err)
        if rc == 0:
            back = read_mission(out, autopilot=name)
            assert "downloaded" in text and back.items
        else:
            assert not os.path.exists(out), err
            assert "Traceback" not in err
            if rc == 1:
                assert "nothing written" in err
            else:
                assert rc == 2
                assert_one_error_line(err)


def test_download_from_a_generic_vehicle_needs_a_home(tmp_path):
    """MAV_AUTOPILOT_GENERIC and no HOME_POSITION: no home at 0 m AMSL is made up (issue 15's point). Refused
    without --home (exit 1, nothing written); with it the file holds that home, and the line printed counts the
    items and names the WPL's home line."""
    items = items_for_autopilot(mission(3, autopilot="px4"), "generic")
    out = tmp_path / "g.waypoints"
    with MisbehavingVehicle(autopilot=0, items=items) as v:
        rc, _, text, err = run_cli(["download", "--connect", v.url, "-o", str(out), *FAST_ARGS])
        assert rc == 1 and "sent no HOME_POSITION" in err and "--home" in err and not out.exists()
        rc, _, text, err = run_cli(["download", "--connect", v.url, "-o", str(out), "--home", "35.8,51.5,1601.75",
                                    *FAST_ARGS])
    assert rc == 0, err
    assert f"downloaded {len(items)} items (generic) (home from --home, written as line 0 of the file)" in text
    back = read_mission(out, autopilot="generic")
    assert len(back.items) == len(items) and back.home == (35.8, 51.5, 1601.75)


@pytest.mark.parametrize("backend", ["pymavlink", "mavsdk"])
def test_download_home_from_home_position(tmp_path, backend):
    items = items_for_autopilot(mission(3, autopilot="px4"), "px4")
    out = tmp_path / "p.plan"
    with MisbehavingVehicle(autopilot=12, items=items, home=(35.81, 51.49, 1555.5)) as v:
        rc, _, text, err = run_cli(["download", "--connect", v.url, "-o", str(out), "--backend", backend,
                                    *FAST_ARGS[:2], "--ack-timeout", "1000"])
    assert rc == 0, err
    assert "home from its HOME_POSITION" in text
    assert read_mission(out).home == pytest.approx((35.81, 51.49, 1555.5))


@pytest.mark.parametrize("case", ["1,2", "nan,0,0", "91,0,0", "0,0,inf", "a,b,c"])
def test_download_home_flag_is_checked(tmp_path, case, capsys):
    with pytest.raises(SystemExit) as exc:
        main(["download", "--connect", "udpout:127.0.0.1:9", "-o", str(tmp_path / "x.plan"), "--home", case])
    assert exc.value.code == 2 and capsys.readouterr().err.count("\n") == 1


def test_tcpin_peer_closing_is_said():
    """We listen (tcpin); the vehicle connects, heartbeats, and closes when the upload starts."""
    import socket
    import threading

    from misbehaving_vehicle import free_tcp_port
    from pymavlink import mavutil

    port = free_tcp_port()
    stop = threading.Event()

    def vehicle():
        deadline = time.monotonic() + 5
        while not stop.is_set() and time.monotonic() < deadline:
            try:
                sock = socket.create_connection(("127.0.0.1", port), timeout=0.2)
                break
            except OSError:
                time.sleep(0.05)
        else:
            return
        mav = mavutil.mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
        mav.robust_parsing = True
        sock.settimeout(0.05)
        with sock:
            while not stop.is_set() and time.monotonic() < deadline:
                sock.sendall(mav.heartbeat_encode(2, 3, 0, 0, 4).pack(mav))
                try:
                    got = mav.parse_buffer(sock.recv(4096)) or []
                except socket.timeout:
                    continue
                if any(m.get_type() == "MISSION_COUNT" for m in got):
                    seen.append("MISSION_COUNT")
                    return  # closes the connection mid-transfer

    seen = []
    t = threading.Thread(target=vehicle, daemon=True)
    t.start()
    try:
        t0, cpu0 = time.monotonic(), time.process_time()
        with pytest.raises(LinkError) as exc:
            upload(f"tcpin:127.0.0.1:{port}", mission(), FAST)
        assert "closed the TCP connection" in str(exc.value), str(exc.value)
        assert seen == ["MISSION_COUNT"]
        assert time.monotonic() - t0 < 4.0 and time.process_time() - cpu0 < 2.0
    finally:
        stop.set()
        t.join(timeout=3)


NUMBER = st.one_of(st.floats(allow_nan=True, allow_infinity=True), st.sampled_from([1e39, -1e39, 3.4e38, 1e-45]))


@settings(max_examples=300, deadline=None)
@given(seq=st.integers(-1, 70000), frame=st.integers(-1, 300), command=st.integers(-1, 70000),
       current=st.integers(-1, 300), autocontinue=st.integers(-1, 300), params=st.lists(NUMBER, min_size=5, max_size=5),
       x=st.integers(-2**32, 2**32), y=st.integers(-2**32, 2**32))
def test_wire_refusal_none_means_it_packs(seq, frame, command, current, autocontinue, params, x, y):
    """What the wire check passes, pymavlink packs (the upload cannot fail half-way on a number); what it
    refuses has a reason."""
    from nica_mission.mission import MissionItem
    from pymavlink.dialects.v20 import ardupilotmega as dialect

    it = MissionItem(seq, frame, command, current, autocontinue, *params[:4], x, y, params[4])
    why = wire_refusal([it])
    if why is None:
        mav = dialect.MAVLink(None)
        mav.mission_item_int_encode(1, 1, seq, frame, command, current, autocontinue, *params[:4], x, y,
                                    params[4], 0).pack(mav)
    else:
        assert why.startswith("the mission: item")


@settings(max_examples=300, deadline=None)
@given(text=st.one_of(st.text(max_size=80), st.text(alphabet="0123456789abcdefABCDEFx ", max_size=140)))
def test_signing_key_is_32_bytes_or_one_clear_refusal(text):
    try:
        key = signing_key_bytes(text)
    except LinkError as exc:
        assert str(exc).startswith("--signing-key: ") and "\n" not in str(exc)
    else:
        assert isinstance(key, bytes) and len(key) == 32
