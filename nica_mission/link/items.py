"""Mission items on the wire: what is sent to which autopilot, how a downloaded item reads, and how an upload
is compared with its read-back (:func:`compare_items`, knowing what ArduPilot and PX4 store differently)."""

from __future__ import annotations

import math
import struct
from dataclasses import replace

from pymavlink.dialects.v20 import ardupilotmega as _dialect

from ..errors import MissionError
from ..fence import FENCE_RETURN_POINT, MAV_MISSION_TYPE_FENCE, MAV_MISSION_TYPE_RALLY
from ..formats._fields import GLOBAL_FRAMES
from ..mavlink import FRAME_CODES, FRAME_KIND, MAV_CMD_NAV_LAND, MAV_FRAME_MISSION, frame_refusal, rules_for
from ..mission import Mission, MissionItem, home_item, renumber

TERRAIN_FRAMES = frozenset(code for code, kind in FRAME_KIND.items() if kind == "terrain")
# The superseded _INT frames are stored as their plain twins (ArduPilot returns 0/3/10 for 5/6/11).
_FRAME_TWIN = {code: FRAME_CODES[kind] for code, kind in FRAME_KIND.items() if code not in FRAME_CODES.values()}
# The commands ArduPilot stores with a Location (AP_Mission::stored_in_location). It reads every other
# command back in MAV_FRAME_GLOBAL (0), its default in mission_cmd_to_mavlink_int, whatever frame it was sent
# in; x/y are still the plain param5/param6 (seen on ArduCopter 4.7 SITL).
ARDUPILOT_LOCATION_COMMANDS = frozenset(getattr(_dialect, "MAV_CMD_" + name) for name in (
    "NAV_WAYPOINT", "NAV_LOITER_UNLIM", "NAV_LOITER_TURNS", "NAV_LOITER_TIME", "NAV_LAND", "NAV_TAKEOFF",
    "NAV_CONTINUE_AND_CHANGE_ALT", "NAV_LOITER_TO_ALT", "NAV_SPLINE_WAYPOINT", "NAV_GUIDED_ENABLE",
    "DO_SET_HOME", "DO_LAND_START", "DO_GO_AROUND", "DO_SET_ROI", "NAV_VTOL_TAKEOFF", "NAV_VTOL_LAND",
    "NAV_PAYLOAD_PLACE"))


# PX4 v1.15 (src/modules/mavlink/mavlink_mission.cpp, measured on its SITL, README "PX4 rules"):
# * a global item is read back in the _INT twin of its frame (MAV_FRAME_GLOBAL_INT for 0, _RELATIVE_ALT_INT
#   for 3): format_mavlink_mission_item writes the _INT frames whenever the read-back uses MISSION_ITEM_INT;
# * a positioned NAV command keeps only the parameters PX4 stores for it (format_mavlink_mission_item's
#   switch); the others read 0 whatever was sent, NaN included;
# * NAV_LOITER_TIME's param4 (exit cross-track) is kept as a flag: NaN or <= 0 reads 0, > 0 reads 1;
# * DO_JUMP's repeat count is a uint16: -1 reads 65535;
# * RTL, DO_JUMP and DO_CHANGE_SPEED are taken only in MAV_FRAME_MISSION (2); in frame 0 or 3 the upload is
#   answered MAV_MISSION_UNSUPPORTED. Items in frame 2 come back unchanged (params, x, y, z, NaN).
PX4_FRAME_STORED = {0: 5, 3: 6}
PX4_KEPT_PARAMS = {_dialect.MAV_CMD_NAV_WAYPOINT: (1, 2, 4), _dialect.MAV_CMD_NAV_TAKEOFF: (4,),
                   _dialect.MAV_CMD_NAV_LAND: (2, 4), _dialect.MAV_CMD_NAV_LOITER_TIME: (1, 2, 3)}
PX4_MISSION_FRAME_ONLY = frozenset({_dialect.MAV_CMD_NAV_RETURN_TO_LAUNCH, _dialect.MAV_CMD_DO_JUMP,
                                    _dialect.MAV_CMD_DO_CHANGE_SPEED})


def _px4_param_stored(command: int, index: int, sent: float, back: float) -> bool:
    """Is ``back`` what PX4 stores for parameter ``index`` sent as ``sent`` (see the notes above)?"""
    if command in PX4_KEPT_PARAMS and index not in PX4_KEPT_PARAMS[command]:
        if command == _dialect.MAV_CMD_NAV_LOITER_TIME and index == 4:
            return back == (1.0 if sent > 0 else 0.0)
        return back == 0.0
    return command == _dialect.MAV_CMD_DO_JUMP and index == 2 and sent == -1.0 and back == 65535.0


def _ardupilot_frame_2(sent_frame: int, item: MissionItem) -> bool:
    """An item sent in MAV_FRAME_MISSION that ArduPilot reads back as ``item`` in frame 0."""
    return sent_frame == MAV_FRAME_MISSION and item.frame == 0 and item.command not in ARDUPILOT_LOCATION_COMMANDS


