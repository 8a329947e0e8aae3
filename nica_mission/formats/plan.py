"""QGroundControl .plan files (JSON), as QGC's PlanManager and MAVSDK's importer read them.

Layout (MAVLINK.md): ``fileType "Plan"``, ``version 1``, ``groundStation``, ``mission`` (``version 2``,
``firmwareType``, ``vehicleType``, ``cruiseSpeed``, ``hoverSpeed``, ``globalPlanAltitudeMode``,
``plannedHomePosition [lat, lon, alt_amsl]``, ``items``), ``geoFence`` and ``rallyPoints`` (both required by
MAVSDK's importer). Each item is a ``SimpleItem`` with ``params`` [p1, p2, p3, p4, lat, lon, alt]; NaN is
written as ``null`` (a bare NaN literal is not JSON). The home item of an ArduPilot mission is not listed:
it is ``plannedHomePosition``, and QGC (and MAVSDK) insert it as item 0 on upload.
"""

from __future__ import annotations

import json
import math
from dataclasses import replace

from ..mavlink import (AUTOPILOT_CODES, MAV_FRAME_GLOBAL, MAV_FRAME_GLOBAL_RELATIVE_ALT, MAV_FRAME_GLOBAL_TERRAIN_ALT,
                       VEHICLE_CODES, rules_for)
from ..mission import Mission
from . import atomic_write
from ._fields import file_jump_offset, shift_jumps
from ._fields import file_xy

# QGroundControlQmlGlobal::AltMode (QGC source): 1 Relative, 2 Absolute, 4 TerrainFrame; 0 Mixed.
ALT_MODE_FOR_FRAME = {MAV_FRAME_GLOBAL_RELATIVE_ALT: 1, MAV_FRAME_GLOBAL: 2, MAV_FRAME_GLOBAL_TERRAIN_ALT: 4}
ALT_MODE_MIXED = 0


def _num(v: float):
    """JSON value of a float parameter: null for NaN, an int when integral (as QGC writes)."""
    v = float(v)
    if math.isnan(v):
        return None
    if math.isinf(v):
        raise ValueError("Inf cannot be written to a .plan")
    return int(v) if v.is_integer() and abs(v) < 2**53 else v


def plan_dict(mission: Mission) -> dict:
    items = []
    modes = set()
    # doJumpId n is the n-th listed item; a DO_JUMP names its target by that id (file_jump_offset).
    listed = shift_jumps(mission.mission_items, file_jump_offset(mission.has_home_item))
    for n, it in enumerate(listed, start=1):
        mode = ALT_MODE_FOR_FRAME.get(it.frame)
        modes.add(mode)
        entry = {
            "AMSLAltAboveTerrain": None,
            "Altitude": _num(it.z),
            "AltitudeMode": mode if mode is not None else ALT_MODE_MIXED,
            "autoContinue": bool(it.autocontinue),
            "command": it.command,
            "doJumpId": n,
            "frame": it.frame,
            "params": [_num(it.param1), _num(it.param2), _num(it.param3), _num(it.param4),
                       *(_num(v) for v in file_xy(it)), _num(it.z)],
            "type": "SimpleItem",
        }
        if mode is None:  # a frame QGC has no altitude mode for: leave the decision to the frame field
            del entry["Altitude"], entry["AltitudeMode"], entry["AMSLAltAboveTerrain"]
        items.append(entry)
    global_mode = modes.pop() if len(modes) == 1 and None not in modes else ALT_MODE_MIXED
    lat, lon, alt = mission.home
    return {
        "fileType": "Plan",
        "geoFence": {"circles": [], "polygons": [], "version": 2},
        "groundStation": "nica-mission",
        "mission": {
            "cruiseSpeed": _num(mission.cruise_speed_mps),
            "firmwareType": AUTOPILOT_CODES.get(mission.autopilot, 0),
            "globalPlanAltitudeMode": global_mode,
            "hoverSpeed": _num(mission.hover_speed_mps),
            "items": items,
            "plannedHomePosition": [_num(lat), _num(lon), _num(alt)],
            "vehicleType": VEHICLE_CODES.get(mission.vehicle_type, 2),
            "version": 2,
        },
        "rallyPoints": {"points": [], "version": 2},
        "version": 1,
    }


