"""Altitude band (``max_agl_m``), endurance (``max_flight_time_s``, ``reserve_s``) and via points: the exact
height above the lowest terrain, the spec's errors, refusals that name the binding constraint, and ``validate``
and the referee (tests/independent.py) catching a mission that leaves the band, runs out of time or misses a
via point. Every shipped spec's emitted missions are checked for seeds 0-9 in tests/test_feasibility.py."""

from __future__ import annotations

import json
import os

import numpy as np
import pytest

from conftest import REPO
from independent import check_plan
from nica_mission.cli import main
from nica_mission.errors import SpecError
from nica_mission.spec import load_spec

BAND_SPEC = os.path.join(REPO, "missions", "damavand_band.toml")
VIA_SPEC = os.path.join(REPO, "missions", "white_mountains_inspection.toml")
DAMAVAND_DTM = os.path.join(REPO, "dtm", "damavand_south_srtm1.tif")


def _variant(tmp_path, spec_path, edit, name="variant.toml"):
    """A copy of a shipped spec with its DTM path made absolute and ``edit(text) -> text`` applied."""
    text = open(spec_path).read().replace('"../dtm/', f'"{REPO}/dtm/')
    p = tmp_path / name
    p.write_text(edit(text))
    return str(p)


@pytest.fixture(scope="module")
def band_plan(tmp_path_factory):
    """damavand_band planned once (seed 0): the .plan path."""
    out = tmp_path_factory.mktemp("band") / "band.plan"
    assert main(["plan", BAND_SPEC, "-o", str(out), "--json"]) == 0
    return str(out)


@pytest.fixture(scope="module")
def via_plan(tmp_path_factory):
    out = tmp_path_factory.mktemp("via") / "via.plan"
    assert main(["plan", VIA_SPEC, "-o", str(out), "--json"]) == 0
    return str(out)


# ----- the flight model's exact figure ----------------------------------------------------------------------
@pytest.mark.parametrize("follow", [False, True], ids=["straight", "terrain-following"])
def test_height_above_the_lowest_quad_corner_is_exact_per_leg(follow):
    """legs.evaluate's max_agl_m is the sampled maximum of (flown altitude - lowest quad corner) plus the vehicle's
    own deviation from the leg (TRACKING_M), never below it."""
    from nica_mission.flight.legs import TRACKING_M, Legs, evaluate
    from nica_mission.terrain import open_terrain

    t = open_terrain(DAMAVAND_DTM)
    rng = np.random.default_rng(1)
    n = 30
    lat0, lon0 = 35.88 + rng.uniform(0, 0.04, n), 52.11 + rng.uniform(0, 0.03, n)
    lat1, lon1 = lat0 + rng.uniform(-0.005, 0.005, n), lon0 + rng.uniform(-0.005, 0.005, n)
    base = 0.0 if follow else 4000.0
    z0, z1 = base + rng.uniform(60, 150, n), base + rng.uniform(60, 150, n)
    fig = evaluate(t, Legs(lat0, lon0, z0, lat1, lon1, z1, np.full(n, follow)))
    s = np.linspace(0.0, 1.0, 20001)
    for k in range(n):
        u, v = t.pixel_from_latlon(lat0[k] + (lat1[k] - lat0[k]) * s, lon0[k] + (lon1[k] - lon0[k]) * s)
        z = z0[k] + (z1[k] - z0[k]) * s
        alt = t.height_at_pixel(u, v) + z if follow else z
        sampled = float((alt - t.quad_min_at_pixel(u, v)).max())
        assert sampled + TRACKING_M <= fig.max_agl_m[k] + 1e-6
        assert fig.max_agl_m[k] - TRACKING_M - sampled < 0.05   # 20,001 samples come within cm of the maximum


