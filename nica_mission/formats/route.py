"""2-D routes to follow: KML / KMZ, GeoJSON, and the horizontal path of a .plan / .waypoints mission.

A route is an ordered list of positions (WGS84 degrees) and, where the file gives them, altitudes with their
reference. ``nica-mission follow`` ignores the altitudes unless ``--keep-alt``; it then treats them as a floor.

What is read
------------
* KML (and KMZ, a zip holding ``doc.kml`` or another ``.kml``): every ``LineString`` (also inside
  ``MultiGeometry``) and ``gx:Track`` in document order, joined into one route; without any, the ``Point``
  placemarks in document order. ``altitudeMode`` sets the altitude reference: ``absolute`` -> AMSL,
  ``relativeToGround`` -> above ground; ``clampToGround`` (KML's default) and the sea-floor modes carry no
  altitude. Namespaces are ignored, so KML 2.0 - 2.3 and namespace-less files read alike.
* GeoJSON (RFC 7946): ``LineString`` and ``MultiLineString`` geometries (bare, in a Feature, a
  FeatureCollection or a GeometryCollection) joined in order; without any, the ``Point`` geometries in order.
  A third coordinate is read as metres AMSL. RFC 7946 defines it as height above the WGS84 ellipsoid, but the
  tools that write GeoJSON tracks almost all write AMSL; the two differ by the geoid undulation (up to ~100 m):
  say which you have before relying on ``--keep-alt``.
* .plan / .waypoints / .txt (through :func:`nica_mission.formats.read_mission`): the mission's home (where the
  vehicle takes off: the route starts there), then the positions of the navigation items (waypoint, takeoff,
  land, loiter, spline), skipping items at 0, 0 (e.g. "land here"). Altitude reference from each item's frame.
  The mission rides along (``Route.mission``): ``follow`` keeps its other commands.

Errors are :class:`~nica_mission.errors.FormatError` with one line naming the file and the problem.
"""

from __future__ import annotations

import json
import math
import os
from dataclasses import dataclass

import numpy as np

from ..errors import FormatError
from ..mavlink import FRAME_KIND, MAV_CMD_NAV_SPLINE_WAYPOINT, POSITIONED

#: commands whose x/y are a position the vehicle flies to (a spline waypoint's too: its route vertex)
_NAV_COMMANDS = POSITIONED | {MAV_CMD_NAV_SPLINE_WAYPOINT}
_FRAME_REF = {code: {"terrain": "agl"}.get(kind, kind) for code, kind in FRAME_KIND.items()}
_KML_REF = {"absolute": "amsl", "relativetoground": "agl"}

ROUTE_EXTENSIONS = (".kml", ".kmz", ".geojson", ".json", ".plan", ".waypoints", ".txt")


@dataclass(frozen=True, eq=False)
class Route:
    """An ordered 2-D path, with the file's altitudes where it has them.

    ``alt_ref`` is ``"amsl"``, ``"agl"`` (above ground), ``"relative"`` (above ``home_amsl_m``), ``"mixed"``
    (several references in one file) or ``None`` (no altitudes); ``alt_m`` is ``None`` exactly when
    ``alt_ref`` is.
    """

    lat_deg: np.ndarray
    lon_deg: np.ndarray
    alt_m: np.ndarray | None = None
    alt_ref: str | None = None
    home_amsl_m: float | None = None
    source: str = "route"
    #: read from a mission file: the mission, and for each route point the index in ``mission_items`` of its
    #: item (-1: the mission's home, the route's first point), so ``follow`` keeps the mission's commands
    mission: object = None
    vertex_items: tuple = ()

    def __len__(self) -> int:
        return len(self.lat_deg)


def read_route(path, *, vehicle: str | None = None) -> Route:
    """Read a route from a KML, KMZ, GeoJSON, .plan or .waypoints file (by extension); ``vehicle`` is the
    vehicle of a .waypoints file (formats.read_mission)."""
    path = os.fspath(path)
    ext = os.path.splitext(path)[1].lower()
    readers = {".kml": _read_kml_file, ".kmz": _read_kmz, ".geojson": _read_geojson, ".json": _read_geojson,
               ".plan": _read_mission_route, ".waypoints": _read_mission_route, ".txt": _read_mission_route}
    if ext not in readers:
        raise FormatError(f"{path}: cannot read a route from a {ext or 'file without extension'} file "
                          f"(known: {', '.join(ROUTE_EXTENSIONS)})")
    if not os.path.exists(path):
        raise FormatError(f"{path}: no such route file")
    if readers[ext] is _read_mission_route:
        return _read_mission_route(path, vehicle=vehicle)
    return readers[ext](path)


