"""QGroundControl .plan files (JSON), as QGC's PlanManager and MAVSDK's importer read them.

Layout (MAVLINK.md): ``fileType "Plan"``, ``version 1``, ``groundStation``, ``mission`` (``version 2``,
``firmwareType``, ``vehicleType``, ``cruiseSpeed``, ``hoverSpeed``, ``globalPlanAltitudeMode``,
``plannedHomePosition [lat, lon, alt_amsl]``, ``items``), ``geoFence`` and ``rallyPoints`` (both required by
MAVSDK's importer). Each item is a ``SimpleItem`` with ``params`` [p1, p2, p3, p4, lat, lon, alt]; NaN is
written as ``null`` (a bare NaN literal is not JSON). The home item of an ArduPilot mission is not listed:
it is ``plannedHomePosition``, and QGC (and MAVSDK) insert it as item 0 on upload.

Read with QGC's meaning (QGC src/MissionManager: MissionItem.cc, SimpleMissionItem.cc,
TransectStyleComplexItem.cc, GeoFenceController.cc, RallyPointController.cc):

* QGC's older item layouts are converted as MissionItem::_convertJsonV1ToV2 / V2ToV3 do: ``param1``..``param4``
  keys (type ``missionItem``), and ``coordinate [lat, lon, alt]`` beside 4 ``params``.
* ``AltitudeMode`` 3 (QGC's "calculated above terrain"): QGC uploads the item in MAV_FRAME_GLOBAL at its
  terrain height under the item plus ``Altitude``, recomputed on every load from its terrain server
  (``params[6]`` is null until then). We keep the item in frame 0, ``params[6]`` as its z, and record
  ``Altitude`` in ``Mission.metadata["above_terrain_m"]`` (by seq); where ``params[6]`` is null the flight
  model flies it at the DTM height plus ``Altitude``, the DTM standing in for QGC's terrain.
* Survey and CorridorScan complex items (TransectStyleComplexItem) are read as the items QGC stored for them
  (``TransectStyleComplexItem.Items``), which are what QGC uploads. StructureScan and landing patterns store
  no items (QGC generates them on upload): they are refused, naming the item.
* ``geoFence`` polygons and circles (with ``inclusion``) and ``breachReturn``, and ``rallyPoints.points``
  (altitudes above home) become :class:`~nica_mission.fence.Geofence` and
  :class:`~nica_mission.fence.RallyPoint`.

Our own extension: a top-level ``nicaMission`` object records the DTM the mission was planned (or followed) on,
so that ``validate``, ``show``, ``follow`` and ``rehearse`` of the file need no ``--dtm``::

    "nicaMission": {"version": 1, "dtm": [{"path": "../dtm/x.tif", "absolutePath": "/.../dtm/x.tif",
                                           "bytes": 1069310, "sha256": "..."}]}

one entry per file (the tiles of a mosaic in order), ``path`` relative to the .plan's folder where it can be
(a moved clone still finds its DTM), ``absolutePath`` as the fallback, size and SHA-256 to tell a changed DTM
from the one the plan was proven on. QGC tolerates it: PlanMasterController::loadFromFile validates the header
and the ``mission``/``geoFence``/``rallyPoints`` keys only (extra top-level keys are left for plugins'
pre/postLoadFromJson), and MAVSDK's importer reads only those too; QGC drops the key when it saves the plan
again. Read into ``Mission.metadata["dtm"]`` as a :class:`DtmRecord`.
"""

from __future__ import annotations

import hashlib
import json
import math
import os
from dataclasses import dataclass, replace

from ..mavlink import (AUTOPILOT_CODES, MAV_FRAME_GLOBAL, MAV_FRAME_GLOBAL_RELATIVE_ALT, MAV_FRAME_GLOBAL_TERRAIN_ALT,
                       VEHICLE_CODES, rules_for)
from ..fence import FenceCircle, FencePolygon, Geofence, RallyPoint
from ..mission import Mission
from . import atomic_write
from ._fields import file_jump_offset, shift_jumps
from ._fields import file_xy

# QGroundControlQmlGlobal::AltMode (QGC source): 1 Relative, 2 Absolute, 4 TerrainFrame; 0 Mixed.
ALT_MODE_FOR_FRAME = {MAV_FRAME_GLOBAL_RELATIVE_ALT: 1, MAV_FRAME_GLOBAL: 2, MAV_FRAME_GLOBAL_TERRAIN_ALT: 4}
ALT_MODE_MIXED = 0
ALT_MODE_CALC_ABOVE_TERRAIN = 3


