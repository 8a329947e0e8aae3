"""No-fly zones and the operating area (nica_mission.airspace): spec keys, zone files, the planner's depth,
the exact leg proof, validate's fence violations, the .plan geoFence and refusals naming the zone. The seeds
0-9 sweep of the shipped no-fly spec is in test_feasibility.py (every shipped spec, every frame)."""

import json
import os
import textwrap

import numpy as np
import pytest

from conftest import REPO
from independent import check_zones
from nica_mission.airspace import Airspace, LocalAirspace, Zone, leg_breaches, read_zone_file
from nica_mission.cli import main
from nica_mission.errors import SpecError
from nica_mission.flight.geofence import inside_polygon, point_segment_distance
from nica_mission.flight.legs import Legs
from nica_mission.spec import load_spec

NOFLY = os.path.join(REPO, "missions", "north_tehran_nofly.toml")
DEFAULT = os.path.join(REPO, "missions", "north_tehran.toml")


def _spec_with(tmp_path, airspace: str, name="s.toml"):
    """The default mission with an [airspace] section (its DTM path made absolute)."""
    with open(DEFAULT) as fh:
        text = fh.read().replace('"../dtm/', f'"{REPO}/dtm/')
    path = tmp_path / name
    path.write_text(text + "\n" + textwrap.dedent(airspace))
    return str(path)


@pytest.mark.parametrize("section,message", [
    ("[airspace]\nbufer_m = 3\n", "airspace.bufer_m: unknown key"),
    ("[[airspace.exclusion]]\ncenter = [35.9, 51.3]\nradius = 3\n", "airspace.exclusion[0].radius: unknown key"),
    ("[[airspace.exclusion]]\ncenter = [35.9, 51.3]\n", "airspace.exclusion[0].radius_m: missing"),
    ("[[airspace.exclusion]]\ncenter = [35.9, 51.3]\nradius_m = 5\npolygon = [[1, 2], [2, 3], [3, 1]]\n",
     "give either polygon"),
    ("[[airspace.exclusion]]\npolygon = [[35.9, 51.3], [35.91, 51.3]]\n", "at least 3 vertices"),
    ("[[airspace.exclusion]]\ncenter = [35.9, 51.3]\nradius_m = 5\nfloor_amsl_m = 3000\nceiling_amsl_m = 2000\n",
     "floor_amsl_m: 3000 m must be below ceiling_amsl_m"),
    ("[[airspace.exclusion]]\ncenter = [95.9, 51.3]\nradius_m = 5\n", "airspace.exclusion[0].center[0] (lat)"),
    ("[airspace]\nbuffer_m = -1\n", "airspace.buffer_m: must be >= 0"),
    ("[airspace]\nfile = \"nowhere.geojson\"\n", "airspace.file:"),
    ("[airspace]\nfile = \"zones.txt\"\n", "airspace.file:"),
    ("[[airspace.exclusion]]\nname = \"A\"\ncenter = [35.9, 51.3]\nradius_m = 5\n"
     "[[airspace.exclusion]]\nname = \"A\"\ncenter = [35.95, 51.3]\nradius_m = 5\n", "two zones are named 'A'"),
])
def test_every_airspace_key_is_checked_in_one_line(tmp_path, section, message):
    (tmp_path / "zones.txt").write_text("x")
    with pytest.raises(SpecError) as err:
        load_spec(_spec_with(tmp_path, section))
    assert message in str(err.value) and "\n" not in str(err.value)


def test_zone_files_geojson_kml_and_plan_geofence(tmp_path):
    exc, inc = read_zone_file(os.path.join(REPO, "missions", "zones", "north_tehran_nofly.geojson"))
    assert [z.name for z in exc] == ["low-level area L2"] and exc[0].ceiling_amsl_m == 3200.0 and not inc
    assert len(exc[0].vertices) == 4                      # the closing vertex is the first again
    kml = tmp_path / "z.kml"
    kml.write_text('<kml xmlns="http://www.opengis.net/kml/2.2"><Document><Placemark><name>village</name>'
                   '<Polygon><outerBoundaryIs><LinearRing><coordinates>51.30,35.90 51.32,35.90 51.31,35.92 '
                   '51.30,35.90</coordinates></LinearRing></outerBoundaryIs></Polygon></Placemark></Document></kml>')
    exc, inc = read_zone_file(str(kml))
    assert exc == (Zone("village", vertices=((35.90, 51.30), (35.90, 51.32), (35.92, 51.31))),)
    plan = tmp_path / "f.plan"
    plan.write_text(json.dumps({"fileType": "Plan", "geoFence": {"version": 2, "circles": [
        {"circle": {"center": [35.93, 51.325], "radius": 800}, "inclusion": False, "version": 1}],
        "polygons": [{"polygon": [[35.7, 51.0], [35.7, 51.6], [36.2, 51.6], [36.2, 51.0]], "inclusion": True,
                      "version": 1}]}}))
    exc, inc = read_zone_file(str(plan))
    assert exc[0].center == (35.93, 51.325) and exc[0].radius_m == 800 and len(inc[0].vertices) == 4
    gj = tmp_path / "p.geojson"
    gj.write_text(json.dumps({"type": "Feature", "properties": {"name": "c", "radius_m": 0},
                              "geometry": {"type": "Point", "coordinates": [51.3, 35.9]}}))
    with pytest.raises(Exception, match="positive radius_m"):
        read_zone_file(str(gj))


