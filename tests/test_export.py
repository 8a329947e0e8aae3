"""KML and GeoJSON exports through ``convert``: altitude modes per frame, 2-D GeoJSON, refusals."""

from __future__ import annotations

import json
import os
import xml.etree.ElementTree as ET

import pytest

from nica_mission.cli import main
from nica_mission.errors import FormatError
from nica_mission.formats import write_mission
from nica_mission.formats.export import dumps_geojson, dumps_kml
from nica_mission.formats.plan import loads_plan

KML = "{http://www.opengis.net/kml/2.2}"
HOME = [35.8, 51.5, 1601.75]


def qgc(items, home=HOME, firmware=3):
    def it(cmd, frame, lat=0.0, lon=0.0, alt=0.0):
        return {"autoContinue": True, "command": cmd, "doJumpId": 1, "frame": frame,
                "params": [0, 0, 0, None, lat, lon, alt], "type": "SimpleItem"}
    doc = {"fileType": "Plan", "geoFence": {"circles": [], "polygons": [], "version": 2}, "groundStation": "QGC",
           "mission": {"cruiseSpeed": 15, "firmwareType": firmware, "hoverSpeed": 5,
                       "items": [it(*i) for i in items], "plannedHomePosition": home, "vehicleType": 2,
                       "version": 2}, "rallyPoints": {"points": [], "version": 2}, "version": 1}
    return loads_plan(json.dumps(doc), where="t.plan", name="t")


MIXED = [(22, 3, 35.8, 51.5, 100), (16, 3, 35.79, 51.47, 120), (16, 10, 35.78, 51.45, 300),
         (178, 2), (16, 0, 35.77, 51.44, 2000), (21, 0, 35.77, 51.44, 1480)]


def placemarks(text):
    root = ET.fromstring(text)
    out = []
    for pm in root.iter(f"{KML}Placemark"):
        geom = pm.find(f"{KML}LineString") if pm.find(f"{KML}LineString") is not None else pm.find(f"{KML}Point")
        mode = geom.find(f"{KML}altitudeMode").text
        coords = [tuple(float(c) for c in p.split(",")) for p in geom.find(f"{KML}coordinates").text.split()]
        out.append((pm.find(f"{KML}name").text, geom.tag.replace(KML, ""), mode, coords))
    return out


def test_kml_altitude_mode_follows_each_frame():
    pms = placemarks(dumps_kml(qgc(MIXED)))
    lines = [p for p in pms if p[1] == "LineString" and p[0] != "link"]
    # AMSL and relative items share "absolute"; the lone terrain-frame waypoint is a point between two links
    assert [p[2] for p in lines] == ["absolute", "absolute"]
    rel = lines[0][3]
    assert [c[2] for c in rel] == pytest.approx([HOME[2] + 100, HOME[2] + 120])
    assert [c[2] for c in lines[1][3]] == pytest.approx([2000, 1480])
    links = [p for p in pms if p[0] == "link"]
    assert len(links) == 2 and all(p[2] == "clampToGround" for p in links)
    points = {p[0]: p for p in pms if p[1] == "Point"}
    assert points["home"][2] == "absolute" and points["home"][3][0][2] == HOME[2]
    assert points["3 WAYPOINT"][2] == "relativeToGround" and points["3 WAYPOINT"][3][0][2] == 300
    assert "4 CHANGE_SPEED" not in points and len(points) == 1 + 5


def test_kml_of_the_planned_mission(default_mission, tmp_path):
    path = tmp_path / "m.kml"
    write_mission(path, default_mission)
    pms = placemarks(path.read_text())
    line = next(p for p in pms if p[1] == "LineString")
    assert line[2] == "relativeToGround"          # the default mission flies the terrain frame
    wps = [it for it in default_mission.mission_items if it.frame != 2]  # not the DO_CHANGE_SPEEDs
    assert len(line[3]) == len(wps)
    assert line[3][0][:2] == pytest.approx((wps[0].lon_deg, wps[0].lat_deg))


def test_relative_without_home_is_refused():
    with pytest.raises(FormatError, match="no home altitude"):
        dumps_kml(qgc(MIXED, home=[0, 0, 0]))


def test_no_positioned_items_is_refused():
    with pytest.raises(FormatError, match="no positioned items"):
        dumps_geojson(qgc([(178, 2), (206, 2)]))


def test_geojson_is_2d_with_altitudes_as_properties():
    doc = json.loads(dumps_geojson(qgc(MIXED)))
    assert doc["type"] == "FeatureCollection"
    path, *items, home = doc["features"]
    assert path["geometry"]["type"] == "LineString" and all(len(c) == 2 for c in path["geometry"]["coordinates"])
    refs = [f["properties"]["altitude_reference"] for f in items]
    assert refs == ["home", "home", "terrain", "amsl", "amsl"]
    assert items[0]["properties"]["alt_amsl_m"] == pytest.approx(HOME[2] + 100)
    assert items[2]["properties"]["alt_amsl_m"] is None
    assert home["properties"] == {"role": "home", "alt_amsl_m": HOME[2]}
    assert all(len(f["geometry"]["coordinates"]) == 2 for f in items)


def test_convert_writes_kml_and_geojson(default_mission, tmp_path, capsys):
    src = tmp_path / "m.plan"
    write_mission(src, default_mission)
    for ext in (".kml", ".geojson"):
        out = tmp_path / f"m{ext}"
        assert main(["convert", str(src), str(out)]) == 0
        assert out.stat().st_size > 1000
    json.loads((tmp_path / "m.geojson").read_text())
    ET.fromstring((tmp_path / "m.kml").read_text())


def test_convert_refusal_leaves_no_file(tmp_path, capsys):
    src = tmp_path / "rel.plan"
    from nica_mission.formats.plan import dumps_plan

    src.write_text(dumps_plan(qgc(MIXED, home=[0, 0, 0])))
    out = tmp_path / "rel.kml"
    assert main(["convert", str(src), str(out)]) == 2
    err = capsys.readouterr().err
    assert "no home altitude" in err and len(err.strip().splitlines()) == 1
    assert not out.exists() and not [f for f in os.listdir(tmp_path) if f.startswith(".nica-")]


def test_kml_amsl_and_relative_legs_share_one_absolute_line():
    pms = placemarks(dumps_kml(qgc([(22, 3, 35.8, 51.5, 100), (16, 0, 35.79, 51.47, 1900),
                                    (16, 3, 35.78, 51.45, 150), (21, 3, 35.78, 51.45, 0)])))
    lines = [p for p in pms if p[1] == "LineString"]
    assert len(lines) == 1 and lines[0][2] == "absolute"
    assert [c[2] for c in lines[0][3]] == pytest.approx([HOME[2] + 100, 1900, HOME[2] + 150, HOME[2]])
