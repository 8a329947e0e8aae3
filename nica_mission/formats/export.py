"""Exports for people's map tools: KML (Google Earth) and GeoJSON (QGIS). Write-only: neither format holds a
mission's MAVLink fields, so neither is read back.

KML altitude modes (KML 2.2 ``altitudeMode``)
---------------------------------------------
Each item is drawn where its frame puts the vehicle, without a DTM:

* terrain frame (10, 11) -> ``relativeToGround``: the altitude above the ground under each point, which is
  what the terrain frame means (Google Earth's own terrain stands in for the vehicle's);
* AMSL frame (0, 5) -> ``absolute`` (above mean sea level: the EGM96 geoid of SRTM and ArduPilot heights);
* relative frame (3, 6) -> ``absolute`` at the plan's home altitude + z. Not ``relativeToGround``, even when
  home is on the ground: a relative altitude is above the *home* point, and drawing it above the ground under
  each waypoint would lift the path over every ridge and hide exactly the collisions a picture should show. A
  relative-frame mission without a home altitude (home at 0, 0) cannot be drawn, and is refused.

The path is one LineString per run of items drawn in the same KML mode (a LineString has one; AMSL and relative
items share ``absolute``), extruded to the ground so its height over the terrain shows. Where the mode changes
(terrain frame <-> the others) the leg between the runs cannot be drawn without a DTM, so the runs are joined
by a thin ground-clamped connector.

GeoJSON
-------
RFC 7946 reads a third coordinate as height above the WGS 84 ellipsoid; mission altitudes are above the geoid,
above home or above the terrain, so positions are written 2-D and each item's altitude is a property
(``altitude_m`` and its ``altitude_reference``: "amsl", "home" or "terrain"; ``alt_amsl_m`` where the frame
fixes it). Features: the path (LineString), each positioned item (Point) and the home (Point).
"""

from __future__ import annotations

import json
from xml.sax.saxutils import escape

from ..errors import FormatError
from ..mavlink import FRAME_KIND, command_name, frame_label
from . import atomic_write

_MODE = {code: {"amsl": "absolute"}.get(kind, kind) for code, kind in FRAME_KIND.items()}
_KML_MODE = {"absolute": "absolute", "relative": "absolute", "terrain": "relativeToGround"}
_REFERENCE = {"absolute": "amsl", "relative": "home", "terrain": "terrain"}
_MEANING = {"absolute": "AMSL", "relative": "above home", "terrain": "above terrain"}


def _name(cmd: int) -> str:
    return (command_name(cmd) or f"CMD {cmd}").replace("NAV_", "", 1)


def _frame_name(code: int) -> str:
    return f"{frame_label(code)} ({_MEANING[_MODE[code]]})"


def _points(mission, where: str) -> list[dict]:
    """Positioned items in flight order with their drawing mode and altitudes (lat = lon = 0: "here")."""
    from ..mavlink import POSITIONED

    out = []
    has_home = not (mission.home[0] == 0 and mission.home[1] == 0)
    for it in mission.mission_items:
        mode = _MODE.get(it.frame)
        if it.command not in POSITIONED or mode is None:
            continue
        if it.x == 0 and it.y == 0:
            if not out:
                continue
            lat, lon = out[-1]["lat"], out[-1]["lon"]
        else:
            lat, lon = it.lat_deg, it.lon_deg
        if mode == "relative" and not has_home:
            raise FormatError(f"{where}: item seq {it.seq} has a relative altitude and the plan has no home "
                              "altitude to draw it from")
        amsl = {"absolute": it.z, "relative": mission.home[2] + it.z}.get(mode)
        out.append({"seq": it.seq, "command": it.command, "name": _name(it.command),
                    "frame": it.frame, "mode": mode, "lat": lat, "lon": lon, "z": it.z, "alt_amsl_m": amsl,
                    "kml_alt": it.z if mode == "terrain" else amsl})
    if not out:
        raise FormatError(f"{where}: the mission has no positioned items to draw")
    return out


def _num(v: float) -> str:
    return repr(round(float(v), 3))


