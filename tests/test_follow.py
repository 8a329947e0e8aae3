"""``follow``: route readers, the profile pieces against brute force, the proof on a knife-edge ridge, CLI."""

from __future__ import annotations

import json
import os
import zipfile

import numpy as np
import pytest

from conftest import REPO
from nica_mission.cli import main
from nica_mission.errors import FormatError, MissionError, TerrainError
from nica_mission.follow import follow_route, slope_limited_lower
from nica_mission.formats.route import make_route, read_geojson_text, read_kml_text, read_route

ROUTES = os.path.join(REPO, "tests", "data", "routes")
WM = os.path.join(REPO, "dtm", "white_mountains_nh_srtm3.tif")
DAMAVAND = os.path.join(REPO, "dtm", "damavand_south_srtm1.tif")
KML_NS = 'xmlns="http://www.opengis.net/kml/2.2"'


# ----- readers ----------------------------------------------------------------------------------------------
def test_kml_linestring_ignores_clamped_altitudes():
    r = read_route(os.path.join(ROUTES, "mt_washington.kml"))
    assert len(r) == 11 and r.alt_ref is None and r.alt_m is None
    assert (r.lat_deg[4], r.lon_deg[4]) == (44.2706, -71.3033)


def test_kml_absolute_linestring_and_multigeometry_join():
    text = (f'<kml {KML_NS}><Placemark><MultiGeometry>'
            '<LineString><altitudeMode>absolute</altitudeMode><coordinates>1,2,100 1.1,2.1,110</coordinates>'
            '</LineString><LineString><altitudeMode>absolute</altitudeMode>'
            '<coordinates>1.1,2.1,110 1.2,2.2,120</coordinates></LineString></MultiGeometry></Placemark></kml>')
    r = read_kml_text(text)
    assert list(r.lon_deg) == [1.0, 1.1, 1.2] and list(r.alt_m) == [100, 110, 120] and r.alt_ref == "amsl"


def test_kml_points_in_document_order_without_namespace():
    text = ("<kml><Document>" + "".join(
        f"<Placemark><Point><altitudeMode>relativeToGround</altitudeMode><coordinates>{lon},{lat},50"
        "</coordinates></Point></Placemark>" for lat, lon in [(1, 5), (2, 4), (3, 3)]) + "</Document></kml>")
    r = read_kml_text(text)
    assert list(r.lat_deg) == [1, 2, 3] and r.alt_ref == "agl"


def test_kml_gx_track():
    text = (f'<kml {KML_NS} xmlns:gx="http://www.google.com/kml/ext/2.2"><Placemark><gx:Track>'
            "<gx:coord>10 20 300</gx:coord><gx:coord>10.1 20.1 310</gx:coord></gx:Track></Placemark></kml>")
    r = read_kml_text(text)
    assert list(r.lat_deg) == [20.0, 20.1] and r.alt_ref is None  # clampToGround by default


def test_kmz(tmp_path):
    kmz = tmp_path / "route.kmz"
    with zipfile.ZipFile(kmz, "w") as zf:
        zf.write(os.path.join(ROUTES, "mt_washington.kml"), "doc.kml")
    assert len(read_route(kmz)) == 11


def test_geojson_multilinestring_joined_and_points():
    r = read_route(os.path.join(ROUTES, "franconia_to_washington.geojson"))
    assert len(r) == 5 + 3 + 2  # joints not repeated
    fc = {"type": "FeatureCollection", "features": [
        {"type": "Feature", "properties": {}, "geometry": {"type": "Point", "coordinates": [lon, 10.0, 5.0]}}
        for lon in (1.0, 1.5, 2.0)]}
    r = read_geojson_text(json.dumps(fc))
    assert list(r.lon_deg) == [1.0, 1.5, 2.0] and r.alt_ref == "amsl"


