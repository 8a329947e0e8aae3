"""Talk to an autopilot over MAVLink: upload, download, verify and clear missions (pymavlink backend).

Connection strings are pymavlink's and MAVProxy's: ``udp:HOST:PORT`` or ``udpin:HOST:PORT`` (listen),
``udpout:HOST:PORT`` (send to), ``tcp:HOST:PORT`` (connect), ``tcpin:HOST:PORT`` (listen) and a serial device
``/dev/ttyUSB0,57600`` (``,BAUD`` optional, default 57600, the usual telemetry radio rate).

Protocol (MAVLINK.md)
---------------------
* MAVLink 2 (``MAVLINK20=1`` before the dialect is loaded; ``mission_type`` is a MAVLink 2 field), optionally
  signed (:func:`signing_key_bytes`).
* The ground station sends its HEARTBEAT (MAV_TYPE_GCS) at 1 Hz from the moment the link opens: a vehicle on
  ``udpin`` learns where we are only from our first packet.
* The vehicle is the first system whose HEARTBEAT has an autopilot other than MAV_AUTOPILOT_INVALID (or the
  system given as ``target_system``). HEARTBEAT.autopilot 3 is ArduPilot and 12 PX4; for any other value
  (MAVSDK's MissionRawServer announces 0, GENERIC) the autopilot is ``options.autopilot`` if given, else the
  mission file's own (a .plan's ``firmwareType``), else "generic" (items as they are).
* Upload: MISSION_COUNT, then one MISSION_ITEM_INT for each MISSION_REQUEST_INT *or* legacy MISSION_REQUEST
  (ArduPilot SITL asks with the legacy one), until MISSION_ACK. Timeouts as QGC's PlanManager: 1500 ms per
  answer and 5 retries, re-sending what the vehicle last asked for. An error ACK is reported by its
  MAV_MISSION_RESULT name. ArduPilot answers MAV_MISSION_NO_SPACE right after boot: the upload is retried
  for ``no_space_retry_s`` and the caller is told so.
* Verification reads the mission back (MISSION_REQUEST_LIST) and compares item by item
  (:func:`compare_items`), knowing what ArduPilot stores differently.

Backends share everything here except the transfer itself: :class:`PymavlinkSession` (this module) and
:class:`~nica_mission.link_mavsdk.MavsdkSession` implement ``vehicle``, ``upload_items``, ``download_items``
and ``clear``.
"""

from __future__ import annotations

import contextlib
import hashlib
import io
import math
import os
import re
import struct
import threading
import time
from dataclasses import dataclass, field

from .errors import LinkError, MissionError
from .mavlink import MAV_CMD_NAV_LAND, MAV_FRAME_GLOBAL_TERRAIN_ALT
from .mission import Mission, MissionItem, renumber

MAV_AUTOPILOT_INVALID = 8
MAV_TYPE_GCS = 6
MAV_STATE_ACTIVE = 4
AUTOPILOT_FROM_HEARTBEAT = {3: "ardupilot", 12: "px4"}
TERRAIN_FRAMES = frozenset({MAV_FRAME_GLOBAL_TERRAIN_ALT, 11})
# The superseded _INT frames are stored as their plain twins (ArduPilot returns 0/3/10 for 5/6/11).
_FRAME_TWIN = {5: 0, 6: 3, 11: 10}
DEFAULT_BAUD = 57600

MISSION_RESULT_NAMES = {0: "ACCEPTED", 1: "ERROR", 2: "UNSUPPORTED_FRAME", 3: "UNSUPPORTED", 4: "NO_SPACE",
                        5: "INVALID", 6: "INVALID_PARAM1", 7: "INVALID_PARAM2", 8: "INVALID_PARAM3",
                        9: "INVALID_PARAM4", 10: "INVALID_PARAM5_X", 11: "INVALID_PARAM6_Y",
                        12: "INVALID_PARAM7", 13: "INVALID_SEQUENCE", 14: "DENIED", 15: "OPERATION_CANCELLED"}
MAV_MISSION_ACCEPTED = 0
MAV_MISSION_NO_SPACE = 4
MAV_MISSION_INVALID_SEQUENCE = 13
MISSION_OPERATION_CANCELLED = 15


def result_name(code: int) -> str:
    """``MAV_MISSION_<NAME>`` of a MAV_MISSION_RESULT code."""
    return "MAV_MISSION_" + MISSION_RESULT_NAMES.get(int(code), f"RESULT_{int(code)}")


