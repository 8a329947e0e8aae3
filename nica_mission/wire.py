"""What MISSION_ITEM_INT can carry: the one check of every number that reaches the wire format.

MAVLink's mission protocol (common.xml) fixes the field types: ``MISSION_ITEM_INT`` has ``param1..4`` and
``z`` as float32, ``x``/``y`` as int32 (degrees * 1e7 in the global frames), ``seq`` and ``command`` as
uint16, ``frame``, ``current``, ``autocontinue`` and ``mission_type`` as uint8; ``MISSION_COUNT.count`` is a
uint16, so a mission holds at most 65,535 items (seq 0 .. 65,534) of each mission type. A number outside these
types cannot be sent: pymavlink's ``struct.pack`` raises in the middle of an upload, after the items before
it were sent. Every reader, every writer and the link call :func:`check_mission` (or :func:`check_item` /
:func:`check_count`), so a file we read can be written, a file we write can be read back and uploaded, and
nothing fails half-way through a transfer.

NaN is a float32 (MAVLink's "unset" in params); infinity is refused (no file format writes it, and no
autopilot reads a mission item's infinite parameter as anything meant). A float beyond float32's range
(``|v| > 3.4028235e38``, e.g. an altitude of 1e39 or 1e308) is refused: it would reach the vehicle as
infinity.

Beyond the wire, autopilots store fewer items: :func:`capacity_notes` says when a mission exceeds what the
autopilot's usual flight controllers hold (a note, not a refusal: boards differ).
"""

from __future__ import annotations

import math

from .errors import FormatError
from .mavlink import FRAME_KIND

_GLOBAL = frozenset(FRAME_KIND)   # frames whose x/y are latitude/longitude * 1e7

#: MISSION_COUNT.count is a uint16: the most items of one mission type a transfer can announce
MAX_ITEMS = 65535
INT32_MIN, INT32_MAX = -2**31, 2**31 - 1
UINT8_MAX, UINT16_MAX = 255, 65535

#: Items the autopilot's common flight controllers store (including ArduPilot's home at seq 0):
#: * ArduCopter on a board with 16 KB of storage (fmuv2/fmuv3, and SITL): 650 -- StorageManager.cpp's copter
#:   layout gives the mission 2422 + 2132 + 5204 bytes (STORAGE_NUM_AREAS >= 13, the CAN DNA area taking the
#:   rest of the first 16 KB; 6228 before it, whence the 718 its comment still names), AP_Mission::
#:   num_commands_max() = (size - 4 version bytes) / 15 bytes a command = 650, and MissionItemProtocol::
#:   handle_mission_count refuses a larger MISSION_COUNT (MAV_MISSION_NO_SPACE, "Only 650 items are supported",
#:   seen on ArduCopter 4.7 SITL). Boards with 32 KB (STORAGE_NUM_AREAS >= 19: 9842 bytes more) hold 1306;
#:   BRD_SD_MISSION (the mission on the SD card) more.
#: * PX4 on NuttX boards: 2000 -- NUM_MISSIONS_SUPPORTED in src/modules/navigator/navigation.h (UINT16_MAX - 1
#:   on POSIX, i.e. SITL: 65,534 were measured, README "PX4 rules").
TYPICAL_CAPACITY = {"ardupilot": (650, "ArduCopter on a board with 16 KB of storage (StorageManager.cpp, "
                                       "AP_Mission::num_commands_max; more with a bigger board or BRD_SD_MISSION)"),
                    "px4": (2000, "PX4 on a NuttX flight controller (NUM_MISSIONS_SUPPORTED, navigator/navigation.h)")}


class WireError(FormatError):
    """A value MISSION_ITEM_INT (or MISSION_COUNT) cannot carry."""


#: The smallest magnitude float32 rounds to infinity: (2 - 2**-24) * 2**127, halfway between float32's largest
#: value (2 - 2**-23) * 2**127 and 2**128 (round-half-even goes up there). ``struct.pack('<f', v)``, which
#: pymavlink uses, raises OverflowError from there on; below it a value rounds to a finite float32.
FLOAT32_OVERFLOW = (2.0 - 2.0**-24) * 2.0**127


def float32_ok(value: float) -> bool:
    """NaN or a finite number float32 holds (what ``struct.pack('<f', v)`` takes, as pymavlink packs it)."""
    v = float(value)
    return v != v or -FLOAT32_OVERFLOW < v < FLOAT32_OVERFLOW