def dumps_plan(mission: Mission) -> str:
    return json.dumps(plan_dict(mission), indent=4, allow_nan=False) + "\n"


def write_plan(path, mission: Mission) -> None:
    """Write ``mission`` as a .plan file, atomically."""
    atomic_write(path, dumps_plan(mission))


# ----- reading --------------------------------------------------------------------------------------------
def read_plan(path) -> Mission:
    """Read a .plan file (ours or QGC-made) into a :class:`Mission`.

    Only ``SimpleItem`` entries are supported: a complex item (Survey, corridor or structure scan, landing
    pattern) is refused with a :class:`~nica_mission.errors.FormatError` naming it, never dropped, as are
    non-empty geofences and rally points. For an ArduPilot plan the items start with a home item at seq 0
    built from ``plannedHomePosition`` (what QGC uploads), so writing and reading a Mission gives it back.
    The mission's ``name`` is the file name without extension (a .plan has no name field).
    """
    import os

    text = _read_text(path)
    return loads_plan(text, where=os.fspath(path), name=os.path.splitext(os.path.basename(path))[0])


def _read_text(path) -> str:
    from ..errors import FormatError

    try:
        with open(path, encoding="utf-8") as fh:
            return fh.read()
    except UnicodeDecodeError:
        raise FormatError(f"{path}: not a text file (not UTF-8)") from None
    except OSError as exc:
        raise FormatError(f"{path}: cannot read: {exc.strerror or exc}") from None


def _no_constant(token: str):
    from ..errors import FormatError

    raise FormatError(f"bare {token} literal, which is not JSON (NaN must be written as null)")


def loads_plan(text: str, *, where: str = "<plan>", name: str = "") -> Mission:
    """Parse the text of a .plan file; see :func:`read_plan`. ``where`` prefixes every error message."""
    from ..errors import FormatError
    from ..mission import renumber
    from ..mission import home_item
    from ._fields import as_float, as_int, autopilot_name, check_latlon, fail, make_item, vehicle_name

    if not text.strip():
        fail(where, "empty file")
    try:
        doc = json.loads(text, parse_constant=_no_constant)
    except FormatError as exc:
        fail(where, f"not valid JSON: {exc}")
    except json.JSONDecodeError as exc:
        # A string left open can only end at the end of the file (JSON strings hold no raw newlines).
        if exc.pos >= len(text.rstrip()) or exc.msg.startswith("Unterminated string"):
            fail(where, f"truncated JSON (the file ends at line {exc.lineno} before the document is complete)")
        fail(where, f"not valid JSON: {exc.msg} at line {exc.lineno} column {exc.colno}")
    except RecursionError:
        fail(where, "not valid JSON: nested too deeply")
    if not isinstance(doc, dict):
        fail(where, "not a plan: the top level is not a JSON object")
    if doc.get("fileType") != "Plan":
        fail(where, f"not a QGC plan: fileType is {json.dumps(doc.get('fileType'))}, expected \"Plan\"")
    _require(doc, where, "version", 1)
    m = doc.get("mission")
    if not isinstance(m, dict):
        fail(where, "missing field mission (an object)")
    _require(m, where, "mission.version", 2, key="version")
    for key in ("firmwareType", "vehicleType", "plannedHomePosition", "items"):
        if key not in m:
            fail(where, f"missing field mission.{key}")
    autopilot = autopilot_name(where, m["firmwareType"])
    vehicle = vehicle_name(where, m["vehicleType"])
    speeds = {}
    for key, field in (("cruiseSpeed", "cruise_speed_mps"), ("hoverSpeed", "hover_speed_mps")):
        if key in m:
            value = as_float(where, f"mission.{key}", m[key], nan_ok=False)
            if value <= 0:
                fail(where, f"mission.{key} {value:g} must be positive")
            speeds[field] = value
    home = m["plannedHomePosition"]
    if not isinstance(home, list) or len(home) != 3:
        fail(where, "mission.plannedHomePosition must be [latitude, longitude, altitude AMSL]")
    hw = f"{where}: mission.plannedHomePosition"
    home = tuple(as_float(hw, n, v, nan_ok=False) for n, v in zip(("latitude", "longitude", "altitude"), home))
    check_latlon(hw, home[0], home[1])
    _no_fence(doc, where)

    raw_items = m["items"]
    if not isinstance(raw_items, list):
        fail(where, "mission.items must be a list")
    items = [home_item(home)] if rules_for(autopilot).home_item else []
    jump_ids = []
    for n, entry in enumerate(raw_items, start=1):
        iw = f"{where}: mission item {n}"
        if not isinstance(entry, dict):
            fail(iw, "not a JSON object")
        kind = entry.get("type")
        if kind == "ComplexItem":
            fail(iw, f"complex item {entry.get('complexItemType', '?')!r} is unsupported (nica-mission reads "
                     "simple items only; convert it to waypoints in QGC first)")
        if kind != "SimpleItem":
            fail(iw, f"unsupported item type {json.dumps(kind)} (expected \"SimpleItem\")")
        for key in ("command", "frame", "params"):
            if key not in entry:
                fail(iw, f"missing field {key}")
        params = entry["params"]
        if not isinstance(params, list) or len(params) != 7:
            fail(iw, "params must be a list of 7 numbers (null for NaN)")
        auto = entry.get("autoContinue", True)
        if not isinstance(auto, bool):
            fail(iw, f"autoContinue must be true or false, not {json.dumps(auto)}")
        jump_ids.append(as_int(iw, "doJumpId", entry.get("doJumpId", n), 0, 2**31 - 1))
        items.append(make_item(iw, frame=entry["frame"], command=entry["command"], params=params[:4],
                               x=params[4], y=params[5], z=params[6], autocontinue=auto))
    if not items:
        fail(where, "the mission has no items")
    items = _resolve_jumps(where, items, jump_ids, home_first=autopilot == "ardupilot")
    return Mission(items=renumber(items), home=home, autopilot=autopilot, vehicle_type=vehicle, name=name,
                   **speeds)