# ----- spec keys ---------------------------------------------------------------------------------------------
@pytest.mark.parametrize("edit,words", [
    (lambda t: t.replace("max_agl_m = 120.0", "max_agl_m = 30.0"), "constraints.max_agl_m: 30 m leaves no band"),
    (lambda t: t.replace("max_agl_m = 120.0", "max_agl_m = 70.0"), "constraints.takeoff_agl_m: 80 m is above max_agl_m"),
    (lambda t: t.replace("max_agl_m = 120.0", "max_agl_m = -5"), "constraints.max_agl_m: must be > 0"),
    (lambda t: t.replace("max_flight_time_s = 900.0", ""), "constraints.reserve_s: a reserve of the endurance needs"),
    (lambda t: t.replace("reserve_s = 180.0", "reserve_s = 900.0"), "constraints.reserve_s: 900 s leaves nothing"),
    (lambda t: t.replace("max_flight_time_s = 900.0", "max_flight_time_s = \"15 min\""),
     "constraints.max_flight_time_s: expected a number"),
    (lambda t: t.replace("agl_weight_s_per_m = 1.0", "agl_weight_s_per_m = -1.0"),
     "planner.agl_weight_s_per_m: must be >= 0"),
    (lambda t: t.replace("max_agl_m = 120.0", "max_agl = 120.0"), "constraints.max_agl: unknown key"),
    (lambda t: t.replace("landing = [35.9250, 52.1130]", "landing = [35.9250, 52.1130]\nvia = [[35.9, 52.12, 80]]"),
     "mission.via[0]: expected [lat, lon]"),
    (lambda t: t.replace("landing = [35.9250, 52.1130]", "landing = [35.9250, 52.1130]\nvia = [35.9, 52.12]"),
     "mission.via[0]: expected [lat, lon]"),
    (lambda t: t.replace("landing = [35.9250, 52.1130]", "landing = [35.9250, 52.1130]\nvia = \"x\""),
     "mission.via: expected a list"),
    (lambda t: t.replace("landing = [35.9250, 52.1130]",
                         "landing = [35.9250, 52.1130]\nvia = [{position = [35.9, 52.12], hold_s = 3}]"),
     "mission.via[0].hold_s: unknown key"),
    (lambda t: t.replace("landing = [35.9250, 52.1130]", "landing = [35.9250, 52.1130]\nvia = [{agl_m = 80}]"),
     "mission.via[0].position: missing"),
    (lambda t: t.replace("landing = [35.9250, 52.1130]",
                         "landing = [35.9250, 52.1130]\nvia = [{position = [35.9, 52.12], agl_m = 80, alt_amsl_m = 3000}]"),
     "mission.via[0]: give agl_m or alt_amsl_m, not both"),
    (lambda t: t.replace("landing = [35.9250, 52.1130]",
                         "landing = [35.9250, 52.1130]\nvia = [{position = [35.9, 52.12], agl_m = 20}]"),
     "mission.via[0].agl_m: 20 m is below constraints.clearance_m 30"),
    (lambda t: t.replace("landing = [35.9250, 52.1130]",
                         "landing = [35.9250, 52.1130]\nvia = [{position = [35.9, 52.12], agl_m = 150}]"),
     "mission.via[0].agl_m: 150 m is above constraints.max_agl_m 120"),
    (lambda t: t.replace("landing = [35.9250, 52.1130]",
                         "landing = [35.9250, 52.1130]\nvia = [{position = [35.9, 52.12], loiter_s = -1}]"),
     "mission.via[0].loiter_s: must be >= 0"),
    (lambda t: t.replace("landing = [35.9250, 52.1130]", "landing = [35.9250, 52.1130]\nvia = [[35.8790, 52.1350]]"),
     "mission.via[0].position: [35.879, 52.135] is also the stop before or after it"),
    (lambda t: t.replace("landing = [35.9250, 52.1130]",
                         "landing = [35.9250, 52.1130]\nvia = [{position = [35.9, 52.12], loiter_s = 5}]")
     .replace('type = "multirotor"', 'type = "fixed_wing"'), "mission.via[0].loiter_s: a fixed wing cannot hold"),
])
def test_spec_key_errors_name_the_key(tmp_path, capsys, edit, words):
    path = _variant(tmp_path, BAND_SPEC, edit)
    with pytest.raises(SpecError, match=None) as err:
        load_spec(path)
    assert words in str(err.value), str(err.value)
    assert main(["plan", path, "-o", str(tmp_path / "x.plan")]) == 2
    err_line = capsys.readouterr().err.strip()
    assert words in err_line and "\n" not in err_line and not (tmp_path / "x.plan").exists()


def test_both_via_forms_mix_and_survive_a_cli_override():
    spec = load_spec(VIA_SPEC)
    via = spec.mission.via
    assert [v.position for v in via] == [(44.2690, -71.3530), (44.2590, -71.3187), (44.2706, -71.3033)]
    assert via[1].agl_m == 150 and via[1].loiter_s == 30 and via[0].agl_m is None and via[2].loiter_s == 0
    again = spec.replace("planner", seed=4)
    assert again.mission.via == via and again.planner.seed == 4