@dataclass(frozen=True)
class LinkOptions:
    """How to talk to the vehicle. Times in seconds."""

    heartbeat_timeout_s: float = 10.0
    ack_timeout_s: float = 1.5          # QGC PlanManager's ack timeout
    retries: int = 5                    # QGC PlanManager's retry count
    restarts: int = 5                   # whole-transfer restarts when the vehicle gives up mid-transfer
    no_space_retry_s: float = 10.0      # ArduPilot answers NO_SPACE until ready after boot
    target_system: int | None = None    # None: the first vehicle heard
    target_component: int | None = None  # None: the component whose HEARTBEAT we heard
    autopilot: str | None = None        # for vehicles that announce neither ArduPilot nor PX4
    signing_key: bytes | None = None    # 32-byte MAVLink 2 secret key
    source_system: int = 255
    source_component: int = 190         # MAV_COMP_ID_MISSIONPLANNER

    def __post_init__(self):
        if self.ack_timeout_s <= 0 or self.heartbeat_timeout_s <= 0:
            raise LinkError("timeouts must be positive")
        if self.retries < 0 or self.restarts < 0:
            raise LinkError("--retries must be >= 0")
        if self.autopilot not in (None, "ardupilot", "px4", "generic"):
            raise LinkError(f"unknown autopilot {self.autopilot!r} (ardupilot, px4 or generic)")


@dataclass(frozen=True)
class Vehicle:
    """The system we talk to, as its HEARTBEAT describes it."""

    system: int
    component: int
    autopilot_code: int   # HEARTBEAT.autopilot
    mav_type: int

    @property
    def autopilot(self) -> str | None:
        """"ardupilot", "px4", or None when the HEARTBEAT names neither."""
        return AUTOPILOT_FROM_HEARTBEAT.get(self.autopilot_code)


@dataclass
class TransferStats:
    items: int = 0
    seconds: float = 0.0
    resends: int = 0
    notes: list = field(default_factory=list)


@dataclass
class UploadReport:
    """What :func:`upload` did: the vehicle, the autopilot rules applied, the items and the verification."""

    vehicle: Vehicle
    autopilot: str
    items: tuple
    upload: TransferStats
    verified: bool | None = None        # None: not verified
    differences: list = field(default_factory=list)
    vehicle_home: MissionItem | None = None
    notes: list = field(default_factory=list)
    seconds: float = 0.0


# ----- connection strings ---------------------------------------------------------------------------------
_HOSTPORT = re.compile(r"^(?P<host>[^:]*):(?P<port>\d{1,5})$")


def parse_connection(url: str) -> tuple[str, str, int | None]:
    """``(kind, address, baud)`` of a connection string; kind is udpin, udpout, tcp, tcpin or serial.

    Raises :class:`LinkError` naming the string when it is malformed.
    """
    text = (url or "").strip()
    for prefix, kind in (("udpin:", "udpin"), ("udp:", "udpin"), ("udpout:", "udpout"), ("tcpin:", "tcpin"),
                         ("tcp:", "tcp")):
        if text.startswith(prefix):
            rest = text[len(prefix):]
            m = _HOSTPORT.match(rest)
            if not m or not 0 < int(m["port"]) < 65536:
                raise LinkError(f"--connect {url}: expected {prefix}HOST:PORT")
            if kind in ("udpout", "tcp") and not m["host"]:
                raise LinkError(f"--connect {url}: {prefix} needs a host")
            return kind, f"{m['host'] or '0.0.0.0'}:{m['port']}", None
    if re.match(r"^[a-z]+://", text) or (":" in text and not text.startswith(("/", "COM", "com"))):
        raise LinkError(f"--connect {url}: unknown connection string (use udp:/udpin:/udpout:/tcp:/tcpin:"
                        "HOST:PORT or a serial device such as /dev/ttyUSB0,57600)")
    if not text:
        raise LinkError("--connect: empty connection string")
    device, _, baud = text.partition(",")
    if baud:
        if not baud.isdigit() or int(baud) <= 0:
            raise LinkError(f"--connect {url}: baud rate {baud!r} is not a positive integer")
        return "serial", device, int(baud)
    return "serial", device, DEFAULT_BAUD


def signing_key_bytes(text: str) -> bytes:
    """A MAVLink 2 signing key: 64 hex digits as is, anything else a passphrase hashed with SHA-256.

    SHA-256 of the passphrase is what MAVProxy's ``signing setup`` and Mission Planner use, so the same
    passphrase gives the same key as there.
    """
    text = text.strip()
    if not text:
        raise LinkError("--signing-key: empty key")
    if re.fullmatch(r"[0-9a-fA-F]{64}", text):
        return bytes.fromhex(text)
    return hashlib.sha256(text.encode("utf-8")).digest()