# ----- KML ----------------------------------------------------------------------------------------------------
def dumps_kml(mission, *, where: str = "<kml>") -> str:
    pts = _points(mission, where)
    name = escape(mission.name or "mission")
    runs: list[list[dict]] = []
    for p in pts:
        if runs and _KML_MODE[runs[-1][-1]["mode"]] == _KML_MODE[p["mode"]]:
            runs[-1].append(p)
        else:
            runs.append([p])
    out = ['<?xml version="1.0" encoding="UTF-8"?>', '<kml xmlns="http://www.opengis.net/kml/2.2">', "<Document>",
           f"<name>{name}</name>",
           f"<description>{escape(_description(mission))}</description>",
           '<Style id="path"><LineStyle><color>ff9c4e1f</color><width>3</width></LineStyle>'
           "<PolyStyle><color>401f4e9c</color></PolyStyle></Style>",
           '<Style id="link"><LineStyle><color>ff888888</color><width>1.5</width></LineStyle></Style>',
           '<Style id="item"><IconStyle><scale>0.6</scale><Icon><href>'
           "http://maps.google.com/mapfiles/kml/shapes/placemark_circle.png</href></Icon></IconStyle></Style>",
           '<Style id="home"><IconStyle><scale>1.0</scale><Icon><href>'
           "http://maps.google.com/mapfiles/kml/shapes/homegardenbusiness.png</href></Icon></IconStyle></Style>",
           "<Folder><name>path</name>"]
    prev = None
    for run in runs:
        if prev is not None:
            out.append(f"<Placemark><name>link</name><styleUrl>#link</styleUrl><LineString><tessellate>1</tessellate>"
                       f"<altitudeMode>clampToGround</altitudeMode><coordinates>{_num(prev['lon'])},{_num(prev['lat'])},0 "
                       f"{_num(run[0]['lon'])},{_num(run[0]['lat'])},0</coordinates></LineString></Placemark>")
        if len(run) > 1:
            coords = " ".join(f"{p['lon']:.7f},{p['lat']:.7f},{_num(p['kml_alt'])}" for p in run)
            label = "above terrain" if run[0]["mode"] == "terrain" else "AMSL"
            out.append(f"<Placemark><name>seq {run[0]['seq']}-{run[-1]['seq']} {label}</name>"
                       f"<styleUrl>#path</styleUrl><LineString><extrude>1</extrude>"
                       f"<altitudeMode>{_KML_MODE[run[0]['mode']]}</altitudeMode>"
                       f"<coordinates>{coords}</coordinates></LineString></Placemark>")
        prev = run[-1]
    out.append("</Folder><Folder><name>items</name>")
    if not (mission.home[0] == 0 and mission.home[1] == 0):
        lat, lon, alt = mission.home
        out.append(f"<Placemark><name>home</name><description>planned home, {alt:.1f} m AMSL</description>"
                   f"<styleUrl>#home</styleUrl><Point><altitudeMode>absolute</altitudeMode>"
                   f"<coordinates>{lon:.7f},{lat:.7f},{_num(alt)}</coordinates></Point></Placemark>")
    for p in pts:
        desc = f"{p['name']}, frame {_frame_name(p['frame'])}, altitude {p['z']:.1f} m"
        if p["mode"] == "relative":
            desc += f" = {p['alt_amsl_m']:.1f} m AMSL"
        out.append(f"<Placemark><name>{p['seq']} {p['name']}</name><description>{escape(desc)}</description>"
                   f"<styleUrl>#item</styleUrl><Point><extrude>1</extrude>"
                   f"<altitudeMode>{_KML_MODE[p['mode']]}</altitudeMode>"
                   f"<coordinates>{p['lon']:.7f},{p['lat']:.7f},{_num(p['kml_alt'])}</coordinates></Point></Placemark>")
    out += ["</Folder>", "</Document>", "</kml>"]
    return "\n".join(out) + "\n"


def _description(mission) -> str:
    return (f"{len(mission.mission_items)} mission items for {mission.autopilot}, {mission.vehicle_type}; "
            "terrain-frame altitudes are drawn above the ground, AMSL and relative (home + z) ones absolute")


def write_kml(path, mission) -> None:
    """Write the mission as KML (Google Earth), atomically; altitude modes as the module docstring says."""
    atomic_write(path, dumps_kml(mission, where=str(path)))


# ----- GeoJSON ------------------------------------------------------------------------------------------------
def geojson_dict(mission, *, where: str = "<geojson>") -> dict:
    pts = _points(mission, where)
    features = [{"type": "Feature", "geometry": {"type": "LineString",
                                                 "coordinates": [[round(p["lon"], 7), round(p["lat"], 7)] for p in pts]},
                 "properties": {"role": "path", "name": mission.name, "items": len(pts)}}]
    for p in pts:
        features.append({"type": "Feature",
                         "geometry": {"type": "Point", "coordinates": [round(p["lon"], 7), round(p["lat"], 7)]},
                         "properties": {"role": "item", "seq": p["seq"], "command": p["command"],
                                        "command_name": p["name"], "frame": p["frame"],
                                        "altitude_m": round(float(p["z"]), 3),
                                        "altitude_reference": _REFERENCE[p["mode"]],
                                        "alt_amsl_m": None if p["alt_amsl_m"] is None else round(float(p["alt_amsl_m"]), 3)}})
    if not (mission.home[0] == 0 and mission.home[1] == 0):
        lat, lon, alt = mission.home
        features.append({"type": "Feature", "geometry": {"type": "Point", "coordinates": [round(lon, 7), round(lat, 7)]},
                         "properties": {"role": "home", "alt_amsl_m": round(float(alt), 3)}})
    return {"type": "FeatureCollection", "name": mission.name, "features": features}


def dumps_geojson(mission, *, where: str = "<geojson>") -> str:
    """One feature per line: small diffs, and still one JSON document."""
    doc = geojson_dict(mission, where=where)
    feats = ",\n".join(json.dumps(f, allow_nan=False) for f in doc["features"])
    return (f'{{"type": "FeatureCollection", "name": {json.dumps(doc["name"])}, "features": [\n{feats}\n]}}\n')


def write_geojson(path, mission) -> None:
    """Write the mission as GeoJSON (RFC 7946, 2-D positions, altitudes as properties), atomically."""
    atomic_write(path, dumps_geojson(mission, where=str(path)))