def make_route(points, *, alt_ref: str | None, source: str, home_amsl_m: float | None = None) -> Route:
    """A :class:`Route` from ``(lat, lon, alt or None)`` tuples, checked; altitudes kept only if all have one."""
    if len(points) < 2:
        raise FormatError(f"{source}: the route has {len(points)} point{'s' * (len(points) != 1)}; "
                          "at least 2 are needed")
    lat = np.array([p[0] for p in points], float)
    lon = np.array([p[1] for p in points], float)
    for k in range(len(points)):
        if not (math.isfinite(lat[k]) and math.isfinite(lon[k])):
            raise FormatError(f"{source}: point {k + 1}: coordinates must be finite numbers")
        if not -90.0 <= lat[k] <= 90.0:
            raise FormatError(f"{source}: point {k + 1}: latitude {lat[k]:g} is out of range [-90, 90] "
                              "(GeoJSON and KML list longitude first)")
        if not -180.0 <= lon[k] <= 180.0:
            raise FormatError(f"{source}: point {k + 1}: longitude {lon[k]:g} is out of range [-180, 180]")
    alts = [p[2] for p in points]
    if alt_ref is None or any(a is None or not math.isfinite(a) for a in alts):
        return Route(lat, lon, None, None, None, source)
    return Route(lat, lon, np.array(alts, float), alt_ref, home_amsl_m, source)


# ----- KML / KMZ -----------------------------------------------------------------------------------------
def _local(tag) -> str:
    return tag.rsplit("}", 1)[-1] if isinstance(tag, str) else ""


def _child(elem, name: str):
    for c in elem:
        if _local(c.tag) == name:
            return c
    return None


def _alt_mode(elem) -> str | None:
    node = _child(elem, "altitudeMode")
    return None if node is None or not (node.text or "").strip() else (node.text or "").strip().lower()


def _kml_tuples(text: str, where: str):
    out = []
    for k, token in enumerate((text or "").split()):
        parts = token.split(",")
        if len(parts) not in (2, 3):
            raise FormatError(f"{where}: coordinate {k + 1} {token!r} is not lon,lat[,alt]")
        try:
            nums = [float(p) for p in parts]
        except ValueError:
            raise FormatError(f"{where}: coordinate {k + 1} {token!r} is not lon,lat[,alt]") from None
        out.append((nums[1], nums[0], nums[2] if len(nums) == 3 else None))
    return out


def read_kml_text(data: bytes | str, *, source: str = "route.kml") -> Route:
    """Parse KML text; see the module docstring for what is read."""
    import xml.etree.ElementTree as ET

    try:
        root = ET.fromstring(data)
    except ET.ParseError as exc:
        raise FormatError(f"{source}: not valid XML ({exc})") from None
    if _local(root.tag) != "kml":
        raise FormatError(f"{source}: not a KML document (the root element is <{_local(root.tag)}>, not <kml>)")
    lines, points, seen = [], [], set()
    for elem in root.iter():
        name = _local(elem.tag)
        seen.add(name)
        if name == "LineString":
            coords = _child(elem, "coordinates")
            tuples = _kml_tuples(coords.text if coords is not None else "", f"{source}: LineString {len(lines) + 1}")
            if tuples:
                lines.append((tuples, _KML_REF.get(_alt_mode(elem) or "")))
        elif name == "Track":
            tuples = []
            for c in elem:
                if _local(c.tag) == "coord":
                    parts = (c.text or "").split()
                    try:
                        nums = [float(p) for p in parts]
                    except ValueError:
                        nums = []
                    if len(nums) not in (2, 3):
                        raise FormatError(f"{source}: gx:Track coordinate {(c.text or '').strip()!r} is not "
                                          "'lon lat [alt]'")
                    tuples.append((nums[1], nums[0], nums[2] if len(nums) == 3 else None))
            if tuples:
                lines.append((tuples, _KML_REF.get(_alt_mode(elem) or "")))
        elif name == "Placemark":
            pt = _child(elem, "Point")
            if pt is not None:
                coords = _child(pt, "coordinates")
                tuples = _kml_tuples(coords.text if coords is not None else "", f"{source}: Point placemark "
                                     f"{len(points) + 1}")
                if len(tuples) != 1:
                    raise FormatError(f"{source}: Point placemark {len(points) + 1} has {len(tuples)} coordinates")
                points.append((tuples[0], _KML_REF.get(_alt_mode(pt) or "")))
    if lines:
        pts, refs = _join(lines)
    elif len(points) >= 2:
        pts, refs = [p for p, _ in points], {r for _, r in points}
    else:
        other = sorted(seen & {"Polygon", "LinearRing", "Model"})
        found = f" (found only {', '.join(other)})" if other else ""
        raise FormatError(f"{source}: no LineString or gx:Track, and fewer than 2 Point placemarks: "
                          f"nothing to follow{found}")
    return make_route(pts, alt_ref=_one_ref(refs), source=source)