# ----- items on the wire ----------------------------------------------------------------------------------
def items_for_autopilot(mission: Mission, autopilot: str) -> tuple[MissionItem, ...]:
    """The items to upload to ``autopilot``: ArduPilot gets a home item at seq 0, PX4 and generic do not.

    A mission made for one autopilot is adapted (home item added from ``Mission.home`` or dropped). PX4
    rejects terrain-frame items with MAV_MISSION_UNSUPPORTED_FRAME, so that is refused before anything is sent.
    """
    from .mission import home_item

    items = list(mission.mission_items)
    if autopilot == "px4":
        bad = [it.seq for it in items if it.frame in TERRAIN_FRAMES]
        if bad:
            raise MissionError(f"PX4 rejects terrain-frame items (MAV_MISSION_UNSUPPORTED_FRAME), and this mission "
                               f"has {len(bad)}: re-plan with --frame amsl (or --frame relative)")
    if autopilot == "ardupilot":
        items.insert(0, mission.items[0] if mission.has_home_item else home_item(mission.home))
    return renumber(items)


def _f32(v: float) -> float:
    return struct.unpack("<f", struct.pack("<f", v))[0]


def f32_shortest(v: float) -> float:
    """The shortest decimal that is the same float32 as ``v``: 902.395 rather than 902.39501953125.

    Parameters and altitudes travel as float32; a downloaded mission written to a file should show the value
    the planner or the user wrote, not the binary artefact.
    """
    v = float(v)
    if not math.isfinite(v):
        return v
    target = _f32(v)
    for digits in range(1, 10):
        candidate = float(f"{target:.{digits}g}")
        if _f32(candidate) == target:
            return candidate
    return target


def item_from_wire(seq, frame, command, current, autocontinue, p1, p2, p3, p4, x, y, z, mission_type=0):
    """A downloaded MISSION_ITEM_INT as a :class:`MissionItem` (float32 fields in their shortest form)."""
    return MissionItem(int(seq), int(frame), int(command), int(current), int(autocontinue), f32_shortest(p1),
                       f32_shortest(p2), f32_shortest(p3), f32_shortest(p4), int(x), int(y), f32_shortest(z),
                       int(mission_type))


def _same_f32(a: float, b: float) -> bool:
    a, b = _f32(a), _f32(b)
    return a == b or (math.isnan(a) and math.isnan(b))


def compare_items(sent, received, autopilot: str) -> list[str]:
    """Differences between uploaded and read-back items (empty: verified), one readable line each.

    Floats are compared as the float32 they travel as; ``current`` is not compared (a vehicle reports its
    own current item). ArduPilot normalisations (AP_Mission, seen on SITL, MAVLINK.md): seq 0 is the vehicle's
    own home; altitudes are stored in whole centimetres; NAV_LAND param4 comes back as +1/-1 (only its sign is
    kept); a NaN parameter ("use the default") that ArduPilot does not store comes back as 0; the superseded
    ``_INT`` frames come back as their plain twins. Anything else is a difference.
    """
    out = []
    if len(sent) != len(received):
        out.append(f"item count: sent {len(sent)}, vehicle has {len(received)}")
    ardupilot = autopilot == "ardupilot"
    for a, b in zip(sent, received):
        if ardupilot and a.seq == 0:
            continue
        diffs = []
        if b.seq != a.seq:
            diffs.append(f"seq {b.seq}")
        if a.frame != b.frame and not (ardupilot and _FRAME_TWIN.get(a.frame) == b.frame):
            diffs.append(f"frame {a.frame} -> {b.frame}")
        for name in ("command", "autocontinue", "x", "y", "mission_type"):
            if getattr(a, name) != getattr(b, name):
                diffs.append(f"{name} {getattr(a, name)} -> {getattr(b, name)}")
        for i in range(1, 5):
            name = f"param{i}"
            va, vb = getattr(a, name), getattr(b, name)
            if _same_f32(va, vb):
                continue
            if ardupilot and i == 4 and a.command == MAV_CMD_NAV_LAND and vb in (1.0, -1.0) and (
                    math.isnan(va) or math.copysign(1.0, va) == vb):
                continue
            if ardupilot and math.isnan(va) and vb == 0.0:
                continue
            diffs.append(f"{name} {va!r} -> {vb!r}")
        if not _same_f32(a.z, b.z):
            # AP_Mission keeps whole centimetres (float metres * 100 truncated to int32)
            if not (ardupilot and math.isfinite(a.z) and abs(a.z - b.z) < 0.0101):
                diffs.append(f"z {a.z!r} -> {b.z!r}")
        if diffs:
            out.append(f"item {a.seq}: " + ", ".join(diffs))
    return out


