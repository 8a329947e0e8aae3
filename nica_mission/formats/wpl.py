"""QGC WPL 110 text missions (``.waypoints``, ``.txt``), as Mission Planner, MAVProxy and QGC read them.

Layout (MAVLINK.md): a first line ``QGC WPL 110``, then one tab-separated line per item::

    INDEX CURRENT FRAME COMMAND P1 P2 P3 P4 LAT LON ALT AUTOCONTINUE

Line 0 is the home position: for ArduPilot it is the mission's seq-0 item itself; for PX4 (which has no home
item) it is written from ``Mission.home`` and read back into it. Latitude and longitude are written with 8
decimals, which holds MISSION_ITEM_INT's 1e-7 degree grid exactly (pymavlink's ``mavwp`` writes 6 and loses
up to 5e-7 degree); the home line carries ``Mission.home`` in full (a .plan's plannedHomePosition is not on
that grid); the other numbers are written in Python's shortest exact form. NaN is written ``0`` in an
ArduPilot file: Mission Planner rejects a line holding NaN (pymavlink issue #1096) and ArduPilot stores an
unused NaN parameter as 0 (seen on ArduCopter 4.7 SITL: tests/test_link.py); a PX4 or generic file keeps
``nan`` (PX4 reads a NaN yaw as "keep the heading", 0 as north).

Read as pymavlink's ``MAVWPLoader`` reads it (mavwp.py ``_read_waypoints_v110``): lines starting with ``#``
are comments, blank lines are skipped, fields are split on any white space, the items are numbered in file
order whatever their INDEX (pymavlink renumbers on ``add``), and a line-0 command 0 (Mission Planner's home)
is NAV_WAYPOINT.

Fence and rally points are WPL 110 files of their own (pymavlink's MissionItemProtocol_Fence / _Rally save
and load them so: every line a fence item 5000-5004, or a rally point 5100, no home line). A file holding
only fence (rally) items reads as a Mission with no items and that fence (rally points); a mission with a
fence or rally points is written as ``NAME.waypoints`` plus ``NAME.fence.waypoints`` and
``NAME.rally.waypoints`` beside it, which :func:`read_wpl` reads back with it.

The format records neither the autopilot, the vehicle type nor the speeds: :func:`read_wpl` takes the
autopilot and vehicle type as arguments (default ArduPilot multirotor) and leaves the speeds at the Mission
defaults. QGC's import of this format turns terrain-frame items into another frame (QGC issue #10596): use
.plan files with QGC.
"""

from __future__ import annotations

import math
import os

from ..mission import Mission, MissionItem, renumber
from . import atomic_write
from ._fields import GLOBAL_FRAMES, file_jump_offset, file_xy, shift_jumps

HEADER = "QGC WPL 110"


def _num(v: float, nan: str = "nan") -> str:
    v = float(v)
    if math.isnan(v):
        return nan
    if math.isinf(v):
        raise ValueError("Inf cannot be written to a mission file")
    return repr(v)


def _line(index: int, it: MissionItem, *, nan: str = "nan", latlon: tuple[float, float] | None = None) -> str:
    if latlon is None:
        latlon = tuple(f"{v:.8f}" if it.frame in GLOBAL_FRAMES else _num(v, nan) for v in file_xy(it))
    else:
        # 8 decimals where they hold the value exactly, else every digit: the home line reads back exactly
        latlon = tuple(f"{v:.8f}" if float(f"{v:.8f}") == float(v) else repr(float(v)) for v in latlon)
    fields = [str(index), "1" if index == 0 else "0", str(it.frame), str(it.command),
              *(_num(v, nan) for v in it.params), *latlon, _num(it.z, nan), str(int(it.autocontinue))]
    return "\t".join(fields)


def nan_token(autopilot: str) -> str:
    """How NaN is written: 0 for ArduPilot (module docstring), nan otherwise."""
    return "0" if autopilot == "ardupilot" else "nan"