def _join(lines):
    """Concatenate polylines in order, dropping a repeated joint; the set of their altitude references."""
    pts = []
    for tuples, _ in lines:
        if pts and tuples and pts[-1][:2] == tuples[0][:2]:
            tuples = tuples[1:]
        pts.extend(tuples)
    return pts, {r for _, r in lines}


def _one_ref(refs):
    refs = set(refs)
    if None in refs:
        return None
    return refs.pop() if len(refs) == 1 else "mixed"


def _read_kml_file(path) -> Route:
    return read_kml_text(_read_bytes(path), source=path)


def _read_kmz(path) -> Route:
    """The KML of a KMZ archive, read through zipfile with what it may expand to bounded
    (:data:`~nica_mission.formats.MAX_INPUT_BYTES`: a small archive can inflate to gigabytes), and every way
    an archive can be damaged (bad headers, a corrupt deflate stream, a CRC mismatch, an encrypted entry, a
    compression method Python lacks) one line."""
    import io
    import lzma
    import zipfile
    import zlib

    from . import MAX_INPUT_BYTES, read_input

    archive = read_input(path)   # a regular file (not a FIFO) of a bounded size
    name = "?"
    try:
        with zipfile.ZipFile(io.BytesIO(archive)) as zf:
            names = [n for n in zf.namelist() if n.lower().endswith(".kml")]
            if not names:
                raise FormatError(f"{path}: the KMZ archive holds no .kml file")
            # Google Earth writes doc.kml at the root; other tools write one .kml under any name.
            name = next((n for n in names if n.lower() == "doc.kml"), names[0])
            info = zf.getinfo(name)
            if info.file_size > MAX_INPUT_BYTES:
                raise FormatError(f"{path}:{name}: expands to {info.file_size:,} bytes, more than the "
                                  f"{MAX_INPUT_BYTES:,} a route may have")
            with zf.open(info) as fh:   # the header's size may lie: read at most one byte past the bound
                data = fh.read(MAX_INPUT_BYTES + 1)
            if len(data) > MAX_INPUT_BYTES:
                raise FormatError(f"{path}:{name}: expands to more than the {MAX_INPUT_BYTES:,} bytes a route "
                                  "may have")
    except FormatError:
        raise
    except zipfile.BadZipFile as exc:
        raise FormatError(f"{path}: not a KMZ (zip) archive ({exc})") from None
    except (zlib.error, lzma.LZMAError) as exc:   # (bzip2's damage is an OSError, below)
        raise FormatError(f"{path}:{name}: damaged KMZ entry (corrupt compressed data: {exc})") from None
    except NotImplementedError as exc:
        raise FormatError(f"{path}:{name}: unsupported KMZ entry ({exc})") from None
    except RuntimeError as exc:   # zipfile: "File ... is encrypted, password required for extraction"
        raise FormatError(f"{path}:{name}: unreadable KMZ entry ({exc})") from None
    except (EOFError, OSError, ValueError) as exc:   # zipfile: e.g. "negative seek value" from a bad header
        raise FormatError(f"{path}:{name}: damaged KMZ archive ({exc})") from None
    return read_kml_text(data, source=f"{path}:{name}")


def _read_bytes(path) -> bytes:
    from . import read_input

    return read_input(path)


