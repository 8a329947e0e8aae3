"""The numbers a MISSION_ITEM_INT can carry: one pure check of a whole transfer before its first byte is sent.

MAVLink's message definitions (common.xml, MISSION_COUNT and MISSION_ITEM_INT): ``count`` and ``seq`` are
uint16, ``frame``, ``current`` and ``autocontinue`` uint8, ``command`` uint16, ``param1..4`` and ``z`` float32,
``x``/``y`` int32 (degrees * 1e7 in a global frame). A value outside its field cannot be packed (pymavlink's
``struct.pack`` raises, or the value wraps), so an upload that met one half-way would leave the vehicle with a
part of the mission: every item is checked first. NaN is a parameter's "use the default" (MAV_CMD docs) and
travels; an infinity or a finite number beyond float32 (3.4e38) means nothing to an autopilot.

This is the link's own check until the one validation layer for numbers that reach the wire (issue 12) takes
its place; it is a pure function so that layer can call it or replace it.
"""

from __future__ import annotations

import math

from ..errors import MissionError
from ..formats._fields import GLOBAL_FRAMES
from ..mavlink import has_location

FLT32_MAX = 3.4028234663852886e38
INT32 = (-2**31, 2**31 - 1)
#: MISSION_COUNT.count is a uint16
MAX_ITEMS = 65535
_UINT = {"frame": 0xFF, "command": 0xFFFF, "current": 0xFF, "autocontinue": 0xFF,
         "mission_type": 0xFF}


def wire_refusal(items, what: str = "the mission") -> str | None:
    """Why ``items`` cannot travel as MISSION_COUNT + MISSION_ITEM_INT, or None when every field fits."""
    n = len(items)
    if n > MAX_ITEMS:
        return (f"{what} has {n} items: MISSION_COUNT carries at most {MAX_ITEMS} (a uint16); no autopilot "
                "stores that many (ArduPilot on a Pixhawk: about 718)")
    for it in items:
        where = f"{what}, item {it.seq}"
        if not 0 <= it.seq < MAX_ITEMS:
            return f"{where}: seq {it.seq} does not fit MISSION_ITEM_INT (0..{MAX_ITEMS - 1}: count is a uint16)"
        for name, top in _UINT.items():
            v = getattr(it, name)
            if not 0 <= v <= top:
                return f"{where}: {name} {v} does not fit MISSION_ITEM_INT (0..{top})"
        for name in ("param1", "param2", "param3", "param4", "z"):
            v = float(getattr(it, name))
            if math.isnan(v):
                continue
            if not math.isfinite(v) or abs(v) > FLT32_MAX:
                return f"{where}: {name} {v!r} is not a number a float32 field can carry (|v| <= 3.4e38)"
        for name, limit in (("x", 90e7), ("y", 180e7)):
            v = getattr(it, name)
            if not INT32[0] <= v <= INT32[1]:
                return f"{where}: {name} {v} does not fit MISSION_ITEM_INT's int32"
            if it.frame in GLOBAL_FRAMES and has_location(it.command) and abs(v) > limit:
                label = "latitude" if name == "x" else "longitude"
                return f"{where}: {label} {v / 1e7:g} degrees is outside +-{limit / 1e7:g}"
    return None


def check_wire(items, what: str = "the mission") -> None:
    """Raise :class:`MissionError` (nothing sent) when :func:`wire_refusal` finds a field that cannot travel."""
    why = wire_refusal(items, what)
    if why is not None:
        raise MissionError(f"{why}: nothing sent")
