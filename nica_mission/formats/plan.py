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

from ..mission import (MAV_FRAME_GLOBAL, MAV_FRAME_GLOBAL_RELATIVE_ALT, MAV_FRAME_GLOBAL_TERRAIN_ALT,
                       AUTOPILOT_CODES, VEHICLE_CODES, Mission)
from . import atomic_write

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
    for n, it in enumerate(mission.mission_items, start=1):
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
                       _num(it.x / 1e7), _num(it.y / 1e7), _num(it.z)],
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