def test_plan_route_is_the_nav_items(tmp_path, make_mission):
    from nica_mission.formats import write_mission

    m = make_mission(5, frame="relative")
    path = tmp_path / "survey.plan"
    write_mission(path, m)
    r = read_route(path)
    nav = [it for it in m.mission_items if it.command in (16, 21, 22)]
    # the route starts at the mission's home, where the vehicle takes off (issue 11: the leg from home is flown)
    assert len(r) == len(nav) + 1 and r.alt_ref == "relative" and r.home_amsl_m == m.home[2]
    assert np.allclose(r.lat_deg, [m.home[0]] + [it.x / 1e7 for it in nav])
    assert r.vertex_items[0] == -1 and r.mission.items == m.items


@pytest.mark.parametrize("name,text,needle", [
    ("poly.kml", f"<kml {KML_NS}><Placemark><Polygon><outerBoundaryIs><LinearRing><coordinates>1,2 3,4 5,6 1,2"
                 "</coordinates></LinearRing></outerBoundaryIs></Polygon></Placemark></kml>", "no LineString"),
    ("broken.kml", "<kml><Placemark>", "not valid XML"),
    ("other.kml", "<gpx></gpx>", "not a KML document"),
    ("coords.kml", f"<kml {KML_NS}><LineString><coordinates>1;2 3;4</coordinates></LineString></kml>",
     "is not lon,lat"),
    ("swapped.kml", f"<kml {KML_NS}><LineString><coordinates>10,95 11,96</coordinates></LineString></kml>",
     "latitude 95"),
    ("one.geojson", '{"type": "LineString", "coordinates": [[1, 2]]}', "at least 2"),
    ("poly.geojson", '{"type": "Polygon", "coordinates": [[[1, 2], [3, 4], [5, 6], [1, 2]]]}', "found only Polygon"),
    ("bad.geojson", '{"type": "LineString", "coordinates": [[1, "x"], [2, 3]]}', "position 1"),
    ("nojson.geojson", "{", "not valid JSON"),
    ("route.gpx", "<gpx/>", "cannot read a route from a .gpx"),
    ("empty.kmz", None, "not a KMZ"),
])
def test_bad_route_files_give_one_line_errors(tmp_path, name, text, needle):
    path = tmp_path / name
    path.write_text(text if text is not None else "not a zip")
    with pytest.raises(FormatError) as exc:
        read_route(path)
    msg = str(exc.value)
    assert needle in msg and str(path) in msg and "\n" not in msg


# ----- profile pieces -----------------------------------------------------------------------------------------
def test_slope_limited_lower_is_the_max_plus_envelope():
    rng = np.random.default_rng(1)
    s = np.cumsum(rng.uniform(0.5, 20.0, 300))
    r = rng.normal(0, 30, 300).cumsum()
    up, down = 0.33, 0.2
    p = slope_limited_lower(s, r, up, down)
    d = s[:, None] - s[None, :]                      # d[j, k] = s_j - s_k
    cone = np.where(d >= 0, down * d, -up * d)       # what R_k forces at s_j
    assert np.allclose(p, np.max(r[None, :] - cone, axis=1))
    slope = np.diff(p) / np.diff(s)
    assert (slope <= up + 1e-9).all() and (slope >= -down - 1e-9).all() and (p >= r - 1e-9).all()


def _ridge_terrain(ridge_m=900.0):
    """Flat 100 m ground with one knife-edge ridge one cell wide (3 arc-second cells)."""
    from affine import Affine

    from nica_mission.terrain import Terrain

    h = np.full((60, 60), 100.0)
    h[:, 30] = ridge_m
    cell = 1 / 1200
    return Terrain(h, Affine(cell, 0.0, 10.0, 0.0, -cell, 45.0), "EPSG:4326", path="ridge")