def resolve_autopilot(vehicle: Vehicle, options: LinkOptions, mission: Mission | None) -> tuple[str, str]:
    """The autopilot whose rules apply, and a note saying where that choice came from."""
    heard = vehicle.autopilot
    if heard:
        if options.autopilot and options.autopilot != heard:
            raise LinkError(f"system {vehicle.system} is {heard} (HEARTBEAT.autopilot {vehicle.autopilot_code}) "
                            f"but --autopilot {options.autopilot} was given")
        return heard, f"{heard} (from its HEARTBEAT)"
    if options.autopilot:
        return options.autopilot, (f"{options.autopilot} (--autopilot; HEARTBEAT.autopilot is "
                                   f"{vehicle.autopilot_code})")
    if mission is not None:
        return mission.autopilot, (f"{mission.autopilot} (from the mission file; HEARTBEAT.autopilot is "
                                   f"{vehicle.autopilot_code})")
    return "generic", f"generic (HEARTBEAT.autopilot is {vehicle.autopilot_code}; give --autopilot to choose)"


# ----- high level -----------------------------------------------------------------------------------------
def open_session(url: str, options: LinkOptions | None = None, *, backend: str = "pymavlink"):
    """A connected session (context manager) of the chosen backend, with the vehicle's HEARTBEAT received."""
    options = options or LinkOptions()
    if backend == "pymavlink":
        return PymavlinkSession(url, options)
    if backend == "mavsdk":
        from .link_mavsdk import MavsdkSession

        return MavsdkSession(url, options)
    raise LinkError(f"unknown backend {backend!r} (pymavlink or mavsdk)")


def upload(url: str, mission: Mission, options: LinkOptions | None = None, *, backend: str = "pymavlink",
           verify: bool = True, clear: bool = False, progress=None, notify=None, session=None) -> UploadReport:
    """Upload ``mission`` to the vehicle at ``url`` and (by default) read it back and compare.

    ``progress(phase, done, total)`` is called during transfers (phase "upload" or "verify"), ``notify(text)``
    for things the user should know (autopilot choice, NO_SPACE retries). Returns an :class:`UploadReport`;
    a failed verification is reported in it (``verified`` False, ``differences``), not raised. An already open
    ``session`` may be passed instead of ``url``.
    """
    options = options or LinkOptions()
    notify = notify or (lambda text: None)
    t0 = time.monotonic()
    with _vehicle(url, options, backend, session, mission, notify) as (session, autopilot):
        vehicle = session.vehicle
        items = items_for_autopilot(mission, autopilot)
        if clear:
            session.clear()
            notify("cleared the vehicle's mission (MISSION_CLEAR_ALL)")
        stats = _upload_retrying_no_space(session, items, autopilot, options, progress, notify)
        report = UploadReport(vehicle, autopilot, items, stats, notes=list(stats.notes))
        if verify:
            back = session.download_items(progress=progress)
            report.differences = compare_items(items, back, autopilot)
            report.verified = not report.differences
            if autopilot == "ardupilot" and back:
                report.vehicle_home = back[0]
        report.seconds = time.monotonic() - t0
        return report


@contextlib.contextmanager
def _vehicle(url, options, backend, session, mission, notify):
    """``(session, autopilot)``: the given session, or one opened here and closed after; autopilot resolved."""
    own = session is None
    session = session or open_session(url, options, backend=backend)
    try:
        if own:
            session.__enter__()
        vehicle = session.vehicle
        autopilot, why = resolve_autopilot(vehicle, options, mission)
        notify(f"system {vehicle.system} component {vehicle.component}: autopilot {why}")
        yield session, autopilot
    finally:
        if own:
            session.__exit__(None, None, None)


def _upload_retrying_no_space(session, items, autopilot, options, progress, notify) -> TransferStats:
    deadline = None
    while True:
        try:
            return session.upload_items(items, progress=progress)
        except NoSpaceError as exc:
            if autopilot != "ardupilot":
                raise
            now = time.monotonic()
            if deadline is None:
                deadline = now + options.no_space_retry_s
                notify(f"vehicle answered MAV_MISSION_NO_SPACE{exc.vehicle_says}: ArduPilot does so right "
                       f"after boot until it is ready; retrying for up to {options.no_space_retry_s:g} s")
            if now >= deadline:
                raise LinkError(f"{exc} (retried for {options.no_space_retry_s:g} s: ArduPilot says this until it "
                                f"is ready after boot, or when {len(items)} items do not fit its storage)") from None
            time.sleep(1.0)