def _resolve_jumps(where: str, items: list, jump_ids: list[int], *, home_first: bool) -> list:
    """DO_JUMP param1 (the target's doJumpId, as QGC writes it) -> the target's seq on the vehicle."""
    from ._fields import MAV_CMD_DO_JUMP, fail

    first = 1 if home_first else 0
    out = list(items)
    for k in range(first, len(items)):
        it = items[k]
        if it.command != MAV_CMD_DO_JUMP:
            continue
        iw = f"{where}: mission item {k - first + 1}"
        if not float(it.param1).is_integer():
            fail(iw, f"DO_JUMP target {it.param1:g} is not a whole number (a doJumpId)")
        hits = jump_ids.count(int(it.param1))
        if hits != 1:
            fail(iw, f"DO_JUMP to doJumpId {int(it.param1)}, which " +
                 ("no item has" if not hits else f"{hits} items have"))
        out[k] = replace(it, param1=float(jump_ids.index(int(it.param1)) + first))
    return out


def _require(obj: dict, where: str, label: str, expected, key: str | None = None) -> None:
    from ._fields import fail

    key = key or label
    if key not in obj:
        fail(where, f"missing field {label}")
    value = obj[key]
    if isinstance(value, bool) or value != expected:
        fail(where, f"unsupported {label} {json.dumps(value)} (expected {expected})")


def _no_fence(doc: dict, where: str) -> None:
    """A fence or rally points would be lost on conversion and upload: refuse them rather than drop them."""
    from ._fields import fail

    for key, lists in (("geoFence", ("polygons", "circles")), ("rallyPoints", ("points",))):
        section = doc.get(key)
        if section is None:
            continue
        if not isinstance(section, dict):
            fail(where, f"{key} must be a JSON object")
        for name in lists:
            if section.get(name):
                fail(where, f"{key}.{name} is not empty: geofences and rally points are unsupported "
                            "(remove them in QGC first)")