@pytest.mark.parametrize("frame", ["amsl", "terrain"])
def test_knife_edge_ridge_is_cleared_everywhere(frame):
    terrain = _ridge_terrain()
    cell = 1 / 1200
    # A diagonal across the ridge, not on cell centres: a per-cell sampler can miss the ridge's quads.
    route = make_route([(45.0 - 5.3 * cell, 10.0 + 3.7 * cell, None), (45.0 - 52.9 * cell, 10.0 + 55.1 * cell, None)],
                       alt_ref=None, source="diag")
    res = follow_route(route, terrain, clearance_m=50.0, frame=frame, speed_mps=10, climb_rate_mps=5,
                       descent_rate_mps=5)
    f = res.figures
    assert f["legs_below_clearance"] == 0 and f["min_clearance_m"] >= 50.0 and f["min_point_excess_m"] >= 0
    assert res.profile.flown_m.max() >= 900.0 + 50.0
    assert f["mean_excess_m"] >= f["floor_mean_excess_m"] - 0.5
    assert f["mean_excess_m"] <= f["floor_mean_excess_m"] + f["tolerance_m"]


def test_route_leaving_the_dtm():
    terrain = _ridge_terrain()
    route = make_route([(44.99, 10.01, None), (44.9, 10.2, None)], alt_ref=None, source="off.kml")
    with pytest.raises(TerrainError, match=r"off.kml: the route leaves the DTM ridge at .* km"):
        follow_route(route, terrain, clearance_m=50.0)


def test_ceiling_too_low():
    terrain = _ridge_terrain()
    route = make_route([(44.99, 10.01, None), (44.99, 10.04, None)], alt_ref=None, source="r.kml")
    with pytest.raises(MissionError, match=r"clearance 50 m cannot be met under the ceiling 940 m AMSL"):
        follow_route(route, terrain, clearance_m=50.0, ceiling_amsl_m=940.0)
    res = follow_route(route, terrain, clearance_m=50.0, ceiling_amsl_m=1100.0)
    assert res.figures["max_alt_amsl_m"] <= 1100.0


def test_tolerance_trades_waypoints_for_excess():
    route = read_route(os.path.join(ROUTES, "mt_washington.kml"))
    from nica_mission.terrain import open_terrain

    terrain = open_terrain(WM)
    figs = [follow_route(route, terrain, clearance_m=100.0, tolerance_m=t).figures for t in (2.0, 10.0, 40.0)]
    assert figs[0]["waypoints"] > figs[1]["waypoints"] > figs[2]["waypoints"]
    for f in figs:
        assert f["floor_mean_excess_m"] - 0.5 <= f["mean_excess_m"] <= f["floor_mean_excess_m"] + f["tolerance_m"]


# ----- CLI ----------------------------------------------------------------------------------------------------
def _run(capsys, *argv):
    code = main(["follow", *map(str, argv)])
    out, err = capsys.readouterr()
    return code, out, err


def test_cli_errors_exit_2_and_write_nothing(tmp_path, capsys):
    out = tmp_path / "out.plan"
    off = tmp_path / "off.geojson"
    off.write_text(json.dumps({"type": "LineString", "coordinates": [[-71.3, 44.27], [-70.0, 44.27]]}))
    poly = tmp_path / "poly.kml"
    poly.write_text(f"<kml {KML_NS}><Placemark><Polygon/></Placemark></kml>")
    wash = os.path.join(ROUTES, "mt_washington.kml")
    cases = [
        ((off, "--dtm", WM, "--clearance", 100), "the route leaves the DTM"),
        ((poly, "--dtm", WM, "--clearance", 100), "no LineString"),
        ((wash, "--dtm", WM, "--clearance", 100, "--ceiling", 1500), "cannot be met under the ceiling 1500"),
        ((wash, "--dtm", WM, "--clearance", 100, "--autopilot", "px4", "--frame", "terrain"), "PX4 rejects"),
        ((wash, "--dtm", WM, "--clearance", -5), "--clearance: must be a non-negative finite number"),
        ((wash, "--dtm", tmp_path / "none.tif", "--clearance", 100), "no such DTM file"),
    ]
    for argv, needle in cases:
        code, stdout, err = _run(capsys, *argv, "-o", out)
        assert code == 2, (argv, err)
        assert needle in err and err.count("\n") == 1 and "Traceback" not in err
        assert not out.exists()
    assert sorted(os.listdir(tmp_path)) == ["off.geojson", "poly.kml"]  # no partial or temporary file
    code, _, err = _run(capsys, wash, "--dtm", WM, "--clearance", 100, "-o", tmp_path / "no" / "x.plan")
    assert code == 2 and "does not exist" in err