def download(url: str, options: LinkOptions | None = None, *, backend: str = "pymavlink",
             progress=None, notify=None, session=None) -> Mission:
    """Download the vehicle's mission into a :class:`Mission` (ArduPilot: item 0 is its home)."""
    options = options or LinkOptions()
    notify = notify or (lambda text: None)
    with _vehicle(url, options, backend, session, None, notify) as (session, autopilot):
        items = session.download_items(progress=progress)
    return mission_from_items(items, autopilot)


def mission_from_items(items, autopilot: str) -> Mission:
    """Downloaded items -> Mission. ArduPilot's seq 0 is its home; otherwise the home is the first position."""
    items = renumber(items)
    if autopilot == "ardupilot" and items:
        h = items[0]
        home = (h.x / 1e7, h.y / 1e7, float(h.z))
    else:
        pos = next((it for it in items if it.frame in (0, 3, 5, 6, 10, 11) and (it.x or it.y)), None)
        home = (pos.x / 1e7, pos.y / 1e7, 0.0) if pos else (0.0, 0.0, 0.0)
    if autopilot == "ardupilot" and not items:
        from .mission import home_item

        items = renumber([home_item(home)])
    return Mission(items=items, home=home, autopilot=autopilot)


class _Stalled(LinkError):
    """The vehicle stopped answering in the middle of a transfer (it gave up its side)."""

    def __init__(self, message: str, after_last: bool = False):
        super().__init__(message)
        self.after_last = after_last


class _NoAnswer(LinkError):
    """A request went unanswered ``retries + 1`` times."""


def _same_upload(sent, back, autopilot: str) -> bool:
    """Read-back equal to what was sent, with the autopilot's normalisations (:func:`compare_items`)."""
    return not compare_items(sent, back, autopilot)


class NoSpaceError(LinkError):
    """MAV_MISSION_NO_SPACE in answer to MISSION_COUNT (ArduPilot before it is ready)."""

    def __init__(self, message: str, vehicle_says: str = ""):
        super().__init__(message)
        self.vehicle_says = vehicle_says


# ----- pymavlink backend ----------------------------------------------------------------------------------
def _mavutil():
    """pymavlink's mavutil with the MAVLink 2 ardupilotmega dialect loaded (pymavlink reads MAVLINK20)."""
    os.environ["MAVLINK20"] = "1"
    from pymavlink import mavutil

    if getattr(mavutil, "current_dialect", None) != "ardupilotmega" or \
            not mavutil.mavlink.__name__.startswith("pymavlink.dialects.v20"):
        mavutil.set_dialect("ardupilotmega")
    return mavutil