def test_planner_depth_matches_the_geofence_geometry():
    """The planner's per-sample signed distance is flight/geofence.py's (even-odd rule, edge distance)."""
    spec = load_spec(NOFLY)
    from nica_mission.planner import load_terrain_for

    terrain = load_terrain_for(spec)
    local = LocalAirspace.build(spec.airspace, terrain)
    rng = np.random.default_rng(3)
    for lz in local.zones:
        if lz.zone.is_circle:
            continue
        cx, cy = lz.vx.mean(), lz.vy.mean()
        span = 2 * np.ptp(lz.vx)
        x, y = cx + span * (rng.random(2000) - 0.5), cy + span * (rng.random(2000) - 0.5)
        d, _ = point_segment_distance(x[:, None], y[:, None], lz.vx[None], lz.vy[None], np.roll(lz.vx, -1)[None],
                                      np.roll(lz.vy, -1)[None])
        ref = np.where(inside_polygon(x, y, lz.vx, lz.vy), -d.min(axis=1), d.min(axis=1))
        np.testing.assert_allclose(lz.signed_distance_m(x, y), ref, atol=1e-6)


def test_leg_proof_is_exact_at_the_buffer_and_honours_floor_and_ceiling():
    spec = load_spec(NOFLY)
    from nica_mission.planner import load_terrain_for

    terrain = load_terrain_for(spec)
    lat0, lon0 = 35.93, 51.30
    # a north-south leg passing the circle's centre 100 m + buffer + radius away, then 1 m closer than that
    x, y = (float(v) for v in terrain.local_from_latlon(lat0, lon0))

    def leg(offset_m, z=(3000.0, 3000.0)):
        la, lo = terrain.latlon_from_local(np.array([x + offset_m, x + offset_m]), np.array([y - 5000, y + 5000]))
        return Legs(la[:1], lo[:1], np.array([z[0]]), la[1:], lo[1:], np.array([z[1]]), np.array([False]))

    circle = Zone("c", center=(lat0, lon0), radius_m=1000.0)
    a = Airspace((circle,), (), 200.0)
    assert leg_breaches(terrain, leg(1201.0), a) == []
    hit = leg_breaches(terrain, leg(1199.0), a)
    assert len(hit) == 1 and hit[0].zone is circle and -1.01 < hit[0].margin_m < -0.99
    volume = Zone("v", center=(lat0, lon0), radius_m=1000.0, floor_amsl_m=2000.0, ceiling_amsl_m=2900.0)
    b = Airspace((volume,), (), 200.0)
    assert leg_breaches(terrain, leg(0.0, (2950.0, 2950.0)), b) == []        # over the ceiling
    assert len(leg_breaches(terrain, leg(0.0, (2850.0, 2850.0)), b)) == 1   # inside the volume
    # climbing through the ceiling: at the footprint's edge (t = 0.5 -/+ 0.12) the leg is at 2880-3120 m
    assert len(leg_breaches(terrain, leg(0.0, (2500.0, 3500.0)), b)) == 1
    assert leg_breaches(terrain, leg(0.0, (1000.0, 1800.0)), b) == []        # under the floor