def dumps_wpl(mission: Mission) -> str:
    """The QGC WPL 110 text of ``mission``'s items (line 0 is home); fence and rally are :func:`dumps_items`."""
    from ..mission import deg_e7, home_item

    _refuse_unwritable(mission)
    nan = nan_token(mission.autopilot)
    # Line 0 is home for every autopilot: without a home item, DO_JUMP targets move by one (file_jump_offset).
    items = list(mission.items) if mission.has_home_item else [home_item(mission.home),
                                                               *shift_jumps(mission.items, file_jump_offset(False))]
    h = items[0]
    exact = (h.x, h.y) == (deg_e7(mission.home[0]), deg_e7(mission.home[1])) and h.frame in GLOBAL_FRAMES
    lines = [_line(0, h, nan=nan, latlon=mission.home[:2] if exact else None)]
    lines += [_line(i, it, nan=nan) for i, it in enumerate(items[1:], start=1)]
    return "\n".join([HEADER, *lines]) + "\n"


def dumps_items(items, *, nan: str = "nan") -> str:
    """A WPL 110 file of fence or rally items: every line an item, numbered from 0 (pymavlink's layout)."""
    return "\n".join([HEADER, *(_line(i, it, nan=nan) for i, it in enumerate(items))]) + "\n"


def _refuse_unwritable(mission: Mission) -> None:
    """An altitude QGC computes from its terrain (AltitudeMode 3 with params[6] null) has no value to write."""
    from ..errors import FormatError
    from ..mavlink import POSITIONED

    for it in mission.mission_items:
        if it.command in POSITIONED and it.frame in GLOBAL_FRAMES and math.isnan(it.z):
            what = (" (QGC's calculated-above-terrain altitude, AltitudeMode 3, not yet computed in the file)"
                    if it.seq in mission.metadata.get("above_terrain_m", {}) else "")
            raise FormatError(f"item seq {it.seq}: the altitude is missing{what}: a QGC WPL file needs a number; "
                              "open and save the plan in QGC with terrain data first")


def companion_paths(path) -> tuple[str, str]:
    """The fence and rally files written beside a mission file ``NAME.ext``: ``NAME.fence.ext``,
    ``NAME.rally.ext``."""
    stem, ext = os.path.splitext(os.fspath(path))
    return f"{stem}.fence{ext}", f"{stem}.rally{ext}"


def write_wpl(path, mission: Mission) -> None:
    """Write ``mission`` as a QGC WPL 110 file, atomically, with its fence and rally files beside it (if any).

    A mission with no items but a fence (rally points) is written as a fence (rally) file."""
    from ..fence import fence_items, rally_items

    nan = nan_token(mission.autopilot)
    fence, rally = fence_items(mission.fence), rally_items(mission.rally)
    if not mission.items:
        if bool(fence) == bool(rally):
            from ..errors import FormatError

            raise FormatError(f"{path}: nothing to write (no items)" if not fence else
                              f"{path}: a WPL file holds a fence or rally points, not both, when there is no "
                              "mission: write a .plan, or a mission with items")
        atomic_write(path, dumps_items(fence or rally, nan=nan))
        return
    text = dumps_wpl(mission)
    fence_path, rally_path = companion_paths(path)
    for extra, items in ((fence_path, fence), (rally_path, rally)):
        if items:
            atomic_write(extra, dumps_items(items, nan=nan))
        elif os.path.exists(extra):
            os.unlink(extra)   # a stale fence beside the new mission would be read back with it
    atomic_write(path, text)


def read_wpl(path, *, autopilot: str | None = None, vehicle_type: str | None = None) -> Mission:
    """Read a QGC WPL 110 file; ``autopilot`` (default ``"ardupilot"``) decides what line 0 is (module doc).

    A mission file's fence and rally files beside it (:func:`companion_paths`) are read with it."""
    from dataclasses import replace

    from .plan import _read_text

    where = os.fspath(path)
    mission = loads_wpl(_read_text(path), where=where, autopilot=autopilot, vehicle_type=vehicle_type,
                        name=os.path.splitext(os.path.basename(where))[0])
    if mission.items:
        fence_path, rally_path = companion_paths(path)
        extra = {}
        for key, extra_path in (("fence", fence_path), ("rally", rally_path)):
            if not os.path.exists(extra_path):
                continue
            beside = loads_wpl(_read_text(extra_path), where=extra_path, autopilot=autopilot)
            if beside.items or (key == "fence" and beside.rally) or (key == "rally" and not beside.fence.empty):
                from ._fields import fail

                fail(extra_path, f"read beside {where} as its {key} file, but it holds "
                                 f"{'mission items' if beside.items else 'the other kind of items'}")
            extra[key] = getattr(beside, key)
        if extra:
            mission = replace(mission, **extra)
    return mission