def _fail(where: str, problem: str):
    raise WireError(f"{where}: {problem}")


def check_count(n: int, where: str, *, what: str = "mission items") -> None:
    """At most :data:`MAX_ITEMS` items of one mission type (MISSION_COUNT.count is a uint16)."""
    if n > MAX_ITEMS:
        _fail(where, f"{n:,} {what}: MAVLink's MISSION_COUNT (a uint16) announces at most {MAX_ITEMS:,}")


_INT_FIELDS = (("frame", 0, UINT8_MAX), ("command", 0, UINT16_MAX), ("current", 0, UINT8_MAX),
               ("autocontinue", 0, UINT8_MAX), ("mission_type", 0, UINT8_MAX), ("x", INT32_MIN, INT32_MAX),
               ("y", INT32_MIN, INT32_MAX))
_FLOAT_FIELDS = (("param1", "param1"), ("param2", "param2"), ("param3", "param3"), ("param4", "param4"),
                 ("z", "altitude"))


def check_item(item, where: str, *, check_seq: bool = True) -> None:
    """Every field of one :class:`~nica_mission.mission.MissionItem` within its MISSION_ITEM_INT type;
    raises :class:`WireError` naming ``where`` and the field. ``check_seq`` False for items not yet numbered."""
    for name, lo, hi in _INT_FIELDS + ((("seq", 0, MAX_ITEMS - 1),) if check_seq else ()):
        value = getattr(item, name)
        if not (type(value) is int and lo <= value <= hi):
            _fail(where, f"{name} {value!r} does not fit MISSION_ITEM_INT's {name} ([{lo}, {hi}])")
    if item.frame in _GLOBAL and not (-900_000_000 <= item.x <= 900_000_000
                                      and -1_800_000_000 <= item.y <= 1_800_000_000):
        _fail(where, f"position {item.x / 1e7:g}, {item.y / 1e7:g} is not a latitude in [-90, 90] and a longitude "
                     f"in [-180, 180] (frame {item.frame} carries degrees * 1e7)")
    for field, label in _FLOAT_FIELDS:
        v = getattr(item, field)
        if not (v != v or -FLOAT32_OVERFLOW < v < FLOAT32_OVERFLOW):
            _fail(where, f"{label} {float(v):g} cannot be sent: MISSION_ITEM_INT's {field} is a float32 (finite, "
                         "|value| < 3.4e38, or NaN)")


def check_items(items, where: str) -> None:
    """A list of items of one mission type: the count, and every item (named by its seq)."""
    items = tuple(items)
    check_count(len(items), where)
    for it in items:
        check_item(it, f"{where}: item seq {it.seq}")


def refusal(items, where: str = "the mission") -> str | None:
    """Why ``items`` cannot travel as MISSION_COUNT + MISSION_ITEM_INT (one line), or None: the link's
    question before the first byte of an upload (same rules as :func:`check_items`)."""
    try:
        check_items(items, where)
    except WireError as exc:
        return str(exc)
    return None


def check_mission(mission, where: str) -> None:
    """A whole :class:`~nica_mission.mission.Mission` as it would be uploaded: its items (with ArduPilot's
    home at seq 0), its fence and its rally points (each its own mission type and count), and its home."""
    from .fence import fence_items, rally_items

    check_items(mission.items, where)
    for what, items in (("fence items", fence_items(mission.fence)), ("rally points", rally_items(mission.rally))):
        check_count(len(items), where, what=what)
        for k, it in enumerate(items):
            check_item(it, f"{where}: {what[:-1]} {k}", check_seq=False)
    for name, value in zip(("latitude", "longitude", "altitude"), mission.home):
        if not float32_ok(value) or math.isnan(value):
            _fail(where, f"home {name} {float(value):g} cannot be sent (float32, finite)")


def capacity_notes(mission) -> list[str]:
    """Notes (not refusals) when the mission holds more items than the autopilot's usual flight controllers
    store (:data:`TYPICAL_CAPACITY`)."""
    cap = TYPICAL_CAPACITY.get(mission.autopilot)
    n = len(mission.items)
    if cap is None or n <= cap[0]:
        return []
    return [f"{n:,} items: more than the {cap[0]:,} that {cap[1]} stores; the upload may be refused "
            "(MAV_MISSION_NO_SPACE)"]