def test_written_plan_carries_the_2d_zones_and_validate_names_them(tmp_path, capsys):
    out = tmp_path / "nofly.plan"
    assert main(["plan", NOFLY, "-o", str(out), "--json"]) == 0
    capsys.readouterr()
    fence = json.loads(out.read_text())["geoFence"]
    # the circle and the operating area; the volume (ceiling 3200 m) is not a fence a vehicle can hold
    assert [c["circle"]["radius"] for c in fence["circles"]] == [2500.0]
    assert [p["inclusion"] for p in fence["polygons"]] == [True]
    assert main(["validate", str(out), "--spec", NOFLY]) == 0
    capsys.readouterr()
    # the default mission flies through the circle: validate under the no-fly spec names it, exit 1
    plain = tmp_path / "plain.plan"
    assert main(["plan", DEFAULT, "-o", str(plain), "--json"]) == 0
    capsys.readouterr()
    assert main(["validate", str(plain), "--spec", NOFLY]) == 1
    text = capsys.readouterr().out
    assert "fence: the leg" in text and "restricted circle R1" in text
    # and the referee, independently, finds the same breach (it is not blind)
    problems = check_zones(plain, load_spec(NOFLY).mission.dtm, NOFLY)
    assert any("restricted circle R1" in p for p in problems)


def test_a_zone_over_the_landing_is_refused_naming_it(tmp_path, capsys):
    spec = _spec_with(tmp_path, """
        [[airspace.exclusion]]
        name = "hospital"
        center = [36.061, 51.151]
        radius_m = 50
        [airspace]
        buffer_m = 200
    """)
    assert main(["plan", spec, "-o", str(tmp_path / "x.plan")]) == 2
    err = capsys.readouterr().err
    assert "mission.landing" in err and "hospital" in err and not (tmp_path / "x.plan").exists()
    # a volume whose floor is above the vehicle's takeoff altitude there does not block the landing
    spec = _spec_with(tmp_path, """
        [[airspace.exclusion]]
        name = "upper"
        center = [36.061, 51.151]
        radius_m = 500
        floor_amsl_m = 4000
        ceiling_amsl_m = 6000
    """, "ok.toml")
    from nica_mission.planner import PlanningProblem, load_terrain_for

    s = load_spec(spec)
    PlanningProblem(s, load_terrain_for(s))


def test_a_wall_across_the_search_box_is_infeasible_naming_the_zone(tmp_path, capsys):
    spec = _spec_with(tmp_path, """
        [[airspace.exclusion]]
        name = "border strip"
        polygon = [[35.33, 50.875], [35.34, 50.870], [36.54, 51.770], [36.53, 51.775]]
        [planner]
    """.replace("[planner]\n", ""))
    out = tmp_path / "x.plan"
    code = main(["plan", spec, "-o", str(out), "--iterations", "20", "--population", "40"])
    captured = capsys.readouterr()
    assert code == 1 and not out.exists()
    assert "airspace" in captured.err + captured.out and "border strip" in captured.err + captured.out


def test_upload_sends_the_zones_as_the_vehicles_fence(tmp_path, capsys):
    """The no-fly plan as written, uploaded to the real ArduCopter 4.7 SITL: the vehicle holds its zones as its
    geofence (read back), beside the mission items."""
    import sitl
    from nica_mission.formats import read_mission
    from nica_mission.link import LinkOptions, download, upload

    if sitl.arducopter_binary() is None:
        pytest.skip(sitl.MISSING)
    out = tmp_path / "nofly.plan"
    assert main(["plan", NOFLY, "-o", str(out), "--json"]) == 0
    capsys.readouterr()
    mission = read_mission(out)
    assert len(mission.fence.circles) == 1 and len(mission.fence.polygons) == 1
    s = sitl.start_arducopter(mission.home)
    try:
        rep = upload(s.url, mission, LinkOptions(no_space_retry_s=30.0), clear=True)
        assert rep.verified, rep.differences
        back = download(s.url, LinkOptions(), fence_and_rally=True)
    finally:
        s.stop()
    assert back.fence == mission.fence
    assert len(back.mission_items) == len(mission.mission_items)


def test_conversion_refuses_a_curve_through_a_zone_naming_it(planned):
    """The conversion's own proof: the default mission's curve crosses the no-fly circle; splitting its legs
    cannot help (the curve itself is inside), so it refuses, naming the zone and where."""
    from nica_mission.errors import MissionError
    from nica_mission.mission import build_waypoints

    result = planned(DEFAULT)
    c, o = result.spec.constraints, result.spec.output
    with pytest.raises(MissionError, match=r"enters restricted circle R1 .* near 35\.\d+, 51\.\d+"):
        build_waypoints(result.trajectory, result.terrain, frame=o.frame, clearance_m=c.clearance_m,
                        max_turn_deg=c.max_turn_deg, ceiling_amsl_m=c.ceiling_amsl_m,
                        tolerance_m=o.waypoint_tolerance_m, airspace=load_spec(NOFLY).airspace)
