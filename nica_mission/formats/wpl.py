"""QGC WPL 110 text missions (``.waypoints``, ``.txt``), as Mission Planner, MAVProxy and QGC read them.

Layout (MAVLINK.md): a first line ``QGC WPL 110``, then one tab-separated line per item::

    INDEX CURRENT FRAME COMMAND P1 P2 P3 P4 LAT LON ALT AUTOCONTINUE

Line 0 is the home position: for ArduPilot it is the mission's seq-0 item itself; for PX4 (which has no home
item) it is written from ``Mission.home`` and read back into it. Latitude and longitude are written with 8
decimals, which holds MISSION_ITEM_INT's 1e-7 degree grid exactly (pymavlink's ``mavwp`` writes 6 and loses
up to 5e-7 degree); the other numbers are written in Python's shortest exact form (``nan`` for NaN), so a
write and a read give the same items bit for bit.

The format records neither the autopilot, the vehicle type nor the speeds: :func:`read_wpl` takes the
autopilot as an argument (default ArduPilot, the format's home) and leaves the rest at the Mission defaults.
QGC's import of this format turns terrain-frame items into another frame (QGC issue #10596): use .plan files
with QGC.
"""

from __future__ import annotations

import math
import os

from ..mission import Mission, MissionItem, renumber
from . import atomic_write
from ._fields import GLOBAL_FRAMES, file_jump_offset, file_xy, shift_jumps

HEADER = "QGC WPL 110"


def _num(v: float) -> str:
    v = float(v)
    if math.isnan(v):
        return "nan"
    if math.isinf(v):
        raise ValueError("Inf cannot be written to a mission file")
    return repr(v)


def _line(index: int, it: MissionItem) -> str:
    fields = [str(index), "1" if index == 0 else "0", str(it.frame), str(it.command),
              _num(it.param1), _num(it.param2), _num(it.param3), _num(it.param4),
              *(f"{v:.8f}" if it.frame in GLOBAL_FRAMES else _num(v) for v in file_xy(it)), _num(it.z),
              str(int(it.autocontinue))]
    return "\t".join(fields)


def dumps_wpl(mission: Mission) -> str:
    """The QGC WPL 110 text of ``mission`` (line 0 is home)."""
    from ..mission import home_item

    # Line 0 is home for every autopilot: without a home item, DO_JUMP targets move by one (file_jump_offset).
    items = list(mission.items) if mission.has_home_item else [home_item(mission.home),
                                                               *shift_jumps(mission.items, file_jump_offset(False))]
    return "\n".join([HEADER, *(_line(i, it) for i, it in enumerate(items))]) + "\n"


def write_wpl(path, mission: Mission) -> None:
    """Write ``mission`` as a QGC WPL 110 file, atomically."""
    atomic_write(path, dumps_wpl(mission))


def read_wpl(path, *, autopilot: str | None = None) -> Mission:
    """Read a QGC WPL 110 file; ``autopilot`` (default ``"ardupilot"``) decides what line 0 is (module doc)."""
    from .plan import _read_text

    where = os.fspath(path)
    return loads_wpl(_read_text(path), where=where, autopilot=autopilot,
                     name=os.path.splitext(os.path.basename(where))[0])


def loads_wpl(text: str, *, where: str = "<waypoints>", autopilot: str | None = None, name: str = "") -> Mission:
    """Parse QGC WPL 110 text; see :func:`read_wpl`."""
    from ._fields import as_int, fail, make_item

    autopilot = autopilot or "ardupilot"
    if autopilot not in ("ardupilot", "px4", "generic"):
        fail(where, f"unknown autopilot {autopilot!r} (ardupilot, px4 or generic)")
    lines = text.lstrip("\ufeff").splitlines()
    if not lines or lines[0].strip() != HEADER:
        first = lines[0].strip()[:40] if lines else ""
        fail(where, f"not a QGC WPL 110 file: the first line is {first!r}, expected {HEADER!r}")
    items = []
    for lineno, line in enumerate(lines[1:], start=2):
        if not line.strip():
            continue
        lw = f"{where}: line {lineno}"
        fields = line.rstrip("\r\n").split("\t")
        if len(fields) != 12:
            fields = line.split()  # hand-edited files often use spaces
        if len(fields) != 12:
            fail(lw, f"expected 12 tab-separated fields, found {len(fields)}")
        index = as_int(lw, "index", fields[0], 0, 65535, text=True)
        if index != len(items):
            fail(lw, f"index {index} out of sequence (expected {len(items)})")
        as_int(lw, "current", fields[1], 0, 1, text=True)
        items.append(make_item(lw, frame=fields[2], command=fields[3], params=fields[4:8], x=fields[8],
                               y=fields[9], z=fields[10], autocontinue=fields[11], text=True))
    if not items:
        fail(where, "no items (line 0, the home position, is required)")
    h = items[0]
    home = (h.x / 1e7, h.y / 1e7, h.z)
    if autopilot != "ardupilot":
        items = shift_jumps(items[1:], -file_jump_offset(False))
    return Mission(items=renumber(items), home=home, autopilot=autopilot, name=name)