def items_for_autopilot(mission: Mission, autopilot: str) -> tuple[MissionItem, ...]:
    """The items to upload to ``autopilot``: ArduPilot gets a home item at seq 0, PX4 and generic do not.

    A mission made for one autopilot is adapted (home item added from ``Mission.home`` or dropped). PX4
    answers a terrain-frame item with MAV_MISSION_UNSUPPORTED_FRAME (seen on PX4 1.15 SITL), so that is
    refused before anything is sent; RTL, DO_JUMP and DO_CHANGE_SPEED, which PX4 takes only in
    MAV_FRAME_MISSION and whose frame means nothing, are sent in frame 2.
    """
    items = list(mission.mission_items)
    from ..mavlink import POSITIONED

    missing = [it.seq for it in items if it.command in POSITIONED and it.frame in GLOBAL_FRAMES and math.isnan(it.z)]
    if missing:
        calc = [s for s in missing if s in mission.metadata.get("above_terrain_m", {})]
        raise MissionError(f"item seq {missing[0]}: the altitude is missing"
                           + (" (QGC's calculated-above-terrain altitude, AltitudeMode 3, not computed in the file: "
                              "open and save the plan in QGC with terrain data)" if calc else "")
                           + f"; {len(missing)} such item{'s' * (len(missing) != 1)}: nothing sent")
    if not rules_for(autopilot).terrain_frame:
        bad = [it.seq for it in items if it.frame in TERRAIN_FRAMES]
        if bad:
            raise MissionError(f"{frame_refusal(autopilot)}, and this mission has {len(bad)}: re-plan with "
                               "--frame amsl (or --frame relative)")
        items = [replace(it, frame=MAV_FRAME_MISSION) if it.command in PX4_MISSION_FRAME_ONLY and
                 it.frame in GLOBAL_FRAMES and not (it.x or it.y) else it for it in items]
    if rules_for(autopilot).home_item:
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
    ``_INT`` frames come back as their plain twins, and an item sent in MAV_FRAME_MISSION comes back in frame 0
    unless ArduPilot stores it with a location. PX4 normalisations (:data:`PX4_FRAME_STORED`,
    :data:`PX4_KEPT_PARAMS`, measured on PX4 1.15 SITL): frames 0/3 come back as 5/6, a NAV command's unstored
    parameters as 0, DO_JUMP's repeat count -1 as 65535. Anything else is a difference.
    """
    out = []
    if len(sent) != len(received):
        out.append(f"item count: sent {len(sent)}, vehicle has {len(received)}")
    ardupilot, px4 = autopilot == "ardupilot", autopilot == "px4"
    for a, b in zip(sent, received):
        if ardupilot and a.seq == 0 and a.mission_type == 0:
            continue
        diffs = []
        if b.seq != a.seq:
            diffs.append(f"seq {b.seq}")
        if a.frame != b.frame and not (ardupilot and (_FRAME_TWIN.get(a.frame) == b.frame
                                                      or _ardupilot_frame_2(a.frame, b))) \
                and not (px4 and PX4_FRAME_STORED.get(a.frame) == b.frame):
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
            if px4 and a.command == b.command and _px4_param_stored(a.command, i, va, vb):
                continue
            diffs.append(f"{name} {va!r} -> {vb!r}")
        if not _same_f32(a.z, b.z):
            # AP_Mission keeps whole centimetres (float metres * 100 truncated to int32), AP_Rally whole metres
            # (RallyLocation int16 alt), AC_PolyFence_loader no altitude for the return point (fence.py)
            step = 1.0001 if a.mission_type == MAV_MISSION_TYPE_RALLY else 0.0101
            if ardupilot and a.mission_type == MAV_MISSION_TYPE_FENCE and a.command == FENCE_RETURN_POINT:
                pass
            elif not (ardupilot and math.isfinite(a.z) and abs(a.z - b.z) < step):
                diffs.append(f"z {a.z!r} -> {b.z!r}")
        if diffs:
            out.append(f"item {a.seq}: " + ", ".join(diffs))
    return out


def mission_from_items(items, autopilot: str, home=None) -> Mission:
    """Downloaded items -> Mission. ArduPilot's seq 0 is its home; otherwise ``home`` (the vehicle's
    HOME_POSITION) or, without one, the first position at altitude 0.

    ArduPilot reads commands it keeps without a location back in frame 0 (:data:`ARDUPILOT_LOCATION_COMMANDS`):
    they are given MAV_FRAME_MISSION again, so that a file shows their x/y as the plain param5/param6 they are.
    PX4 reads global items back in frames 5/6 (:data:`PX4_FRAME_STORED`): they are given the frames 0/3 they
    stand for, the ones QGC's altitude modes and our files name.
    """
    if autopilot == "ardupilot":
        items = [replace(it, frame=MAV_FRAME_MISSION) if _ardupilot_frame_2(MAV_FRAME_MISSION, it)
                 else it for it in items]
    elif autopilot == "px4":
        plain = {v: k for k, v in PX4_FRAME_STORED.items()}
        items = [replace(it, frame=plain[it.frame]) if it.frame in plain else it for it in items]
    items = renumber(items)
    if autopilot == "ardupilot" and items:
        h = items[0]
        home = (h.x / 1e7, h.y / 1e7, float(h.z))
    elif home is None:
        pos = next((it for it in items if it.frame in GLOBAL_FRAMES and (it.x or it.y)), None)
        home = (pos.x / 1e7, pos.y / 1e7, 0.0) if pos else (0.0, 0.0, 0.0)
    if autopilot == "ardupilot" and not items:
        items = renumber([home_item(home)])
    return Mission(items=items, home=home, autopilot=autopilot)