class MavlinkConnection:
    """A pymavlink connection with the GCS HEARTBEAT thread, thread-safe sending and filtered receiving."""

    def __init__(self, url: str, options: LinkOptions):
        self.url = url
        self.options = options
        self.kind, self.address, self.baud = parse_connection(url)
        self.conn = None
        self._send_lock = threading.Lock()
        self._stop = threading.Event()
        self._thread = None
        self.statustext: list[tuple[float, int, str]] = []  # (time, severity, text) from the vehicle

    # -- lifetime
    def open(self) -> "MavlinkConnection":
        mavutil = _mavutil()
        device = {"udpin": "udpin:", "udpout": "udpout:", "tcp": "tcp:", "tcpin": "tcpin:",
                  "serial": ""}[self.kind] + self.address
        kwargs = dict(source_system=self.options.source_system, source_component=self.options.source_component,
                      dialect="ardupilotmega", autoreconnect=False)
        if self.kind == "serial":
            kwargs["baud"] = self.baud
        if self.kind == "tcp":
            kwargs.update(retries=0, reconnect_delay=0)
        try:
            with contextlib.redirect_stdout(io.StringIO()):  # pymavlink prints its connection attempts
                self.conn = mavutil.mavlink_connection(device, **kwargs)
        except ModuleNotFoundError as exc:
            raise LinkError(f"--connect {self.url}: serial links need {exc.name!r} (pip install pyserial)") \
                if exc.name == "serial" else LinkError(f"--connect {self.url}: cannot open: {exc}") from None
        except Exception as exc:  # pymavlink raises OSError, serial.SerialException, ValueError, ...
            reason = getattr(exc, "strerror", None) or str(exc) or type(exc).__name__
            raise LinkError(f"--connect {self.url}: cannot open: {reason}") from None
        if self.options.signing_key is not None:
            self.conn.setup_signing(self.options.signing_key, sign_outgoing=True)
        self._thread = threading.Thread(target=self._heartbeats, name="nica-gcs-heartbeat", daemon=True)
        self._thread.start()
        return self

    def close(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=2.0)
            self._thread = None
        if self.conn is not None:
            with contextlib.suppress(Exception):
                self.conn.close()
            self.conn = None

    def __enter__(self):
        return self.open()

    def __exit__(self, *exc):
        self.close()

    # -- sending
    def send(self, msg) -> None:
        with self._send_lock:
            try:
                self.conn.mav.send(msg)
            except OSError as exc:
                raise LinkError(f"--connect {self.url}: send failed: {exc.strerror or exc}") from None

    @property
    def mav(self):
        return self.conn.mav

    def _heartbeats(self) -> None:
        while not self._stop.is_set():
            try:
                msg = self.conn.mav.heartbeat_encode(MAV_TYPE_GCS, MAV_AUTOPILOT_INVALID, 0, 0, MAV_STATE_ACTIVE)
                with self._send_lock:
                    self.conn.mav.send(msg)
            except Exception:  # a closed or not yet connected socket: the next beat tries again
                pass
            self._stop.wait(1.0)

    # -- receiving
    def recv(self, types, timeout_s: float, *, system: int | None = None, component: int | None = None):
        """The next message of one of ``types`` (from ``system``/``component`` if given, addressed to us or to
        everyone), or None after ``timeout_s``. STATUSTEXT from ``system`` is kept in :attr:`statustext`."""
        types = set(types)
        deadline = time.monotonic() + timeout_s
        me = self.options.source_system
        while True:
            left = deadline - time.monotonic()
            if left <= 0:
                return None
            try:
                msg = self.conn.recv_match(blocking=True, timeout=min(left, 0.2))
            except OSError as exc:
                raise LinkError(f"--connect {self.url}: receive failed: {exc.strerror or exc}") from None
            if msg is None:
                continue
            kind = msg.get_type()
            if kind == "BAD_DATA":
                continue
            src = msg.get_srcSystem()
            if system is not None and src != system:
                continue
            if kind == "STATUSTEXT":
                self.statustext.append((time.monotonic(), msg.severity, msg.text))
                del self.statustext[:-20]
            if kind not in types:
                continue
            if component is not None and msg.get_srcComponent() != component and kind != "HEARTBEAT":
                continue
            target = getattr(msg, "target_system", 0)
            if target not in (0, me):
                continue
            return msg

    def vehicle_says(self, since: float) -> str:
        texts = [t for when, _, t in self.statustext if when >= since]
        return f" (vehicle says: {texts[-1]})" if texts else ""