def test_cli_json_items_and_flags(tmp_path, capsys):
    out = tmp_path / "w.plan"
    wash = os.path.join(ROUTES, "mt_washington.kml")
    code, stdout, _ = _run(capsys, wash, "--dtm", WM, "--clearance", 100, "-o", out, "--json", "--frame",
                           "relative", "--max-leg-m", 800)
    s = json.loads(stdout)
    assert code == 0 and s["output"] == str(out) and s["max_leg_m"] <= 800 and s["legs_below_clearance"] == 0
    for key in ("waypoints", "min_clearance_m", "mean_excess_m", "max_climb_gradient", "max_descent_gradient"):
        assert key in s
    doc = json.loads(out.read_text())
    items = doc["mission"]["items"]
    # the speeds the proof assumed (the defaults, 12 m/s, climb 5, descent 3), set before the takeoff as the
    # planner's missions set them: the vehicle flies what was proven, not its parameters' defaults
    speeds = [(it["params"][0], it["params"][1]) for it in items if it["command"] == 178]
    assert speeds == [(1, 12.0), (2, 5.0), (3, 3.0)] and [it["command"] for it in items[:4]] == [178] * 3 + [22]
    items = [it for it in items if it["command"] != 178]
    assert items[0]["command"] == 22 and items[-1]["command"] == 21 and {it["frame"] for it in items} == {3}
    assert len(items) == s["waypoints"] + 1
    # relative altitudes are above the planned home (the route's start on the ground)
    assert abs(doc["mission"]["plannedHomePosition"][0] - 44.2577) < 1e-7

    code, stdout, _ = _run(capsys, wash, "--dtm", WM, "--clearance", 100, "-o", out, "--json", "--no-takeoff",
                           "--no-land")
    items = [it for it in json.loads(out.read_text())["mission"]["items"] if it["command"] != 178]
    assert code == 0 and {it["command"] for it in items} == {16} and len(items) == json.loads(stdout)["waypoints"]

    code, stdout, _ = _run(capsys, wash, "--dtm", WM, "--clearance", 100, "-o", out)
    assert code == 0 and "min clearance" in stdout and "mean excess" in stdout and "max gradient" in stdout


def test_cli_keep_alt_is_a_floor(tmp_path, capsys):
    out = tmp_path / "d.plan"
    route = os.path.join(ROUTES, "damavand_flank.geojson")
    code, stdout, _ = _run(capsys, route, "--dtm", DAMAVAND, "--clearance", 60, "-o", out, "--json", "--keep-alt")
    assert code == 0
    items = json.loads(out.read_text())["mission"]["items"]
    z_last = [it["params"][6] for it in items if it["command"] in (16, 22)][-1]
    assert z_last >= 5700.0  # the route's own altitude at its end is above what the terrain needs
    code, _, err = _run(capsys, os.path.join(ROUTES, "mt_washington.kml"), "--dtm", WM, "--clearance", 100,
                        "-o", out, "--keep-alt")
    assert code == 2 and "carries no altitudes" in err


def test_cli_follows_a_plan(tmp_path, capsys):
    """A QGC plan with flat altitudes in, a terrain-safe plan out (and its own output reads back in)."""
    first = tmp_path / "a.plan"
    second = tmp_path / "b.plan"
    wash = os.path.join(ROUTES, "mt_washington.kml")
    assert _run(capsys, wash, "--dtm", WM, "--clearance", 100, "-o", first, "--max-leg-m", 2000)[0] == 0
    code, stdout, _ = _run(capsys, first, "--dtm", WM, "--clearance", 150, "-o", second, "--json")
    s = json.loads(stdout)
    assert code == 0 and s["min_clearance_m"] >= 150 and s["route_points"] >= 11
