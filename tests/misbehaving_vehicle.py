"""A scripted misbehaving vehicle: pymavlink on 127.0.0.1 (UDP or TCP), for fault injection into the MAVLink
client (issue 12). It heartbeats, takes uploads, serves downloads and TERRAIN_DATA requests, and misbehaves as
its :class:`Faults` say, deterministically from ``Faults.seed``:

* ``drop``, ``duplicate``, ``reorder``: each mission message it sends is lost, sent twice, or held back and
  sent after the next one, with that probability;
* ``wrong_seq``: an upload request names a random item (sometimes one past the end), a download answer is
  the item after the one asked for;
* ``bad_number``: a downloaded item has one field replaced by NaN, Inf or an out-of-range number;
* ``request_loop``: during an upload it asks for item 0 again and again;
* ``silent_after``: after this many mission messages received it answers no more of them (heartbeats go on);
* ``close_after`` (TCP): after this many mission messages received it closes the connection;
* ``legacy``: it asks with MISSION_REQUEST and answers with MISSION_ITEM (floats), as older ArduPilot does;
* ``late_clear``: it answers the first MISSION_CLEAR_ALL at once but carries out a second clear right after the
  next completed upload (a CLEAR_ALL sent again while a loaded PX4 was slow to answer, done late).

With ``home`` it sends HOME_POSITION with every heartbeat, as PX4 does. With ``terrain_requests`` it plays ArduPilot's terrain side: it accepts MAV_CMD_SET_MESSAGE_INTERVAL, sends
those TERRAIN_REQUEST (lat_e7, lon_e7, grid_spacing, mask) once a ground station asked for them, counts the
TERRAIN_DATA it gets, and then reports nothing pending (TERRAIN_REPORT) every heartbeat.

Like a real vehicle it re-asks for an upload item it did not get (every ``retry_s``, 5 times, then gives up, as
MAVSDK's MissionRawServer does). Every socket it opens is closed by :meth:`MisbehavingVehicle.close`.
"""

from __future__ import annotations

import math
import os
import random
import socket
import threading
import time
from dataclasses import dataclass, field

os.environ["MAVLINK20"] = "1"

MISSION_IN = {"MISSION_COUNT", "MISSION_ITEM_INT", "MISSION_ITEM", "MISSION_REQUEST_LIST", "MISSION_REQUEST_INT",
              "MISSION_REQUEST", "MISSION_ACK", "MISSION_CLEAR_ALL"}
BAD_NUMBERS = (math.nan, math.inf, -math.inf, 1e30)


@dataclass(frozen=True)
class Faults:
    drop: float = 0.0
    duplicate: float = 0.0
    reorder: float = 0.0
    wrong_seq: float = 0.0
    bad_number: float = 0.0
    request_loop: bool = False
    silent_after: int | None = None
    close_after: int | None = None
    legacy: bool = False
    late_clear: bool = False
    seed: int = 0


@dataclass
class Stored:
    """One stored item, MISSION_ITEM_INT fields."""

    seq: int
    frame: int
    command: int
    current: int
    autocontinue: int
    param1: float
    param2: float
    param3: float
    param4: float
    x: int
    y: int
    z: float
    mission_type: int = 0


def free_tcp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@dataclass
class _Upload:
    count: int
    mission_type: int
    src: tuple
    next_seq: int = 0
    items: list = field(default_factory=list)
    asked_at: float = 0.0
    asks: int = 0


