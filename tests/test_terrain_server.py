"""Terrain serving: a pymavlink vehicle asks for terrain around the default mission, as ArduPilot does.

The grid geometry below is written from ArduPilot's AP_Terrain (calculate_grid_info, Location::offset and
get_distance_NE), independently of nica_mission.link.terrain_server, so the test checks the served heights at the
points the vehicle will use them for.
"""

from __future__ import annotations

import math
import os
import threading
import time


import numpy as np
import pytest

from conftest import DEFAULT_DTM, free_udp_port
from nica_mission.cli import main
from nica_mission.link import LinkOptions, MavlinkConnection, Vehicle
from nica_mission.terrain import open_terrain
from nica_mission.link.terrain_server import serve_terrain

LSF = 0.011131884502145034  # ArduPilot LOCATION_SCALING_FACTOR: metres per 1e-7 degree
SPACING = 100


def lon_scale(lat_e7):
    return max(math.cos(math.radians(lat_e7 * 1e-7)), 0.01)


def ap_offset(lat, lng, north, east, truncate=True):
    """ArduPilot Location::offset on int32 1e-7 degrees."""
    dlat = north / LSF
    dlng = (east / LSF) / lon_scale(lat + dlat / 2)
    if truncate:
        return lat + int(dlat), lng + int(dlng)
    return lat + dlat, lng + dlng


def grid_info(lat_e7, lon_e7, spacing=SPACING):
    """ArduPilot calculate_grid_info: the 32 x 28 block holding a location -> (corner lat, lon, idx_x, idx_y)."""
    lat_deg = (lat_e7 - 9999999 if lat_e7 < 0 else lat_e7) // 10_000_000
    lon_deg = (lon_e7 - 9999999 if lon_e7 < 0 else lon_e7) // 10_000_000
    ref = (lat_deg * 10_000_000, lon_deg * 10_000_000)
    north = (lat_e7 - ref[0]) * LSF
    east = (lon_e7 - ref[1]) * LSF * lon_scale((lat_e7 + ref[0]) / 2)
    gx, gy = int(north / spacing) // 24, int(east / spacing) // 28
    corner = ap_offset(ref[0], ref[1], gx * 24 * spacing, gy * 28 * spacing)
    return corner, (gx, gy), ref


class TerrainVehicle:
    """The vehicle end: heartbeats as ArduPilot, sends TERRAIN_REQUEST, collects TERRAIN_DATA."""

    def __init__(self, interval_result: int = 0):
        os.environ["MAVLINK20"] = "1"
        from pymavlink import mavutil

        self.port = free_udp_port()
        self.conn = mavutil.mavlink_connection(f"udpin:127.0.0.1:{self.port}", source_system=1,
                                               source_component=1, dialect="ardupilotmega")
        self.data = []
        self.intervals = {}        # message id -> interval (us) asked with MAV_CMD_SET_MESSAGE_INTERVAL
        self.streams = []          # (stream id, rate) asked with REQUEST_DATA_STREAM
        self.interval_result = interval_result   # MAV_RESULT the vehicle answers SET_MESSAGE_INTERVAL with
        self.heard_gcs = threading.Event()
        self._stop = threading.Event()
        self._lock = threading.Lock()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _run(self):
        last = 0.0
        while not self._stop.is_set():
            if time.monotonic() - last > 0.5:
                with self._lock:
                    self.conn.mav.heartbeat_send(2, 3, 0, 0, 4)
                last = time.monotonic()
            msg = self.conn.recv_match(blocking=True, timeout=0.05)
            if msg is None:
                continue
            if msg.get_type() == "HEARTBEAT":
                self.heard_gcs.set()
            elif msg.get_type() == "TERRAIN_DATA":
                self.data.append(msg)
            elif msg.get_type() == "COMMAND_LONG" and msg.command == 511:
                if self.interval_result == 0:
                    self.intervals[int(msg.param1)] = msg.param2
                self.send("command_ack", 511, self.interval_result, 0, 0, msg.get_srcSystem(),
                          msg.get_srcComponent())
            elif msg.get_type() == "REQUEST_DATA_STREAM":
                self.streams.append((msg.req_stream_id, msg.req_message_rate))

    def send(self, name, *args):
        with self._lock:
            getattr(self.conn.mav, f"{name}_send")(*args)

    def close(self):
        self._stop.set()
        self._thread.join(timeout=2)
        self.conn.close()


@pytest.fixture
def terrain_vehicle():
    v = TerrainVehicle()
    yield v
    v.close()


@pytest.fixture(scope="module")
def dtm():
    return open_terrain(DEFAULT_DTM)