def _num(v: float):
    """JSON value of a float parameter: null for NaN, an int when integral (as QGC writes)."""
    v = float(v)
    if math.isnan(v):
        return None
    if math.isinf(v):
        raise ValueError("Inf cannot be written to a .plan")
    return int(v) if v.is_integer() and abs(v) < 2**53 else v


#: the top-level key of our extension object (module docstring)
EXTENSION_KEY = "nicaMission"
EXTENSION_VERSION = 1


@dataclass(frozen=True)
class DtmFile:
    """One recorded DTM file: where to look (relative to the .plan's folder, resolved; then the absolute
    path written), its size and SHA-256 when the plan was written."""

    relative: str | None     # the recorded relative path, resolved against the .plan's folder (None if absent)
    absolute: str              # the recorded absolute path
    recorded: str              # the path as the file gives it (for messages)
    size_bytes: int
    sha256: str


@dataclass(frozen=True)
class DtmRecord:
    """The DTM a .plan records (``nicaMission.dtm``): one file, or the tiles of a mosaic in order."""

    files: tuple[DtmFile, ...]


_HASHES: dict = {}


def file_sha256(path: str) -> str:
    """SHA-256 of a file, remembered per (path, size, mtime) within a process (a batch writes many plans on
    one DTM)."""
    st = os.stat(path)
    key = (os.path.abspath(path), st.st_size, st.st_mtime_ns)
    if key not in _HASHES:
        h = hashlib.sha256()
        with open(path, "rb") as fh:
            for chunk in iter(lambda: fh.read(1 << 20), b""):
                h.update(chunk)
        _HASHES[key] = h.hexdigest()
    return _HASHES[key]


def _dtm_entries(dtm, plan_path: str | None) -> list[dict] | None:
    """``nicaMission.dtm`` for a mission's metadata["dtm"]: paths (a DTM or a mosaic's tiles) as given to the
    planner, or the :class:`DtmRecord` read from a file (rewritten against the new file's folder)."""
    if dtm is None:
        return None
    if isinstance(dtm, DtmRecord):
        paths = [f.relative if f.relative and os.path.isfile(f.relative) else f.absolute for f in dtm.files]
        known = {p: (f.size_bytes, f.sha256) for p, f in zip(paths, dtm.files)}
    else:
        paths, known = [dtm] if isinstance(dtm, (str, os.PathLike)) else list(dtm), {}
    folder = os.path.dirname(os.path.abspath(plan_path)) if plan_path is not None else None
    out = []
    for p in paths:
        a = os.path.abspath(os.fspath(p))
        if a in known or not os.path.isfile(a):
            size, digest = known.get(a, known.get(p, (None, None)))
            if size is None:
                return None          # nothing we can vouch for: record nothing rather than a wrong DTM
        else:
            size, digest = os.path.getsize(a), file_sha256(a)
        entry = {"absolutePath": a, "bytes": size, "sha256": digest}
        # relative only where the plan and the DTM share a folder below the root (a clone, a project folder):
        # "../../../work/x.tif" from /tmp would find nothing after a move that the absolute path does not
        common = os.path.commonpath([a, folder]) if folder is not None and _same_drive(a, folder) else None
        if common is not None and os.path.dirname(common) != common:
            entry["path"] = os.path.relpath(a, folder).replace(os.sep, "/")
        out.append(dict(sorted(entry.items())))
    return out


def _same_drive(a: str, b: str) -> bool:
    return os.path.splitdrive(a)[0].lower() == os.path.splitdrive(b)[0].lower()


