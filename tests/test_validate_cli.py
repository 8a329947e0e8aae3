"""``nica-mission validate`` and ``show`` from the command line: exit codes, reports, the bad-input corpus."""

from __future__ import annotations

import json
import os
import shutil
from dataclasses import replace

import pytest

from conftest import DEFAULT_DTM, DEFAULT_SPEC, REPO
from nica_mission.cli import main

# The one corpus of malformed files is the readers' (test_formats): every such file must also make validate
# exit 2 with one line naming it. Beside them, what only the flight model can refuse.
from test_formats import _FORMAT_ERRORS  # noqa: E402


def _model_errors(default_mission):
    from nica_mission.formats.plan import dumps_plan

    doc = json.loads(dumps_plan(default_mission))
    unknown = json.loads(json.dumps(doc))
    unknown["mission"]["items"][3]["command"] = 9999
    empty = json.loads(json.dumps(doc))
    empty["mission"]["items"] = []
    return {"unknown_command.plan": (json.dumps(unknown), "unknown command 9999"),
            "empty_mission.plan": (json.dumps(empty), "no items")}


@pytest.fixture(scope="module")
def corpus(tmp_path_factory, default_mission):
    """file name -> (path, words its one-line error must hold besides the name)."""
    folder = tmp_path_factory.mktemp("bad")
    cases = {f"{label.replace(' ', '_')}{ext}": (text, expected) for ext, label, text, expected in _FORMAT_ERRORS}
    cases.update(_model_errors(default_mission))
    out = {}
    for name, (text, expected) in cases.items():
        (folder / name).write_text(text)
        out[name] = (str(folder / name), expected)
    return out


_NAMES = sorted({f"{label.replace(' ', '_')}{ext}" for ext, label, _, _ in _FORMAT_ERRORS}
                | {"unknown_command.plan", "empty_mission.plan"})


def run(capsys, *argv):
    code = main(list(argv))
    out, err = capsys.readouterr()
    return code, out, err


@pytest.mark.parametrize("name", _NAMES)
def test_bad_file_gives_exit_2_and_one_line_naming_it(capsys, tmp_path, corpus, name):
    path, expected = corpus[name]
    report = tmp_path / "report.json"
    code, out, err = run(capsys, "validate", path, "--dtm", DEFAULT_DTM, "--clearance", "100",
                         "--json", str(report))
    assert code == 2
    assert out == ""
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    assert name in lines[0] and expected in lines[0], lines[0]
    assert "Traceback" not in err
    doc = json.loads(report.read_text())       # the report itself is complete, and says why
    assert doc["exit_code"] == 2 and doc["files"][0]["status"] == "error"


@pytest.fixture(scope="module")
def default_plan(tmp_path_factory, default_mission):
    from nica_mission.formats import write_mission

    path = tmp_path_factory.mktemp("plans") / "north_tehran.plan"
    write_mission(path, default_mission)
    return str(path)


def test_dtm_without_crs(capsys, tmp_path, default_plan):
    import numpy as np
    import rasterio
    from rasterio.transform import from_origin

    dtm = tmp_path / "nocrs.tif"
    with rasterio.open(dtm, "w", driver="GTiff", width=20, height=20, count=1, dtype="int16",
                       transform=from_origin(51.0, 36.1, 0.02, 0.02)) as ds:
        ds.write(np.full((1, 20, 20), 1500, dtype=np.int16))
    code, out, err = run(capsys, "validate", default_plan, "--dtm", str(dtm))
    assert code == 2 and len(err.strip().splitlines()) == 1
    assert "nocrs.tif" in err and "coordinate reference system" in err


def test_dtm_not_covering_the_mission(capsys, default_plan):
    other = os.path.join(REPO, "dtm", "white_mountains_nh_srtm3.tif")
    code, out, err = run(capsys, "validate", default_plan, "--dtm", other)
    assert code == 2 and "does not cover the mission" in err and "white_mountains" in err
    assert len(err.strip().splitlines()) == 1


@pytest.mark.parametrize("argv,words", [
    (["--dtm", "nowhere.tif"], "no such DTM file"),
    (["--dtm", DEFAULT_DTM, "--clearance", "-5"], "--clearance"),
    (["--dtm", DEFAULT_DTM, "--speed", "0"], "--speed"),
    ([], "give --dtm"),
    (["--spec", "nowhere.toml"], "no such spec file"),
])
def test_bad_flags(capsys, default_plan, argv, words):
    code, out, err = run(capsys, "validate", default_plan, *argv)
    assert code == 2 and words in err and len(err.strip().splitlines()) == 1


def test_default_mission_passes_with_its_spec(capsys, tmp_path, default_plan):
    report = tmp_path / "r.json"
    code, out, err = run(capsys, "validate", default_plan, "--spec", DEFAULT_SPEC, "--json", str(report))
    assert code == 0, out + err
    assert out.startswith(default_plan + ": OK:") and err == ""
    doc = json.loads(report.read_text())
    f = doc["files"][0]
    assert doc["exit_code"] == 0 and f["status"] == "ok" and f["violations"] == []
    assert f["limits"]["clearance_m"] == 300 and f["dtm"].endswith("north_tehran_globe30s.tif")