class PymavlinkSession:
    """A mission session with one vehicle over pymavlink (context manager)."""

    def __init__(self, url: str, options: LinkOptions):
        self.url = url
        self.options = options
        self.link = MavlinkConnection(url, options)
        self.vehicle: Vehicle | None = None

    def __enter__(self):
        self.link.open()
        try:
            self.vehicle = wait_vehicle(self.link, self.options)
        except BaseException:
            self.link.close()
            raise
        return self

    def __exit__(self, *exc):
        self.link.close()

    # -- helpers
    def _recv(self, types, timeout):
        return self.link.recv(types, timeout, system=self.vehicle.system, component=self.vehicle.component)

    def _target(self):
        return self.vehicle.system, self.vehicle.component

    def _who(self) -> str:
        return f"system {self.vehicle.system}"

    def _item_msg(self, it: MissionItem, mission_type: int):
        return self.link.mav.mission_item_int_encode(*self._target(), it.seq, it.frame, it.command, it.current,
                                                     it.autocontinue, it.param1, it.param2, it.param3, it.param4,
                                                     it.x, it.y, it.z, mission_type)

    # -- the protocol
    def upload_items(self, items, *, mission_type: int = 0, progress=None) -> TransferStats:
        """Upload ``items`` (seq = position); see :meth:`_upload_once` for one attempt.

        The vehicle drives an upload, so a vehicle that stops requesting has given up (MAVSDK's server after 5
        of its own retries, ArduPilot after its upload timeout); answering nothing more would hang, and sending
        an unrequested item corrupts the mission on MAVSDK's server (it appends whatever arrives). The upload is
        then restarted from MISSION_COUNT, up to ``restarts`` times. When the last item got no MISSION_ACK the
        mission is read back: if it is ours, the ACK was lost and the upload is done.
        """
        stats = TransferStats(items=len(items))
        t0 = time.monotonic()
        restarts = 0
        while True:
            try:
                self._upload_once(items, mission_type, stats, progress, t0)
                break
            except _Stalled as exc:
                if exc.after_last:
                    back = self.download_items(mission_type=mission_type)
                    if _same_upload(items, back, self.vehicle.autopilot or "generic"):
                        stats.notes.append("the final MISSION_ACK was lost; the read-back shows the mission")
                        break
                restarts += 1
                if restarts > self.options.restarts:
                    raise LinkError(f"{exc} (restarted the upload {restarts - 1} times)") from None
                stats.notes.append(f"restarted the upload: {exc}")
        stats.seconds = time.monotonic() - t0
        return stats

    def _upload_once(self, items, mission_type, stats, progress, t0) -> None:
        o = self.options
        n = len(items)
        count_msg = self.link.mav.mission_count_encode(*self._target(), n, mission_type)
        self.link.send(count_msg)
        highest = -1
        misses = 0
        while True:
            msg = self._recv(("MISSION_REQUEST_INT", "MISSION_REQUEST", "MISSION_ACK"), o.ack_timeout_s)
            if msg is None:
                misses += 1
                if highest < 0:
                    if misses > o.retries:
                        raise LinkError(f"{self._who()} did not answer MISSION_COUNT: timeout after "
                                        f"{o.retries + 1} tries of {o.ack_timeout_s:g} s{self.link.vehicle_says(t0)}")
                    self.link.send(count_msg)
                    stats.resends += 1
                elif misses > o.retries:
                    stage = (f"stopped requesting items after item {highest} of {n}" if highest < n - 1 else
                             "did not acknowledge the last item (no MISSION_ACK)")
                    raise _Stalled(f"{self._who()} {stage} for {(o.retries + 1) * o.ack_timeout_s:g} s"
                                   f"{self.link.vehicle_says(t0)}", after_last=highest >= n - 1)
                continue
            if getattr(msg, "mission_type", 0) != mission_type:
                continue
            if msg.get_type() == "MISSION_ACK":
                if msg.type == MAV_MISSION_ACCEPTED:
                    if highest >= n - 1:
                        return
                    continue  # the end of an earlier, abandoned transfer
                if msg.type in (MAV_MISSION_INVALID_SEQUENCE, MISSION_OPERATION_CANCELLED) and highest >= 0:
                    continue  # ArduPilot's answer to a duplicate; a cancelled earlier transfer
                says = self.link.vehicle_says(t0)
                where = "to MISSION_COUNT" if highest < 0 else f"after item {highest}"
                text = f"{self._who()} rejected the mission {where}: {result_name(msg.type)}{says}"
                if msg.type == MAV_MISSION_NO_SPACE and highest < 0:
                    raise NoSpaceError(text, says)
                raise LinkError(text)
            seq = msg.seq
            if not 0 <= seq < n:
                raise LinkError(f"{self._who()} requested item {seq} of a {n}-item mission")
            if msg.get_type() == "MISSION_REQUEST" and "legacy MISSION_REQUEST" not in stats.notes:
                stats.notes.append("legacy MISSION_REQUEST")
            self.link.send(self._item_msg(items[seq], mission_type))
            misses = 0
            if seq <= highest:
                stats.resends += 1
            else:
                highest = seq
                if progress:
                    progress("upload", seq + 1, n)

    def download_items(self, *, mission_type: int = 0, progress=None) -> list[MissionItem]:
        """Read the vehicle's mission: MISSION_REQUEST_LIST, then each item with MISSION_REQUEST_INT.

        Each request is repeated every ``ack_timeout_s``, ``retries`` times; a vehicle that stops answering
        has given up its side, so the download starts over from the list, up to ``restarts`` times.
        """
        t0 = time.monotonic()
        restarts = 0
        while True:
            try:
                return self._download_once(mission_type, progress, t0)
            except _Stalled as exc:
                restarts += 1
                if restarts > self.options.restarts:
                    raise LinkError(f"{exc} (restarted the download {restarts - 1} times)") from None

    def _download_once(self, mission_type, progress, t0) -> list[MissionItem]:
        mav = self.link.mav
        req = mav.mission_request_list_encode(*self._target(), mission_type)
        msg = self._exchange(req, ("MISSION_COUNT",), "MISSION_REQUEST_LIST", t0,
                             accept=lambda m: getattr(m, "mission_type", 0) == mission_type)
        n = msg.count
        items = []
        for seq in range(n):
            req = mav.mission_request_int_encode(*self._target(), seq, mission_type)
            try:
                msg = self._exchange(req, ("MISSION_ITEM_INT", "MISSION_ITEM"), f"MISSION_REQUEST_INT {seq}", t0,
                                     accept=lambda m, s=seq: m.seq == s and
                                     getattr(m, "mission_type", 0) == mission_type)
            except _NoAnswer as exc:
                raise _Stalled(str(exc)) from None
            if msg.get_type() == "MISSION_ITEM":  # float degrees from an old vehicle
                x, y = int(round(msg.x * 1e7)), int(round(msg.y * 1e7))
            else:
                x, y = msg.x, msg.y
            items.append(item_from_wire(msg.seq, msg.frame, msg.command, msg.current, msg.autocontinue, msg.param1,
                                        msg.param2, msg.param3, msg.param4, x, y, msg.z, mission_type))
            if progress:
                progress("download", seq + 1, n)
        self.link.send(mav.mission_ack_encode(*self._target(), MAV_MISSION_ACCEPTED, mission_type))
        return items

    def clear(self, *, mission_type: int = 0) -> None:
        """MISSION_CLEAR_ALL, answered by MISSION_ACK."""
        t0 = time.monotonic()
        req = self.link.mav.mission_clear_all_encode(*self._target(), mission_type)
        msg = self._exchange(req, ("MISSION_ACK",), "MISSION_CLEAR_ALL", t0,
                             accept=lambda m: getattr(m, "mission_type", 0) == mission_type)
        if msg.type != MAV_MISSION_ACCEPTED:
            raise LinkError(f"{self._who()} refused MISSION_CLEAR_ALL: {result_name(msg.type)}"
                            f"{self.link.vehicle_says(t0)}")

    def _exchange(self, request, answers, what: str, t0: float, accept):
        """Send ``request`` until one of ``answers`` passing ``accept`` arrives (an error ACK raises)."""
        o = self.options
        for _ in range(o.retries + 1):
            self.link.send(request)
            deadline = time.monotonic() + o.ack_timeout_s
            while True:
                msg = self._recv((*answers, "MISSION_ACK"), max(0.0, deadline - time.monotonic()))
                if msg is None:
                    break
                if msg.get_type() == "MISSION_ACK" and "MISSION_ACK" not in answers:
                    if msg.type != MAV_MISSION_ACCEPTED and getattr(msg, "mission_type", 0) == \
                            getattr(request, "mission_type", 0):
                        raise LinkError(f"{self._who()} answered {what} with {result_name(msg.type)}"
                                        f"{self.link.vehicle_says(t0)}")
                    continue
                if accept(msg):
                    return msg
        raise _NoAnswer(f"{self._who()} did not answer {what}: timeout after {o.retries + 1} tries of "
                        f"{o.ack_timeout_s:g} s{self.link.vehicle_says(t0)}")