def read_dtm_record(doc: dict, where: str, plan_path: str | None) -> DtmRecord | None:
    """``nicaMission.dtm`` of a .plan, if any (module docstring); a malformed one is an error naming it."""
    from ._fields import as_int, fail

    ext = doc.get(EXTENSION_KEY)
    if ext is None:
        return None
    w = f"{where}: {EXTENSION_KEY}"
    if not isinstance(ext, dict):
        fail(w, "must be a JSON object")
    entries = ext.get("dtm")
    if entries is None:
        return None
    if not isinstance(entries, list) or not entries:
        fail(w, "dtm must be a non-empty list of {path, absolutePath, bytes, sha256}")
    folder = os.path.dirname(os.path.abspath(plan_path)) if plan_path is not None else None
    files = []
    for k, e in enumerate(entries, start=1):
        ew = f"{w}.dtm[{k - 1}]"
        if not isinstance(e, dict):
            fail(ew, "must be a JSON object")
        a, r, digest = e.get("absolutePath"), e.get("path"), e.get("sha256")
        if not isinstance(a, str) or not a or not os.path.isabs(a):
            fail(ew, "absolutePath must be an absolute path")
        if r is not None and (not isinstance(r, str) or not r):
            fail(ew, "path must be a path relative to the plan's folder")
        if not isinstance(digest, str) or len(digest) != 64 or any(c not in "0123456789abcdef" for c in digest):
            fail(ew, "sha256 must be 64 lower-case hex digits")
        size = as_int(ew, "bytes", e.get("bytes"), 0, 2**63 - 1)
        rel = (os.path.normpath(os.path.join(folder, r)) if folder is not None else None) if r else None
        files.append(DtmFile(rel, a, r or a, size, digest))
    return DtmRecord(tuple(files))