def mission_grids(mission, limit=4):
    grids = {}
    for it in mission.items:
        if it.frame == 2:  # DO_ commands have no position
            continue
        corner, idx, ref = grid_info(it.x, it.y)
        grids.setdefault(corner, (idx, ref))
    return list(grids.items())[:limit]


def test_every_requested_block_answered_once_with_dtm_heights(terrain_vehicle, dtm, default_mission):
    grids = mission_grids(default_mission)
    assert len(grids) >= 2
    result = {}
    link = MavlinkConnection(f"udpout:127.0.0.1:{terrain_vehicle.port}", LinkOptions())
    link.open()
    server = threading.Thread(target=lambda: result.update(
        stats=serve_terrain(link, dtm, timeout_s=20.0, system=1, quiet_s=0.5)), daemon=True)
    server.start()
    try:
        assert terrain_vehicle.heard_gcs.wait(5)
        for (lat, lon), _ in grids:
            terrain_vehicle.send("terrain_request", lat, lon, SPACING, (1 << 56) - 1)
        want = 56 * len(grids)
        deadline = time.monotonic() + 10
        while len(terrain_vehicle.data) < want and time.monotonic() < deadline:
            time.sleep(0.05)
        # ArduPilot repeats its request while data is missing; nothing is missing, so nothing is sent twice
        for (lat, lon), _ in grids:
            terrain_vehicle.send("terrain_request", lat, lon, SPACING, (1 << 56) - 1)
        time.sleep(0.7)
        terrain_vehicle.send("terrain_report", grids[0][0][0], grids[0][0][1], SPACING, 1500.0, 100.0, 0, want)
        server.join(10)
    finally:
        link.close()
    stats = result["stats"]
    assert stats.done and stats.blocks_sent == want and not stats.outside_dtm

    got = {}
    for msg in terrain_vehicle.data:
        key = (msg.lat, msg.lon, msg.grid_spacing, msg.gridbit)
        assert key not in got, f"block {key} answered twice"
        got[key] = list(msg.data)
    assert len(got) == want
    worst = 0.0
    for (lat, lon), ((gx, gy), ref) in grids:
        for bit in range(56):
            data = got[(lat, lon, SPACING, bit)]
            for k in range(16):
                x = gx * 24 + 4 * (bit // 8) + k // 4   # north steps from the degree corner
                y = gy * 28 + 4 * (bit % 8) + k % 4     # east steps
                plat, plon = ap_offset(ref[0], ref[1], x * SPACING, y * SPACING, truncate=False)
                h = float(dtm.height_at_latlon(plat * 1e-7, plon * 1e-7))
                worst = max(worst, abs(h - data[k]))
    assert worst <= 1.0


def test_block_outside_the_dtm_is_not_answered(terrain_vehicle, dtm):
    link = MavlinkConnection(f"udpout:127.0.0.1:{terrain_vehicle.port}", LinkOptions())
    link.open()
    try:
        assert terrain_vehicle.heard_gcs.wait(5)
        corner, _, _ = grid_info(int(10.5e7), int(10.5e7))  # far from the Alborz
        terrain_vehicle.send("terrain_request", corner[0], corner[1], SPACING, 0b111)
        stats = serve_terrain(link, dtm, timeout_s=1.0, system=1)
    finally:
        link.close()
    assert stats.requests == 1 and stats.blocks_sent == 0 and len(stats.outside_dtm) == 3 and not stats.done
    assert "outside the DTM" in stats.summary()


def test_cli_serve_terrain(terrain_vehicle, default_mission, capsys):
    (lat, lon), _ = mission_grids(default_mission, limit=1)[0]
    codes = []
    cli = threading.Thread(target=lambda: codes.append(main(
        ["serve-terrain", "--connect", f"udpout:127.0.0.1:{terrain_vehicle.port}", "--dtm", DEFAULT_DTM,
         "--timeout", "15", "--heartbeat-timeout", "5"])), daemon=True)
    cli.start()
    assert terrain_vehicle.heard_gcs.wait(5)
    deadline = time.monotonic() + 8
    while len(terrain_vehicle.data) < 56 and time.monotonic() < deadline:
        # as ArduPilot: ask again (every 2 s there) until the data is in; the CLI may still be starting
        terrain_vehicle.send("terrain_request", lat, lon, SPACING, (1 << 56) - 1)
        time.sleep(0.5)
    time.sleep(2.6)  # the server waits 2.5 s without a request before it trusts "nothing pending"
    terrain_vehicle.send("terrain_report", lat, lon, SPACING, 1500.0, 100.0, 0, 56)
    cli.join(10)
    assert codes == [0]
    out = capsys.readouterr().out
    assert "56 TERRAIN_DATA sent" in out and "nothing pending" in out
    # ArduPilot sends the terrain messages only on a link that asked for them: the CLI asks, at 50 Hz
    assert terrain_vehicle.intervals == {133: 20000.0, 136: 20000.0}
    assert "asked with MAV_CMD_SET_MESSAGE_INTERVAL" in out


def test_request_data_stream_when_the_vehicle_refuses_set_message_interval():
    from nica_mission.link.terrain_server import request_terrain_messages

    v = TerrainVehicle(interval_result=3)   # MAV_RESULT_UNSUPPORTED
    link = MavlinkConnection(f"udpout:127.0.0.1:{v.port}", LinkOptions())
    link.open()
    try:
        assert v.heard_gcs.wait(5)
        how = request_terrain_messages(link, Vehicle(1, 1, 3, 2), 10.0)
        deadline = time.monotonic() + 3
        while not v.streams and time.monotonic() < deadline:
            time.sleep(0.05)
    finally:
        link.close()
        v.close()
    assert how == "REQUEST_DATA_STREAM" and v.streams == [(12, 10)] and v.intervals == {}


def test_fill_outside_answers_blocks_beyond_the_dtm_with_its_highest_height(dtm):
    from nica_mission.link.terrain_server import block_heights

    corner, _, _ = grid_info(int(10.5e7), int(10.5e7))  # far from the Alborz: wholly outside
    assert block_heights(dtm, corner[0], corner[1], SPACING, 0) is None
    assert block_heights(dtm, corner[0], corner[1], SPACING, 0, fill_outside=True) == [round(dtm.max_height_m)] * 16
    # a sub-block across the DTM's west edge: the outside points take the highest inside point's height
    lat = 35.9   # find the DTM's west edge along this parallel
    lons = np.linspace(50.0, 52.0, 2001)
    inside = np.isfinite(np.asarray(dtm.height_at_latlon(np.full_like(lons, lat), lons), float))
    edge = lons[np.argmax(inside)]
    c, _, _ = grid_info(int(lat * 1e7), int((edge - 0.001) * 1e7))
    for bit in range(56):
        h = block_heights(dtm, c[0], c[1], SPACING, bit)
        filled = block_heights(dtm, c[0], c[1], SPACING, bit, fill_outside=True)
        if h is None and filled != [round(dtm.max_height_m)] * 16:
            from nica_mission.link.terrain_server import block_points

            la, lo = block_points(c[0], c[1], SPACING, bit)
            raw = np.asarray(dtm.height_at_latlon(la, lo), float)
            ok = np.isfinite(raw)
            assert ok.any() and not ok.all()
            assert [v for v, k in zip(filled, ok) if k] == [int(x) for x in np.round(raw[ok])]
            assert set(v for v, k in zip(filled, ok) if not k) == {int(np.round(raw[ok].max()))}
            break
    else:
        pytest.fail("no sub-block across the DTM edge found")


class _Tty(__import__("io").StringIO):
    def isatty(self):
        return True


def test_serve_terrain_progress_is_drawn_on_a_terminal_while_it_waits(terrain_vehicle, dtm, default_mission):
    """A silent wait shows its progress (waited, requests, sent, pending/loaded) on a terminal, and nothing on a
    pipe; the line is cleared at the end."""
    from nica_mission.cli.serve_terrain import TerrainProgress

    (lat, lon), _ = mission_grids(default_mission, limit=1)[0]
    link = MavlinkConnection(f"udpout:127.0.0.1:{terrain_vehicle.port}", LinkOptions())
    link.open()
    tty, pipe = _Tty(), __import__("io").StringIO()
    try:
        assert terrain_vehicle.heard_gcs.wait(5)
        terrain_vehicle.send("terrain_request", lat, lon, SPACING, 0b1111)
        terrain_vehicle.send("terrain_report", lat, lon, SPACING, 1500.0, 100.0, 3, 4)
        shown, hidden = TerrainProgress(1.5, stream=tty), TerrainProgress(1.5, stream=pipe)
        with shown:
            stats = serve_terrain(link, dtm, timeout_s=1.5, system=1, progress=lambda s: (shown(s), hidden(s)))
    finally:
        link.close()
    text = tty.getvalue()
    frames = [f for f in text.split("\r") if f.strip()]
    assert len(frames) >= 3, text                        # redrawn while nothing came (1.5 s, every 0.2 s)
    assert "serving terrain: " in frames[0] and "of 1.5 s" in frames[0]
    assert "4 TERRAIN_DATA sent; vehicle: pending 3, loaded 4" in frames[-1], frames[-1]
    assert text.endswith("\r") and not text.rstrip("\r").split("\r")[-1].strip()   # cleared
    assert pipe.getvalue() == "" and stats.blocks_sent == 4
