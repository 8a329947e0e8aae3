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