# ----- GeoJSON ---------------------------------------------------------------------------------------------
def read_geojson_text(text: str | bytes, *, source: str = "route.geojson") -> Route:
    """Parse GeoJSON text; see the module docstring for what is read."""
    from .plan import json_int

    try:
        doc = json.loads(text, parse_int=json_int)
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise FormatError(f"{source}: not valid JSON ({exc})") from None
    except RecursionError:
        raise FormatError(f"{source}: not valid JSON: nested too deeply") from None
    geoms = []
    _collect(doc, geoms, source)
    lines, points = [], []
    for kind, coords, where in geoms:
        if kind == "LineString":
            lines.append(_positions(coords, where))
        elif kind == "MultiLineString":
            if not isinstance(coords, list):
                raise FormatError(f"{where}: coordinates must be a list of lines")
            lines.extend(_positions(c, f"{where} line {k + 1}") for k, c in enumerate(coords))
        elif kind == "Point":
            points.extend(_positions([coords], where))
    lines = [ln for ln in lines if ln]
    if lines:
        pts, _ = _join([(ln, None) for ln in lines])
    elif len(points) >= 2:
        pts = points
    else:
        kinds = sorted({k for k, _, _ in geoms} - {"LineString", "MultiLineString", "Point"})
        found = f" (found only {', '.join(kinds)})" if kinds else ""
        raise FormatError(f"{source}: no LineString or MultiLineString, and fewer than 2 Points: "
                          f"nothing to follow{found}")
    return make_route(pts, alt_ref="amsl", source=source)


#: GeometryCollections and Features nested deeper than this are refused (RFC 7946 3.1.8: "SHOULD avoid
#: nested geometry collections"): the walk below recurses once per level
MAX_GEOJSON_DEPTH = 32


def _collect(obj, out, where, depth: int = 0):
    if depth > MAX_GEOJSON_DEPTH:
        raise FormatError(f"{where}: GeoJSON objects nested more than {MAX_GEOJSON_DEPTH} deep")
    if not isinstance(obj, dict):
        raise FormatError(f"{where}: not a GeoJSON object")
    kind = obj.get("type")
    if kind == "FeatureCollection":
        feats = obj.get("features")
        if not isinstance(feats, list):
            raise FormatError(f"{where}: FeatureCollection without a features list")
        for k, f in enumerate(feats):
            _collect(f, out, f"{where}: feature {k + 1}", depth + 1)
    elif kind == "Feature":
        if obj.get("geometry") is not None:
            _collect(obj["geometry"], out, where, depth + 1)
    elif kind == "GeometryCollection":
        geometries = obj.get("geometries")
        if not isinstance(geometries, list):
            raise FormatError(f"{where}: GeometryCollection without a geometries list")
        for k, g in enumerate(geometries):
            _collect(g, out, f"{where}: geometry {k + 1}", depth + 1)
    elif isinstance(kind, str):
        out.append((kind, obj.get("coordinates"), f"{where}: {kind}"))
    else:
        raise FormatError(f"{where}: missing GeoJSON type")


def _positions(coords, where):
    if not isinstance(coords, list):
        raise FormatError(f"{where}: coordinates must be a list of [lon, lat(, alt)] positions")
    out = []
    for k, p in enumerate(coords):
        if (not isinstance(p, list) or len(p) < 2
                or not all(isinstance(c, (int, float)) and not isinstance(c, bool) for c in p)):
            raise FormatError(f"{where}: position {k + 1} is not [lon, lat(, alt)] numbers")
        out.append((float(p[1]), float(p[0]), float(p[2]) if len(p) >= 3 else None))
    return out


def _read_geojson(path) -> Route:
    return read_geojson_text(_read_bytes(path), source=path)


# ----- .plan / .waypoints --------------------------------------------------------------------------------
def _read_mission_route(path, vehicle: str | None = None) -> Route:
    from . import read_mission

    from dataclasses import replace

    mission = read_mission(path, vehicle=vehicle)
    pts, refs, which = [], set(), []
    for k, it in enumerate(mission.mission_items):
        if it.command in _NAV_COMMANDS and (it.x, it.y) != (0, 0):
            ref = _FRAME_REF.get(it.frame)
            refs.add(ref)
            pts.append((it.x / 1e7, it.y / 1e7, float(it.z) if ref else None))
            which.append(k)
    if len(pts) < 2:
        raise FormatError(f"{path}: the mission has {len(pts)} positioned navigation item"
                          f"{'s' * (len(pts) != 1)}; at least 2 are needed to make a route")
    ref = _one_ref(refs)
    if not (mission.home[0] == 0 and mission.home[1] == 0):
        # the vehicle starts at its home: the leg from there to the first item is flown and must be proven
        home_alt = {"amsl": float(mission.home[2])}.get(ref, 0.0) if ref else None
        pts.insert(0, (float(mission.home[0]), float(mission.home[1]), home_alt))
        which.insert(0, -1)
    route = make_route(pts, alt_ref=ref, source=path, home_amsl_m=float(mission.home[2]))
    return replace(route, mission=mission, vertex_items=tuple(which))