def test_violations_exit_1_listing_seq_position_margin(capsys, tmp_path, default_mission):
    from nica_mission.formats import write_mission

    items = list(default_mission.items)
    k = 10
    items[k] = replace(items[k], z=250.0)   # terrain frame: 50 m under S_d = 300 above the DTM, more above its quad
    bad = tmp_path / "low.plan"
    write_mission(bad, replace(default_mission, items=tuple(items)))
    report = tmp_path / "r.json"
    code, out, err = run(capsys, "validate", str(bad), "--spec", DEFAULT_SPEC, "--json", str(report))
    assert code == 1 and err == ""
    lines = out.splitlines()
    assert lines[0] == f"{bad}: 2 violations"
    assert all(line.startswith(f"  seq {k}") and "margin -" in line for line in lines[1:3])
    v = json.loads(report.read_text())["files"][0]["violations"][0]
    # Over the waypoint itself an ArduPilot vehicle is 250 m above the ground it holds (AP_Terrain's grid of
    # the heights our server sends, nica_mission.ap_terrain), judged against the conservative terrain there.
    from nica_mission import ap_terrain
    from nica_mission.terrain import open_terrain

    t = open_terrain(DEFAULT_DTM)
    u, vv = t.pixel_from_latlon(items[k].lat_deg, items[k].lon_deg)
    held = float(ap_terrain.grid_height_m(t, items[k].lat_deg, items[k].lon_deg))
    at_wp = 250.0 + held - float(t.quad_max_at_pixel(u, vv)) - 300.0
    assert v["seq"] == k and v["kind"] == "clearance" and v["margin"] <= min(-50.0, at_wp) + 1e-3
    assert v["lat_deg"] == pytest.approx(items[k].lat_deg) and v["alt_amsl_m"] > 0


def test_several_files_worst_exit_code_and_dtm_folder(capsys, tmp_path, default_plan, corpus):
    low = tmp_path / "strict.plan"
    shutil.copy(default_plan, low)
    report = tmp_path / "all.json"
    code, out, err = run(capsys, "validate", default_plan, corpus["lat_91.plan"][0],
                         "--dtm", os.path.join(REPO, "dtm"), "--clearance", "600", "--json", str(report))
    assert code == 2
    statuses = [f["status"] for f in json.loads(report.read_text())["files"]]
    assert statuses == ["violations", "error"]
    code, out, err = run(capsys, "validate", default_plan, str(low), "--dtm", os.path.join(REPO, "dtm"),
                         "--clearance", "300", "-q")
    assert code == 0 and out == "" and err == ""


def test_wpl_file_validates_like_the_plan(capsys, tmp_path, default_mission):
    from nica_mission.formats import write_mission

    path = tmp_path / "north_tehran.waypoints"
    write_mission(path, default_mission)
    code, out, err = run(capsys, "validate", str(path), "--spec", DEFAULT_SPEC)
    assert code == 0, out + err


def test_json_folder_missing_writes_nothing(capsys, tmp_path, default_plan):
    target = tmp_path / "no" / "r.json"
    code, out, err = run(capsys, "validate", default_plan, "--dtm", DEFAULT_DTM, "--json", str(target))
    assert code == 2 and "does not exist" in err and not target.parent.exists()


def test_cli_process_exit_codes(tmp_path, default_plan, corpus):
    """The installed entry point: exit 0 on the default mission, 2 and one line on a bad file."""
    import subprocess
    import sys

    ok = subprocess.run([sys.executable, "-m", "nica_mission", "validate", default_plan, "--spec", DEFAULT_SPEC],
                        capture_output=True, text=True, timeout=60)
    assert ok.returncode == 0, ok.stderr
    bad = subprocess.run([sys.executable, "-m", "nica_mission", "validate", corpus["unknown_frame.plan"][0],
                          "--dtm", DEFAULT_DTM], capture_output=True, text=True, timeout=60)
    assert bad.returncode == 2 and len(bad.stderr.strip().splitlines()) == 1 and bad.stdout == ""


def test_validate_start_up_imports_neither_scipy_nor_matplotlib(default_plan):
    """validate's start-up is most of its time (benchmarks/validate_speed.py, target < 0.5 s): the default
    mission (ArduCopter, terrain frame, so the terrain offset's lag bound runs) is validated in a fresh process
    without scipy (scipy.special alone took 0.11-0.22 s to import) or matplotlib."""
    import subprocess
    import sys

    code = ("import sys; from nica_mission.cli import main; rc = main(['validate', sys.argv[1], '--spec', "
            "sys.argv[2]]); print(rc, sorted({m.split('.')[0] for m in sys.modules} & {'scipy', 'matplotlib'}))")
    out = subprocess.run([sys.executable, "-c", code, default_plan, DEFAULT_SPEC], capture_output=True, text=True,
                         timeout=60)
    assert out.stdout.strip().splitlines()[-1] == "0 []", out.stdout + out.stderr