# ----- refusals ----------------------------------------------------------------------------------------------
def test_a_band_the_dtm_cell_cannot_prove_is_refused_naming_where(tmp_path, capsys):
    """GLOBE 30" quads over the Alborz hold hundreds of metres of relief: 120 m AGL cannot be proven."""
    spec = os.path.join(REPO, "missions", "north_tehran.toml")
    path = _variant(tmp_path, spec, lambda t: t.replace("clearance_m = 300.0", "clearance_m = 30.0\nmax_agl_m = 120.0")
                    .replace("takeoff_agl_m = 500.0", "takeoff_agl_m = 60.0"))
    assert "max_agl_m = 120.0" in open(path).read() and "takeoff_agl_m = 60.0" in open(path).read()
    assert main(["plan", path, "-o", str(tmp_path / "x.plan")]) == 2
    err = capsys.readouterr().err.strip()
    assert "constraints.max_agl_m: the band 30-120 m AGL cannot be proven" in err, err
    assert "cells of ~753 m" in err and "m of relief" in err and "\n" not in err
    assert not (tmp_path / "x.plan").exists()


def test_a_rough_stripe_between_the_stops_is_named_on_the_straight_line(tmp_path, capsys):
    """Provable quads at both stops, but a stripe of rough quads across the whole DTM between them."""
    import rasterio
    from rasterio.transform import Affine

    h = np.full((120, 120), 1000.0, dtype=np.float32)
    h[:, 58:62] += 150.0 * ((np.arange(120)[:, None] + np.arange(4)[None, :]) % 2)   # a checkerboard stripe
    dtm = tmp_path / "stripe.tif"
    with rasterio.open(dtm, "w", driver="GTiff", height=120, width=120, count=1, dtype="float32",
                       crs="EPSG:4326", transform=Affine(1 / 1200, 0.0, 10.0, 0.0, -1 / 1200, 46.0)) as ds:
        ds.write(h, 1)
    spec = tmp_path / "stripe.toml"
    spec.write_text(f'[mission]\nname = "stripe"\ndtm = "{dtm}"\nlaunch = [45.95, 10.02]\nlanding = [45.95, 10.08]\n'
                    "[constraints]\nclearance_m = 30.0\nmax_agl_m = 120.0\ntakeoff_agl_m = 60.0\n")
    assert main(["plan", str(spec), "-o", str(tmp_path / "x.plan")]) == 2
    err = capsys.readouterr().err.strip()
    assert "every path from the launch to the landing crosses quads of more, e.g. 150 m at 45.95000, 10.04" in err, err


def test_an_impossible_endurance_is_refused_naming_it_and_where(tmp_path, capsys):
    path = _variant(tmp_path, BAND_SPEC, lambda t: t.replace("max_flight_time_s = 900.0", "max_flight_time_s = 500.0")
                    .replace("reserve_s = 180.0", "reserve_s = 100.0"))
    code = main(["plan", path, "--iterations", "40", "-o", str(tmp_path / "x.plan"), "--json"])
    out, err = capsys.readouterr()
    assert code == 1 and not (tmp_path / "x.plan").exists()
    s = json.loads(out)
    assert s["violations"]["endurance_s"] > 0
    assert any(b.startswith("endurance: the curve's time is") and "(400 s)" in b and "km along the path" in b
               and "no path can do it: the straight lines between the stops alone take" in b
               for b in s["binding"]), s["binding"]
    assert "the best curve breaks the endurance most" in err or "endurance" in err


# ----- validate and the referee against a mission that leaves the limits -------------------------------------
def _violations(plan, spec, capsys):
    code = main(["validate", plan, "--spec", spec])
    return code, capsys.readouterr().out


def test_the_planned_band_mission_passes_and_a_narrower_band_fails_in_both_checks(band_plan, tmp_path, capsys):
    code, out = _violations(band_plan, BAND_SPEC, capsys)
    assert code == 0, out
    narrow = _variant(tmp_path, BAND_SPEC, lambda t: t.replace("max_agl_m = 120.0", "max_agl_m = 90.0"))
    code, out = _violations(band_plan, narrow, capsys)
    assert code == 1 and "max_agl: " in out and "above the band's 90 m" in out, out
    assert main(["validate", band_plan, "--dtm", DAMAVAND_DTM, "--clearance", "30", "--max-agl", "90"]) == 1
    assert "above the band's 90 m" in capsys.readouterr().out
    assert main(["validate", band_plan, "--dtm", DAMAVAND_DTM, "--max-agl", "0"]) == 2
    assert "--max-agl: must be > 0" in capsys.readouterr().err
    ref = check_plan(band_plan, DAMAVAND_DTM, clearance_m=30, max_turn_deg=60, ceiling_amsl_m=5000, max_agl_m=90)
    assert any("above the lowest cell centre > max AGL 90" in p for p in ref), ref