def wait_vehicle(link: MavlinkConnection, options: LinkOptions) -> Vehicle:
    """Wait for the vehicle's HEARTBEAT (see the module docstring for which one counts)."""
    deadline = time.monotonic() + options.heartbeat_timeout_s
    heard = {}
    while True:
        left = deadline - time.monotonic()
        msg = link.recv(("HEARTBEAT",), left) if left > 0 else None
        if msg is None:
            want = f"system {options.target_system}" if options.target_system is not None else "a vehicle"
            others = ", ".join(f"system {s}" for s in sorted(heard)) if heard else "nothing"
            hint = f" (heard {others}; check --target-system)" if heard else " (heard nothing; check --connect, " \
                                                                             "the vehicle and its link)"
            raise LinkError(f"no HEARTBEAT from {want} on {link.url} within {options.heartbeat_timeout_s:g} s{hint}")
        src, comp = msg.get_srcSystem(), msg.get_srcComponent()
        if msg.autopilot == MAV_AUTOPILOT_INVALID or msg.type == MAV_TYPE_GCS or \
                src == options.source_system and comp == options.source_component:
            continue  # another ground station, a companion computer, or our own echo
        heard[src] = msg
        if options.target_system is not None and src != options.target_system:
            continue
        if options.target_component is not None and comp != options.target_component:
            continue
        return Vehicle(src, comp, int(msg.autopilot), int(msg.type))