class MisbehavingVehicle:
    """The vehicle (context manager). ``items`` is the mission it holds (:class:`Stored` or anything with those
    fields); ``autopilot`` its HEARTBEAT.autopilot; ``signing_key`` signs what it sends (and it then accepts
    only signed packets with that key)."""

    def __init__(self, faults: Faults = Faults(), *, transport: str = "udp", autopilot: int = 3, system: int = 1,
                 items=(), signing_key: bytes | None = None, retry_s: float = 0.15, heartbeat_s: float = 0.2,
                 terrain_requests=(), home=None):
        from pymavlink import mavutil

        mavutil.set_dialect("ardupilotmega")
        self.mavlink = mavutil.mavlink
        self.faults = faults
        self.rng = random.Random(faults.seed)
        self.transport = transport
        self.autopilot, self.system = autopilot, system
        self.items = [self._copy(it) for it in items]
        self.retry_s, self.heartbeat_s = retry_s, heartbeat_s
        if transport == "udp":
            self.port = free_udp_port()
            self.conn = mavutil.mavlink_connection(f"udpin:127.0.0.1:{self.port}", source_system=system,
                                                   source_component=1, dialect="ardupilotmega")
        elif transport == "tcp":
            self.port = free_tcp_port()
            self.conn = mavutil.mavlink_connection(f"tcpin:127.0.0.1:{self.port}", source_system=system,
                                                   source_component=1, dialect="ardupilotmega")
        else:
            raise ValueError(transport)
        if signing_key is not None:
            self.conn.setup_signing(signing_key, sign_outgoing=True)
        self.home = home             # (lat, lon, alt AMSL): sent as HOME_POSITION every heartbeat (as PX4)
        self.terrain_requests = list(terrain_requests)
        self.terrain_data = 0        # TERRAIN_DATA received
        self._terrain_reported = False
        self._terrain_asked = False
        self._gcs = None             # (system, component) of the ground station, once heard
        self.mission_in = 0          # mission messages received
        self.sent = 0                # mission messages sent (drops not counted)
        self.uploads = []            # completed uploads: list of items
        self._late_clear = False     # a clear still to carry out after the next upload (Faults.late_clear)
        self.closed = False
        self._held = None
        self._upload: _Upload | None = None
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="misbehaving-vehicle", daemon=True)
        self._thread.start()

    # -- plumbing
    @property
    def url(self) -> str:
        return f"udpout:127.0.0.1:{self.port}" if self.transport == "udp" else f"tcp:127.0.0.1:{self.port}"

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    def close(self) -> None:
        self._stop.set()
        self._thread.join(timeout=3)
        if not self.closed:
            self._close_socket()

    def _close_socket(self) -> None:
        self.closed = True
        try:
            if self.transport == "tcp" and getattr(self.conn, "port", None) is not None:
                self.conn.port.close()
                self.conn.port = None
        finally:
            self.conn.close()

    @staticmethod
    def _copy(it) -> Stored:
        return Stored(it.seq, it.frame, it.command, it.current, it.autocontinue, it.param1, it.param2, it.param3,
                      it.param4, it.x, it.y, it.z, getattr(it, "mission_type", 0))

    def _send(self, msg, *, mission: bool = True) -> None:
        """Send with the faults (mission messages only): drop, duplicate, reorder."""
        f = self.faults
        if not mission:
            self.conn.mav.send(msg)
            return
        if self.rng.random() < f.drop:
            return
        if self.rng.random() < f.reorder and self._held is None:
            self._held = msg
            return
        self.conn.mav.send(msg)
        self.sent += 1
        if self.rng.random() < f.duplicate:
            self.conn.write(msg.get_msgbuf())
        if self._held is not None:
            held, self._held = self._held, None
            self.conn.mav.send(held)

    # -- the loop
    def _run(self) -> None:
        last_hb = 0.0
        while not self._stop.is_set():
            now = time.monotonic()
            try:
                if now - last_hb >= self.heartbeat_s:
                    self._send(self.conn.mav.heartbeat_encode(self.mavlink.MAV_TYPE_QUADROTOR, self.autopilot, 0, 0,
                                                              4), mission=False)
                    last_hb = now
                    self._terrain()
                    if self.home is not None:
                        lat, lon, alt = self.home
                        self._send(self.conn.mav.home_position_encode(round(lat * 1e7), round(lon * 1e7),
                                                                      round(alt * 1e3), 0, 0, 0, [1, 0, 0, 0],
                                                                      0, 0, 0), mission=False)
                self._retry_upload(now)
                msg = self.conn.recv_match(blocking=True, timeout=0.02)
            except (OSError, ValueError):
                return  # the socket was closed under us
            if msg is None or msg.get_type() == "BAD_DATA":
                continue
            kind = msg.get_type()
            if kind == "HEARTBEAT" and self._gcs is None:
                self._gcs = (msg.get_srcSystem(), msg.get_srcComponent())
            elif kind == "COMMAND_LONG":
                self._send(self.conn.mav.command_ack_encode(msg.command, 0), mission=False)
                self._terrain_asked = True   # ArduPilot sends terrain messages only on a link that asked
            elif kind == "TERRAIN_DATA":
                self.terrain_data += 1
            if kind not in MISSION_IN or getattr(msg, "target_system", self.system) not in (0, self.system):
                continue
            self.mission_in += 1
            f = self.faults
            if f.close_after is not None and self.mission_in > f.close_after and self.transport == "tcp":
                self._close_socket()
                return
            if f.silent_after is not None and self.mission_in > f.silent_after:
                continue
            try:
                self._handle(kind, msg, (msg.get_srcSystem(), msg.get_srcComponent()))
            except OSError:
                return

    def _handle(self, kind, msg, src) -> None:
        mav, ml = self.conn.mav, self.mavlink
        f = self.faults
        if kind == "MISSION_COUNT":
            self._upload = _Upload(msg.count, msg.mission_type, src)
            if msg.count == 0:
                self.items, self._upload = [], None
                self._send(mav.mission_ack_encode(*src, ml.MAV_MISSION_ACCEPTED, msg.mission_type))
                return
            self._ask(0)
        elif kind in ("MISSION_ITEM_INT", "MISSION_ITEM") and self._upload is not None:
            up = self._upload
            if msg.seq != up.next_seq:
                return  # not what was asked: the retry asks again
            up.items.append(self._copy(msg))
            up.next_seq += 1
            up.asks = 0
            if up.next_seq >= up.count:
                if up.mission_type == 0:
                    self.items = up.items
                    if self._late_clear:
                        self.items, self._late_clear = [], False
                self.uploads.append(up.items)
                self._upload = None
                self._send(mav.mission_ack_encode(*src, ml.MAV_MISSION_ACCEPTED, up.mission_type))
            else:
                self._ask(up.next_seq)
        elif kind == "MISSION_REQUEST_LIST":
            n = len(self.items) if msg.mission_type == 0 else 0
            self._send(mav.mission_count_encode(*src, n, msg.mission_type))
        elif kind in ("MISSION_REQUEST_INT", "MISSION_REQUEST"):
            seq = msg.seq
            if self.rng.random() < f.wrong_seq:
                seq += 1
            if not 0 <= seq < len(self.items):
                self._send(mav.mission_ack_encode(*src, ml.MAV_MISSION_INVALID_SEQUENCE, msg.mission_type))
                return
            self._send(self._item(self.items[seq], src))
        elif kind == "MISSION_CLEAR_ALL":
            self.items = []
            if f.late_clear and not self.uploads:
                self._late_clear = True
            self._send(mav.mission_ack_encode(*src, ml.MAV_MISSION_ACCEPTED, msg.mission_type))

    def _ask(self, seq: int) -> None:
        up = self._upload
        f = self.faults
        if f.request_loop:
            seq = 0
        elif self.rng.random() < f.wrong_seq:
            seq = self.rng.randrange(up.count + 1)  # sometimes one past the end
        up.asked_at, up.asks = time.monotonic(), up.asks + 1
        make = self.conn.mav.mission_request_encode if f.legacy else self.conn.mav.mission_request_int_encode
        self._send(make(*up.src, seq, up.mission_type))

    def _terrain(self) -> None:
        if not self._terrain_asked or not (self.terrain_requests or self._terrain_reported):
            return
        mav = self.conn.mav
        if self.terrain_requests:
            for lat, lon, spacing, mask in self.terrain_requests:
                self._send(mav.terrain_request_encode(lat, lon, spacing, mask), mission=False)
            self.terrain_requests = []
            self._terrain_reported = True
            return
        self._send(mav.terrain_report_encode(0, 0, 0, 0.0, 0.0, 0, 10), mission=False)

    def _retry_upload(self, now: float) -> None:
        up = self._upload
        if up is None or now - up.asked_at < self.retry_s:
            return
        if up.asks >= 5 and not self.faults.request_loop:  # gives up its side, as MAVSDK's server does after 5 tries
            self._upload = None
            return
        self._ask(up.next_seq)

    def _item(self, it: Stored, src):
        f = self.faults
        fields = dict(param1=it.param1, param2=it.param2, param3=it.param3, param4=it.param4, x=it.x, y=it.y, z=it.z)
        if self.rng.random() < f.bad_number:
            name = self.rng.choice(["z", "x", "y", "param1"])
            value = self.rng.choice(BAD_NUMBERS)
            if name in ("x", "y") and not f.legacy:  # an int32 on MISSION_ITEM_INT: the largest it holds
                value = 2**31 - 1
            fields[name] = value
        mav = self.conn.mav
        if f.legacy:
            from nica_mission.formats._fields import GLOBAL_FRAMES

            scale = 1e-7 if it.frame in GLOBAL_FRAMES else 1.0
            x = fields["x"] * scale if isinstance(fields["x"], int) else fields["x"]
            y = fields["y"] * scale if isinstance(fields["y"], int) else fields["y"]
            return mav.mission_item_encode(*src, it.seq, it.frame, it.command, it.current, it.autocontinue,
                                           fields["param1"], fields["param2"], fields["param3"], fields["param4"],
                                           x, y, fields["z"], it.mission_type)
        return mav.mission_item_int_encode(*src, it.seq, it.frame, it.command, it.current, it.autocontinue,
                                           fields["param1"], fields["param2"], fields["param3"], fields["param4"],
                                           fields["x"], fields["y"], fields["z"], it.mission_type)
