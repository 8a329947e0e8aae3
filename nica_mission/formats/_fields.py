"""Checks shared by the mission file readers: one MISSION_ITEM_INT's fields, validated with one-line errors.

Every message starts with ``where`` (file and item) and names the field and the problem, so the CLI can show
it as is.
"""

from __future__ import annotations

import math

from ..errors import FormatError
from ..mavlink import AUTOPILOT_NAMES, FRAME_KIND, ITEM_FRAMES, VEHICLE_NAMES
from ..mission import NAN, MissionItem, deg_e7

MAV_CMD_DO_JUMP = 177

#: MAV_FRAME values a mission item may use: the global frames and MAV_FRAME_MISSION (commands with no position)
FRAME_NAMES = ITEM_FRAMES
#: frames whose x/y are latitude/longitude
GLOBAL_FRAMES = frozenset(FRAME_KIND)
# MAV_TYPE families QGC may write (MAV_TYPE enum, common.xml), read as the closest vehicle type we model.
_MULTIROTOR_TYPES = {2, 3, 4, 13, 14, 15, 29}
_FIXED_WING_TYPES = {1, 16, 19, 20, 21, 22, 23, 24, 25}  # VTOLs fly their missions as fixed wings


def fail(where: str, problem: str):
    raise FormatError(f"{where}: {problem}")


def as_int(where: str, name: str, value, lo: int, hi: int, *, text: bool = False) -> int:
    """An integer field within [lo, hi]: a JSON number, or with ``text`` a token of a text file."""
    if isinstance(value, bool):
        fail(where, f"{name} must be an integer, not {str(value).lower()}")
    if isinstance(value, str) and text:
        try:
            value = int(value)
        except ValueError:
            fail(where, f"{name} {value!r} is not an integer")
    if isinstance(value, float) and value.is_integer():
        value = int(value)
    if not isinstance(value, int):
        fail(where, f"{name} must be an integer, not {_show(value)}")
    if not lo <= value <= hi:
        fail(where, f"{name} {value} is out of range [{lo}, {hi}]")
    return value


def as_float(where: str, name: str, value, *, nan_ok: bool, text: bool = False) -> float:
    """A number field; ``None`` (JSON null) and ``nan`` (text) mean NaN, allowed only where ``nan_ok``."""
    if value is None:
        value = math.nan
    elif isinstance(value, str) and text:
        try:
            value = float(value)
        except ValueError:
            fail(where, f"{name} {value!r} is not a number")
    elif isinstance(value, bool) or not isinstance(value, (int, float)):
        fail(where, f"{name} must be a number, not {_show(value)}")
    value = float(value)
    if math.isinf(value):
        fail(where, f"{name} is infinite (or too large for any float)")
    if math.isnan(value):
        if not nan_ok:
            fail(where, f"{name} is missing (null or NaN)")
        # The one NaN object mission.py uses: dataclass equality compares fields as tuples, which treat
        # identical objects as equal, so a read-back Mission equals the one written.
        return NAN
    return value


def _show(value) -> str:
    if value is None:
        return "null"
    if isinstance(value, (list, dict)):
        return type(value).__name__
    return repr(value)


def check_latlon(where: str, lat: float, lon: float) -> None:
    if not -90.0 <= lat <= 90.0:
        fail(where, f"latitude {lat:g} is outside [-90, 90]")
    if not -180.0 <= lon <= 180.0:
        fail(where, f"longitude {lon:g} is outside [-180, 180]")