def test_a_mission_past_its_endurance_fails_in_both_checks(band_plan, tmp_path, capsys):
    doc = json.load(open(band_plan))
    short = _variant(tmp_path, BAND_SPEC, lambda t: t.replace("max_flight_time_s = 900.0", "max_flight_time_s = 600.0")
                     .replace("reserve_s = 180.0", "reserve_s = 120.0"))
    code, out = _violations(band_plan, short, capsys)
    assert code == 1 and "endurance: flight time" in out and "+ reserve 120 s exceeds max_flight_time_s 600 s" in out
    ref = check_plan(band_plan, DAMAVAND_DTM, clearance_m=30, max_turn_deg=60, ceiling_amsl_m=5000,
                     max_flight_time_s=600, reserve_s=120, speeds=(12.0, 4.0, 2.5))
    assert any("reserve 120 s > 600" in p for p in ref), ref
    assert doc["mission"]["items"]


def test_the_via_mission_visits_each_point_and_a_moved_or_unheld_one_fails(via_plan, tmp_path, capsys):
    doc = json.load(open(via_plan))
    held = [it for it in doc["mission"]["items"] if it["command"] == 16 and it["params"][0] > 0]
    assert [(it["params"][0], it["params"][4], it["params"][5]) for it in held] == [(30, 44.259, -71.3187)]
    code, out = _violations(via_plan, VIA_SPEC, capsys)
    assert code == 0, out
    moved = _variant(tmp_path, VIA_SPEC, lambda t: t.replace("[44.2706, -71.3033]", "[44.2711, -71.3033]"), "m.toml")
    code, out = _violations(via_plan, moved, capsys)
    assert code == 1 and "via: via point 3 (44.2711000, -71.3033000) is not visited in order" in out, out
    longer = _variant(tmp_path, VIA_SPEC, lambda t: t.replace("loiter_s = 30", "loiter_s = 45"), "l.toml")
    code, out = _violations(via_plan, longer, capsys)
    assert code == 1 and "is passed but held 30 s, not the 45 s asked" in out, out
    ref = check_plan(via_plan, os.path.join(REPO, "dtm", "white_mountains_nh_srtm3.tif"), clearance_m=100,
                     max_turn_deg=60, ceiling_amsl_m=2200, via=((44.2711, -71.3033, 0.0),))
    assert ref == ["via point 1 (44.2711, -71.3033) is not at a waypoint held 0.0 s after the previous one"]
    order = check_plan(via_plan, os.path.join(REPO, "dtm", "white_mountains_nh_srtm3.tif"), clearance_m=100,
                       max_turn_deg=60, ceiling_amsl_m=2200,
                       via=((44.2706, -71.3033, 0.0), (44.2690, -71.3530, 0.0)))
    assert len(order) == 1 and order[0].startswith("via point 2")


# ----- the planner's view ------------------------------------------------------------------------------------
def test_the_curve_passes_each_via_point_with_a_continuous_tangent_and_the_population_gets_every_field():
    from nica_mission.planner import PlanningProblem, load_terrain_for

    spec = load_spec(VIA_SPEC)
    terrain = load_terrain_for(spec)
    p = PlanningProblem(spec, terrain)
    U = np.random.default_rng(3).random((16, p.lower.size))
    cp = p.control_points(U)
    pts = p._sample(cp)
    n = p.k + 1
    assert cp.shape == (16, p.pieces * n + 1, 3) and p.lower.size == 3 * (p.k + 3 * (p.k - 1)) + 2
    for j, idx in enumerate(p._joins):
        assert np.allclose(pts[:, idx, :2], p.via_local[j, :2], atol=1e-6)
        v, before, after = cp[:, (j + 1) * n], cp[:, (j + 1) * n - 1], cp[:, (j + 1) * n + 1]
        a, b = v - before, after - v
        cross = np.linalg.norm(np.cross(a, b), axis=1)
        assert np.all(cross <= 1e-9 * np.linalg.norm(a, axis=1) * np.linalg.norm(b, axis=1) + 1e-9)
        assert np.all(np.einsum("ij,ij->i", a, b) >= 0)      # the same direction: no reversal at the join
    ground = float(terrain.height_at_latlon(*spec.mission.via[1].position))
    assert np.allclose(pts[:, p._joins[1], 2], ground + 150.0)           # agl_m fixes the hut's altitude
    d = p.details(U, per_sample=True)
    for name in ("clearance_m", "turn_deg", "ceiling_m", "outside", "gradient_deg", "max_agl_m", "endurance_s"):
        assert getattr(d.violations, name).shape == (16,)
    assert np.all(d.samples.time_at_s[:, -1] <= d.time_s)
    assert np.allclose(d.time_s - d.samples.time_at_s[:, -1], p._fixed_time_s - p._takeoff_time_s - 30.0)
