"""The shapes every link backend shares: options, the vehicle, transfer results, connection strings, and the
:class:`MissionSession` protocol a backend implements.

Nothing here talks to a vehicle; the backends (:mod:`.pymavlink_backend`, :mod:`.mavsdk_backend`) and the API
(:mod:`nica_mission.link`) import from here and never from each other.

Connection strings are pymavlink's and MAVProxy's: ``udp:HOST:PORT`` or ``udpin:HOST:PORT`` (listen),
``udpout:HOST:PORT`` (send to), ``tcp:HOST:PORT`` (connect), ``tcpin:HOST:PORT`` (listen) and a serial device
``/dev/ttyUSB0,57600`` (``,BAUD`` optional, default 57600, the usual telemetry radio rate).
"""

from __future__ import annotations

import hashlib
import re
from dataclasses import dataclass, field
from typing import Protocol

from ..errors import LinkError
from ..mission import MissionItem

MAV_AUTOPILOT_INVALID = 8
MAV_TYPE_GCS = 6
MAV_STATE_ACTIVE = 4
AUTOPILOT_FROM_HEARTBEAT = {3: "ardupilot", 12: "px4"}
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
        import math

        for name in ("ack_timeout_s", "heartbeat_timeout_s", "no_space_retry_s"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise LinkError(f"{name} {v!r}: timeouts must be finite and positive")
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


def check_serial_device(url: str) -> None:
    """Refuse a serial ``--connect`` that names something other than a terminal device.

    pymavlink's ``mavlink_connection`` opens a regular file as a telemetry log (replayed, never timing out),
    runs one whose path holds ``/bin/`` or ends in ``.elf``, and reads ``.bin``/``.log`` as dataflash logs; so
    a serial device is checked here and opened as a serial port only. A path that does not exist (yet) is
    left to the serial port's own error.
    """
    import os
    import stat

    kind, device, _ = parse_connection(url)
    if kind != "serial":
        return
    try:
        mode = os.stat(device).st_mode
    except OSError:
        return
    if not stat.S_ISCHR(mode):
        what = ("a regular file" if stat.S_ISREG(mode) else "a folder" if stat.S_ISDIR(mode) else
                "a FIFO" if stat.S_ISFIFO(mode) else "a socket" if stat.S_ISSOCK(mode) else "not a device")
        raise LinkError(f"--connect {url}: {device} is {what}, not a serial device (connections are "
                        "udp:/udpin:/udpout:/tcp:/tcpin:HOST:PORT or a serial device such as /dev/ttyUSB0,57600; "
                        "telemetry logs are not replayed)")


#: a signing key written out: exactly 64 hexadecimal digits (32 bytes), optionally after 0x
_HEX_KEY = re.compile(r"(?:0[xX])?[0-9a-fA-F]{64}")
#: hexadecimal digits only, at least 32 of them: a key someone meant to type, not a passphrase
_HEXISH = re.compile(r"(?:0[xX])?[0-9a-fA-F]{32,}")


def signing_key_bytes(text: str) -> bytes:
    """A MAVLink 2 signing key (32 bytes) from ``--signing-key``.

    * **A key**: exactly 64 hexadecimal digits (either case, optionally after ``0x``), taken as the 32 bytes
      they spell (the form ArduPilot's SETUP_SIGNING.secret_key and Mission Planner's key list hold).
    * **A passphrase**: anything else, as MAVProxy's ``signing setup PASSPHRASE`` takes it
      (MAVProxy/modules/mavproxy_signing.py, ``passphrase_to_key``): the SHA-256 of its bytes (UTF-8), so the
      same passphrase gives the vehicle's key set up there. Leading and trailing blanks are not part of it.
    * **Refused**: an empty or blank key (it would silently turn signing off), and a string of hex digits only,
      32 or more of them but not 64: that is a mistyped key (63 or 65 digits), which hashed as a passphrase
      would sign with a key nobody set up.
    """
    if text is None or not text.strip():
        raise LinkError("--signing-key: empty key (give 64 hex digits or a passphrase; leave the option out "
                        "to talk unsigned)")
    text = text.strip()
    if _HEX_KEY.fullmatch(text):
        return bytes.fromhex(text[2:] if text[:2] in ("0x", "0X") else text)
    if _HEXISH.fullmatch(text):
        digits = len(text) - (2 if text[:2] in ("0x", "0X") else 0)
        raise LinkError(f"--signing-key: {digits} hex digits: a key is exactly 64 (32 bytes); a passphrase must "
                        "not be hex digits alone")
    return hashlib.sha256(text.encode("utf-8")).digest()


class NoSpaceError(LinkError):
    """MAV_MISSION_NO_SPACE in answer to MISSION_COUNT (ArduPilot before it is ready)."""

    def __init__(self, message: str, vehicle_says: str = ""):
        super().__init__(message)
        self.vehicle_says = vehicle_says


class MissionSession(Protocol):
    """What a backend offers (a context manager; ``vehicle`` is set once entered)."""

    vehicle: Vehicle | None

    def __enter__(self) -> "MissionSession": ...

    def __exit__(self, *exc) -> None: ...

    def upload_items(self, items, *, mission_type: int = 0, progress=None) -> TransferStats: ...

    def download_items(self, *, mission_type: int = 0, progress=None) -> list[MissionItem]: ...

    def clear(self, *, mission_type: int = 0) -> None: ...