def make_item(where: str, *, frame, command, params, x, y, z, autocontinue, text: bool = False) -> MissionItem:
    """Validated MissionItem (seq 0, not current: the reader renumbers the whole list).

    ``params`` are param1..4 (NaN allowed, as MAVLink's "use the default"); ``x``/``y`` are degrees for the
    global frames (scaled by 1e7 into MISSION_ITEM_INT's x/y) and plain param5/param6 otherwise
    (:func:`wire_xy`). ``text``: the values are tokens of a text file, not JSON values.
    """
    frame = as_int(where, "frame", frame, 0, 255, text=text)
    if frame not in FRAME_NAMES:
        fail(where, f"unknown or unsupported frame {frame} (supported: "
                    + ", ".join(f"{k} {v}" for k, v in FRAME_NAMES.items()) + ")")
    command = as_int(where, "command", command, 0, 65535, text=text)
    p = [as_float(where, f"param{i + 1}", v, nan_ok=True, text=text) for i, v in enumerate(params)]
    is_global = frame in GLOBAL_FRAMES
    xf = as_float(where, "latitude" if is_global else "param5", x, nan_ok=not is_global, text=text)
    yf = as_float(where, "longitude" if is_global else "param6", y, nan_ok=not is_global, text=text)
    # MISSION_ITEM_INT's x/y are int32 and cannot hold NaN: "unused" is 0 there.
    xf, yf = (0.0 if math.isnan(xf) else xf), (0.0 if math.isnan(yf) else yf)
    if is_global:
        check_latlon(where, xf, yf)
    else:
        for name, v in (("param5", xf), ("param6", yf)):
            if not v.is_integer() or abs(v) > 2**31 - 1:
                fail(where, f"{name} {v:g} in frame {frame} ({FRAME_NAMES[frame]}) travels unscaled in "
                            "MISSION_ITEM_INT's int32 x/y: it must be a whole number within int32")
    zf = as_float(where, "altitude", z, nan_ok=not is_global, text=text)
    if isinstance(autocontinue, bool):
        autocontinue = int(autocontinue)
    autocontinue = as_int(where, "autocontinue", autocontinue, 0, 1, text=text)
    x, y = wire_xy(frame, xf, yf)
    item = MissionItem(0, frame, command, 0, autocontinue, p[0], p[1], p[2], p[3], x, y, zf)
    from ..wire import check_item

    check_item(item, where, check_seq=False)   # a number MISSION_ITEM_INT cannot carry is refused on reading
    return item


def wire_xy(frame: int, param5: float, param6: float) -> tuple[int, int]:
    """MISSION_ITEM_INT's x/y for a file's (or MISSION_ITEM's float) param5/param6.

    Global frames carry degrees * 1e7; every other frame (MAV_FRAME_MISSION for DO_ commands) carries the
    plain number, as QGC's PlanManager, MAVSDK's mission_import.cpp and ArduPilot's AP_Mission (e.g.
    ``digicam_control.shooting_cmd = packet.x``) read it.
    """
    if frame in GLOBAL_FRAMES:
        return deg_e7(param5), deg_e7(param6)
    return int(round(param5)), int(round(param6))


def file_xy(item: MissionItem) -> tuple[float, float]:
    """A file's param5/param6 of an item: the inverse of :func:`wire_xy`."""
    if item.frame in GLOBAL_FRAMES:
        return item.x / 1e7, item.y / 1e7
    return float(item.x), float(item.y)


def autopilot_name(where: str, code) -> str:
    code = as_int(where, "firmwareType", code, 0, 255)
    if code not in AUTOPILOT_NAMES:
        fail(where, f"firmwareType {code} is not supported (3 ArduPilot, 12 PX4, 0 generic)")
    return AUTOPILOT_NAMES[code]


def vehicle_family(code: int) -> str | None:
    """The vehicle type we model for a MAV_TYPE, or None."""
    if code in VEHICLE_NAMES:
        return VEHICLE_NAMES[code]
    if code in _MULTIROTOR_TYPES:
        return "multirotor"
    if code in _FIXED_WING_TYPES:
        return "fixed_wing"
    return None


def vehicle_name(where: str, code) -> str:
    code = as_int(where, "vehicleType", code, 0, 255)
    family = vehicle_family(code)
    if family is not None:
        return family
    fail(where, f"vehicleType {code} is not supported (1 fixed wing, 2 quadrotor, or another multirotor/VTOL)")


def file_jump_offset(has_home_item: bool) -> int:
    """What a file's DO_JUMP target adds to the vehicle's seq: files count the planned home as item 0.

    QGC numbers a mission from its planned home (item 0) for every firmware: a .plan's DO_JUMP param1 is the
    target's ``doJumpId`` (QGC's MissionController resolves it to that numbering on load), a QGC WPL 110
    file's line 0 is home; for a vehicle without a home item (PX4) QGC subtracts 1 from DO_JUMP param1 when
    it uploads (PlanManager::writeMissionItems). With a home item (ArduPilot) the numberings agree. PX4 jumps
    to the seq its param1 names, counted from 0 without home (seen on PX4 1.15 SITL).
    """
    return 0 if has_home_item else 1


def shift_jumps(items, delta: int) -> list[MissionItem]:
    """``items`` with every DO_JUMP target (param1) moved by ``delta``."""
    from dataclasses import replace

    return [replace(it, param1=it.param1 + delta) if it.command == MAV_CMD_DO_JUMP else it for it in items]