def plan_dict(mission: Mission, path: str | None = None) -> dict:
    """The .plan document of a mission; ``path`` (the file it goes to) makes the DTM record's relative path."""
    items = []
    modes = set()
    # doJumpId n is the n-th listed item; a DO_JUMP names its target by that id (file_jump_offset).
    listed = shift_jumps(mission.mission_items, file_jump_offset(mission.has_home_item))
    above = mission.metadata.get("above_terrain_m", {})
    first = 1 if mission.has_home_item else 0
    for n, it in enumerate(listed, start=1):
        agl = above.get(n - 1 + first)
        mode = ALT_MODE_CALC_ABOVE_TERRAIN if agl is not None else ALT_MODE_FOR_FRAME.get(it.frame)
        modes.add(mode)
        entry = {
            "AMSLAltAboveTerrain": None,
            "Altitude": _num(it.z if agl is None else agl),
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
    dtm = _dtm_entries(mission.metadata.get("dtm"), path)
    extension = {EXTENSION_KEY: {"dtm": dtm, "version": EXTENSION_VERSION}} if dtm else {}
    return {
        "fileType": "Plan",
        "geoFence": fence_dict(mission.fence),
        "groundStation": "nica-mission",
        "mission": {
            "cruiseSpeed": _num(mission.cruise_speed_mps),
            "firmwareType": AUTOPILOT_CODES.get(mission.autopilot, 0),
            "globalPlanAltitudeMode": global_mode,
            "hoverSpeed": _num(mission.hover_speed_mps),
            "items": items,
            "plannedHomePosition": [_num(lat), _num(lon), _num(alt)],
            "vehicleType": mav_type_of(mission),
            "version": 2,
        },
        "rallyPoints": {"points": [[_num(p.lat_deg), _num(p.lon_deg), _num(p.alt_m)] for p in mission.rally],
                        "version": 2},
        "version": 1,
        **extension,
    }


def mav_type_of(mission: Mission) -> int:
    """The MAV_TYPE a file records: the one read from a file when it still names this vehicle type (a VTOL's
    20 stays 20), else the vehicle type's own (1 fixed wing, 2 quadrotor)."""
    from ._fields import vehicle_family

    if mission.mav_type is not None and vehicle_family(mission.mav_type) == mission.vehicle_type:
        return mission.mav_type
    return VEHICLE_CODES.get(mission.vehicle_type, 2)


def fence_dict(fence: Geofence) -> dict:
    """QGC's geoFence section (GeoFenceController::save: version 2, polygons and circles at version 1)."""
    out = {"circles": [{"circle": {"center": [_num(c.center[0]), _num(c.center[1])], "radius": _num(c.radius_m)},
                        "inclusion": c.inclusion, "version": 1} for c in fence.circles],
           "polygons": [{"inclusion": p.inclusion, "polygon": [[_num(a), _num(b)] for a, b in p.vertices],
                         "version": 1} for p in fence.polygons],
           "version": 2}
    if fence.breach_return is not None:
        out["breachReturn"] = [_num(v) for v in fence.breach_return]
    return out


def dumps_plan(mission: Mission, path: str | None = None) -> str:
    return json.dumps(plan_dict(mission, path), indent=4, allow_nan=False) + "\n"


def write_plan(path, mission: Mission) -> None:
    """Write ``mission`` as a .plan file, atomically (with its DTM record when ``metadata["dtm"]`` names one)."""
    atomic_write(path, dumps_plan(mission, os.fspath(path)))


# ----- reading --------------------------------------------------------------------------------------------
def read_plan(path) -> Mission:
    """Read a .plan file (ours or QGC-made) into a :class:`Mission`.

    Items, complex items, fence and rally points are read with QGC's meaning (module docstring); what cannot
    be followed is refused with a :class:`~nica_mission.errors.FormatError` naming the item and the construct,
    never dropped. For an ArduPilot plan the items start with a home item at seq 0
    built from ``plannedHomePosition`` (what QGC uploads), so writing and reading a Mission gives it back.
    The mission's ``name`` is the file name without extension (a .plan has no name field).
    """
    text = _read_text(path)
    return loads_plan(text, where=os.fspath(path), name=os.path.splitext(os.path.basename(path))[0],
                      path=os.fspath(path))


def _read_text(path) -> str:
    from ..errors import FormatError
    from . import read_input

    try:
        return read_input(path).decode("utf-8")
    except UnicodeDecodeError:
        raise FormatError(f"{path}: not a text file (not UTF-8)") from None


def json_int(token: str):
    """A JSON integer: exact up to 30 digits; beyond, a float (infinite past float's range), which the field
    checks refuse with the field's name. Python's ``int()`` refuses more than 4,300 digits with a ValueError
    (a traceback), and no mission field needs more than a uint32."""
    return int(token) if len(token) <= 30 else float(token)


def _no_constant(token: str):
    from ..errors import FormatError

    raise FormatError(f"bare {token} literal, which is not JSON (NaN must be written as null)")


def loads_plan(text: str, *, where: str = "<plan>", name: str = "", path: str | None = None) -> Mission:
    """Parse the text of a .plan file; see :func:`read_plan`. ``where`` prefixes every error message; ``path``
    (the file's) resolves the relative path of its DTM record."""
    from ..errors import FormatError
    from ..mission import renumber
    from ..mission import home_item
    from ._fields import as_float, as_int, autopilot_name, check_latlon, fail, vehicle_name

    if not text.strip():
        fail(where, "empty file")
    try:
        doc = json.loads(text, parse_constant=_no_constant, parse_int=json_int)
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

    raw_items = m["items"]
    if not isinstance(raw_items, list):
        fail(where, "mission.items must be a list")
    from ..wire import check_count

    check_count(len(raw_items) + rules_for(autopilot).home_item, where)   # before parsing them (the end checks again)
    items = [home_item(home)] if rules_for(autopilot).home_item else []
    first = len(items)
    jump_ids, above = [], {}
    for n, entry in enumerate(raw_items, start=1):
        iw = f"{where}: mission item {n}"
        if not isinstance(entry, dict):
            fail(iw, "not a JSON object")
        kind = entry.get("type")
        if kind == "ComplexItem":
            for sub_n, sub in enumerate(_complex_items(iw, entry), start=1):
                sw = f"{iw} ({entry.get('complexItemType')} item {sub_n})"
                it, jid, agl = _simple_item(sw, sub, len(jump_ids) + 1)
                if agl is not None:
                    above[len(items)] = agl
                items.append(it)
                # QGC resolves DO_JUMP targets among the top-level simple items only (MissionController
                # _loadJsonMissionFileV2): an item inside a complex item is no target
                jump_ids.append(-len(items) - 1)
            continue
        it, jid, agl = _simple_item(iw, entry, len(jump_ids) + 1)
        if agl is not None:
            above[len(items)] = agl
        items.append(it)
        jump_ids.append(jid)
    fence, rally = read_fence(doc, where), read_rally(doc, where)
    if not items and fence.empty and not rally:
        fail(where, "the mission has no items")   # (a plan of a fence or rally points alone is one)
    items = _resolve_jumps(where, items, jump_ids, home_first=first == 1)
    code = as_int(where, "vehicleType", m["vehicleType"], 0, 255)
    metadata = {"above_terrain_m": above} if above else {}
    record = read_dtm_record(doc, where, path)
    if record is not None:
        metadata["dtm"] = record
    mission = Mission(items=renumber(items), home=home, autopilot=autopilot, vehicle_type=vehicle, name=name,
                      fence=fence, rally=rally, mav_type=None if code == VEHICLE_CODES[vehicle] else code,
                      metadata=metadata, **speeds)
    from ..wire import check_mission

    check_mission(mission, where)   # counts and fence/rally values MISSION_ITEM_INT must carry
    return mission


# QGC's ComplexItem types whose generated items are in the file (TransectStyleComplexItem::_save)
_TRANSECT_TYPES = {"survey": "Survey", "CorridorScan": "CorridorScan"}


def _complex_items(iw: str, entry: dict) -> list:
    """The stored items of a Survey or CorridorScan: what QGC uploads for it."""
    from ._fields import fail

    ctype = entry.get("complexItemType")
    if ctype not in _TRANSECT_TYPES:
        why = {"StructureScan": "QGC stores no items for a structure scan (it generates them from the polygon "
                                "and layers on upload)",
               "fwLandingPattern": "QGC stores no items for a fixed-wing landing pattern (it generates them on "
                                   "upload)",
               "vtolLandingPattern": "QGC stores no items for a VTOL landing pattern (it generates them on "
                                     "upload)"}.get(ctype, "an unknown complex item type")
        fail(iw, f"complex item {ctype!r} cannot be read: {why}; in QGC, convert it to waypoints (or save the "
                 "plan as .waypoints), then read that file")
    transect = entry.get("TransectStyleComplexItem")
    sub = transect.get("Items") if isinstance(transect, dict) else None
    if not isinstance(sub, list) or not sub:
        fail(iw, f"{_TRANSECT_TYPES[ctype]} complex item holds no generated items "
                 "(TransectStyleComplexItem.Items): open and save the plan in QGC so it writes them")
    return sub


def _simple_item(iw: str, entry, default_id: int):
    """(MissionItem, doJumpId, AGL of a calculated-above-terrain item or None) of one SimpleItem, in any of
    QGC's layouts (module docstring)."""
    from ._fields import as_float, as_int, fail, make_item

    if not isinstance(entry, dict):
        fail(iw, "not a JSON object")
    kind = entry.get("type")
    if kind not in ("SimpleItem", "missionItem"):
        fail(iw, f"unsupported item type {json.dumps(kind)} (expected \"SimpleItem\")")
    for key in ("command", "frame"):
        if key not in entry:
            fail(iw, f"missing field {key}")
    params = entry.get("params")
    if params is None and all(f"param{i}" in entry for i in range(1, 5)):   # QGC's V1 layout
        params = [entry[f"param{i}"] for i in range(1, 5)]
    if "coordinate" in entry:                                              # QGC's V2 layout
        coord = entry["coordinate"]
        if not isinstance(coord, list) or len(coord) != 3:
            fail(iw, "coordinate must be [latitude, longitude, altitude]")
        if not isinstance(params, list) or len(params) != 4:
            fail(iw, "params must be a list of 4 numbers beside coordinate (QGC's older layout)")
        params = [*params, *coord]
    if params is None:
        fail(iw, "missing field params")
    if not isinstance(params, list) or len(params) != 7:
        fail(iw, "params must be a list of 7 numbers (null for NaN)")
    auto = entry.get("autoContinue", True)
    if not isinstance(auto, bool):
        fail(iw, f"autoContinue must be true or false, not {json.dumps(auto)}")
    jid = as_int(iw, "doJumpId", entry.get("doJumpId", default_id), 0, 2**31 - 1)
    agl = None
    z = params[6]
    if entry.get("AltitudeMode") == ALT_MODE_CALC_ABOVE_TERRAIN:
        agl = as_float(iw, "Altitude (AltitudeMode 3, calculated above terrain)", entry.get("Altitude"),
                       nan_ok=False)
        if as_int(iw, "frame", entry["frame"], 0, 255) != MAV_FRAME_GLOBAL:
            fail(iw, f"AltitudeMode 3 (calculated above terrain) in frame {entry['frame']}: QGC writes it in "
                     "frame 0 (AMSL)")
        z = params[6] if params[6] is not None else math.nan
        item = make_item(iw, frame=entry["frame"], command=entry["command"], params=params[:4], x=params[4],
                         y=params[5], z=0.0, autocontinue=auto)
        return replace(item, z=as_float(iw, "altitude", z, nan_ok=True)), jid, agl
    return (make_item(iw, frame=entry["frame"], command=entry["command"], params=params[:4], x=params[4],
                      y=params[5], z=z, autocontinue=auto), jid, agl)


def read_fence(doc: dict, where: str) -> Geofence:
    """The ``geoFence`` section (QGC GeoFenceController / QGCFencePolygon / QGCFenceCircle layouts)."""
    from ._fields import as_float, check_latlon, fail

    section = doc.get("geoFence")
    if section is None:
        return Geofence()
    if not isinstance(section, dict):
        fail(where, "geoFence must be a JSON object")

    def latlon(w, pair):
        if not isinstance(pair, list) or len(pair) < 2:
            fail(w, "must be [latitude, longitude]")
        lat, lon = (as_float(w, n, v, nan_ok=False) for n, v in zip(("latitude", "longitude"), pair[:2]))
        check_latlon(w, lat, lon)
        return lat, lon

    polys, circles = [], []
    for k, p in enumerate(section.get("polygons") or [], start=1):
        w = f"{where}: geoFence polygon {k}"
        if not isinstance(p, dict) or not isinstance(p.get("polygon"), list):
            fail(w, "must be an object with a polygon list of [latitude, longitude]")
        verts = tuple(latlon(f"{w} vertex {j}", v) for j, v in enumerate(p["polygon"], start=1))
        if len(verts) < 3:
            fail(w, f"has {len(verts)} vertices; a fence polygon needs at least 3")
        polys.append(FencePolygon(verts, _inclusion(w, p)))
    for k, c in enumerate(section.get("circles") or [], start=1):
        w = f"{where}: geoFence circle {k}"
        body = c.get("circle") if isinstance(c, dict) else None
        if not isinstance(body, dict):
            fail(w, "must be an object with circle {center, radius}")
        radius = as_float(w, "radius", body.get("radius"), nan_ok=False)
        if radius <= 0:
            fail(w, f"radius {radius:g} m must be positive")
        circles.append(FenceCircle(latlon(f"{w} center", body.get("center")), radius, _inclusion(w, c)))
    ret = section.get("breachReturn")
    breach = None
    if isinstance(ret, list) and len(ret) == 3 and all(v is not None for v in ret[:2]):
        w = f"{where}: geoFence breachReturn"
        breach = (*latlon(w, ret), as_float(w, "altitude", ret[2], nan_ok=True))
    return Geofence(tuple(polys), tuple(circles), breach)


def _inclusion(w: str, obj: dict) -> bool:
    from ._fields import fail

    inc = obj.get("inclusion", True)
    if not isinstance(inc, bool):
        fail(w, f"inclusion must be true or false, not {json.dumps(inc)}")
    return inc


def read_rally(doc: dict, where: str) -> tuple[RallyPoint, ...]:
    """``rallyPoints.points``: [latitude, longitude, altitude above home] each (QGC RallyPointController)."""
    from ._fields import as_float, check_latlon, fail

    section = doc.get("rallyPoints")
    if section is None:
        return ()
    if not isinstance(section, dict):
        fail(where, "rallyPoints must be a JSON object")
    out = []
    for k, p in enumerate(section.get("points") or [], start=1):
        w = f"{where}: rally point {k}"
        if not isinstance(p, list) or len(p) != 3:
            fail(w, "must be [latitude, longitude, altitude above home]")
        lat, lon, alt = (as_float(w, n, v, nan_ok=False) for n, v in zip(("latitude", "longitude", "altitude"), p))
        check_latlon(w, lat, lon)
        out.append(RallyPoint(lat, lon, alt))
    return tuple(out)


def _resolve_jumps(where: str, items: list, jump_ids: list[int], *, home_first: bool) -> list:
    """DO_JUMP param1 (the target's doJumpId, as QGC writes it) -> the target's seq on the vehicle
    (MissionController's load: the first item with that doJumpId)."""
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
        target = int(it.param1)
        # QGC takes the first item with that doJumpId; an id no item has keeps the positional numbering
        # (doJumpId n = the n-th listed item), so that validate reports the jump to nowhere
        n = jump_ids.index(target) + 1 if target in jump_ids else target
        out[k] = replace(it, param1=float(n - 1 + first))
    return out


def _require(obj: dict, where: str, label: str, expected, key: str | None = None) -> None:
    from ._fields import fail

    key = key or label
    if key not in obj:
        fail(where, f"missing field {label}")
    value = obj[key]
    if isinstance(value, bool) or value != expected:
        fail(where, f"unsupported {label} {json.dumps(value)} (expected {expected})")