def loads_wpl(text: str, *, where: str = "<waypoints>", autopilot: str | None = None,
              vehicle_type: str | None = None, name: str = "") -> Mission:
    """Parse QGC WPL 110 text; see :func:`read_wpl`. Every number is one MISSION_ITEM_INT can carry
    (:mod:`nica_mission.wire`)."""
    from ..wire import check_mission

    mission = _loads_wpl(text, where=where, autopilot=autopilot, vehicle_type=vehicle_type, name=name)
    check_mission(mission, where)
    return mission


def _loads_wpl(text: str, *, where: str, autopilot: str | None, vehicle_type: str | None, name: str) -> Mission:
    from ..fence import FENCE_COMMANDS, MAV_MISSION_TYPE_FENCE, MAV_MISSION_TYPE_RALLY, RALLY_COMMANDS
    from ..fence import fence_from_items, rally_from_items
    from ..mavlink import MAV_CMD_NAV_WAYPOINT
    from ._fields import as_int, fail, make_item

    autopilot = autopilot or "ardupilot"
    if autopilot not in ("ardupilot", "px4", "generic"):
        fail(where, f"unknown autopilot {autopilot!r} (ardupilot, px4 or generic)")
    vehicle_type = vehicle_type or "multirotor"
    lines = text.lstrip("\ufeff").splitlines()
    if not lines or lines[0].strip() != HEADER:
        first = lines[0].strip()[:40] if lines else ""
        fail(where, f"not a QGC WPL 110 file: the first line is {first!r}, expected {HEADER!r}")
    from ..wire import check_count

    check_count(sum(1 for ln in lines[1:] if ln.strip() and not ln.startswith("#")), where, what="item lines")
    items, home_text = [], None
    for lineno, line in enumerate(lines[1:], start=2):
        if line.startswith("#") or not line.strip():
            continue
        lw = f"{where}: line {lineno}"
        fields = line.split()
        if len(fields) != 12:
            fail(lw, f"expected 12 fields (tab- or space-separated), found {len(fields)}")
        as_int(lw, "index", fields[0], 0, 65535, text=True)   # pymavlink numbers items in file order
        as_int(lw, "current", fields[1], 0, 1, text=True)
        command = fields[3]
        if not items and command.strip() == "0":
            command = str(MAV_CMD_NAV_WAYPOINT)   # Mission Planner's home line (mavwp.py)
        items.append(make_item(lw, frame=fields[2], command=command, params=fields[4:8], x=fields[8],
                               y=fields[9], z=fields[10], autocontinue=fields[11], text=True))
        if home_text is None:
            home_text = (fields[8], fields[9])
    if not items:
        fail(where, "no items (line 0, the home position, is required)")
    fence_like = [it.command in FENCE_COMMANDS for it in items]
    rally_like = [it.command in RALLY_COMMANDS for it in items]
    if all(fence_like) or all(rally_like):
        from dataclasses import replace

        if all(fence_like):
            typed = [replace(it, mission_type=MAV_MISSION_TYPE_FENCE) for it in items]
            return Mission(items=(), home=(0.0, 0.0, 0.0), autopilot=autopilot, vehicle_type=vehicle_type,
                           name=name, fence=fence_from_items(typed, where=where))
        typed = [replace(it, mission_type=MAV_MISSION_TYPE_RALLY) for it in items]
        return Mission(items=(), home=(0.0, 0.0, 0.0), autopilot=autopilot, vehicle_type=vehicle_type, name=name,
                       rally=rally_from_items(typed, where=where))
    mixed = [k for k, (f, r) in enumerate(zip(fence_like, rally_like)) if f or r]
    if mixed:
        k = mixed[0]
        fail(where, f"item {k} is a {'fence' if fence_like[k] else 'rally'} item (command {items[k].command}) in a "
                    "mission file: fence and rally points go in files of their own (pymavlink's layout)")
    h = items[0]
    home = (float(home_text[0]), float(home_text[1]), h.z) if h.frame in GLOBAL_FRAMES else (h.x / 1e7, h.y / 1e7,
                                                                                              h.z)
    if autopilot != "ardupilot":
        items = shift_jumps(items[1:], -file_jump_offset(False))
    return Mission(items=renumber(items), home=home, autopilot=autopilot, vehicle_type=vehicle_type, name=name)
