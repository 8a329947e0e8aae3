"""A .plan we write remembers its DTM (the ``nicaMission`` record, formats/plan.py): validate, show, follow and
rehearse use it when no --dtm (nor --spec) names one, say so, and refuse a missing or changed DTM in one line."""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import shutil

import pytest

from conftest import REPO
from nica_mission.cli import main

DAMAVAND_DTM = os.path.join(REPO, "dtm", "damavand_south_srtm1.tif")


@pytest.fixture(scope="module")
def project(tmp_path_factory):
    """A project folder holding a spec, its DTM and the .plan planned from it (plan/ beside dtm/)."""
    root = tmp_path_factory.mktemp("project")
    (root / "dtm").mkdir()
    (root / "plans").mkdir()
    shutil.copy(DAMAVAND_DTM, root / "dtm" / "d.tif")
    spec = open(os.path.join(REPO, "missions", "damavand.toml")).read()
    spec = "\n".join(f'dtm = "dtm/d.tif"' if line.startswith("dtm =") else line for line in spec.splitlines())
    (root / "d.toml").write_text(spec + "\n")
    assert main(["plan", str(root / "d.toml"), "-o", str(root / "plans" / "d.plan"), "--json"]) == 0
    return root


def _record(plan_path):
    return json.loads(open(plan_path).read())["nicaMission"]


def test_plan_records_its_dtm_relative_absolute_size_and_hash(project, capsys):
    rec = _record(project / "plans" / "d.plan")
    assert rec["version"] == 1
    (entry,) = rec["dtm"]
    dtm = project / "dtm" / "d.tif"
    assert entry["path"] == "../dtm/d.tif"
    assert entry["absolutePath"] == str(dtm)
    assert entry["bytes"] == dtm.stat().st_size
    assert entry["sha256"] == hashlib.sha256(dtm.read_bytes()).hexdigest()


def test_validate_and_show_use_the_recorded_dtm_and_say_so(project, capsys):
    plan = str(project / "plans" / "d.plan")
    capsys.readouterr()
    assert main(["validate", plan]) == 0
    out = capsys.readouterr().out
    assert "OK" in out and "as recorded in d.plan (no --dtm given)" in out and "d.tif" in out
    png = str(project / "plans" / "d.png")
    assert main(["show", plan, "-o", png]) == 0
    assert "as recorded in d.plan" in capsys.readouterr().out and os.path.getsize(png) > 10_000
    # the same answer as with the DTM named
    assert main(["validate", plan, "--dtm", str(project / "dtm" / "d.tif")]) == 0
    named = capsys.readouterr().out
    assert named.splitlines()[0] == out.splitlines()[0] and "recorded" not in named


def test_a_moved_project_finds_its_dtm_by_the_relative_path(project, tmp_path, capsys):
    moved = tmp_path / "moved"
    shutil.copytree(project, moved)
    os.rename(project / "dtm" / "d.tif", project / "dtm" / "gone.tif")    # the absolute path leads nowhere now
    try:
        assert main(["validate", str(moved / "plans" / "d.plan")]) == 0
        out = capsys.readouterr().out
        assert str(moved / "dtm" / "d.tif") in out or os.path.relpath(moved / "dtm" / "d.tif") in out, out
        # and the original, whose DTM both paths miss, is refused in one line naming the fix
        assert main(["validate", str(project / "plans" / "d.plan")]) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and "is missing" in err[0] and "give --dtm" in err[0], err
    finally:
        os.rename(project / "dtm" / "gone.tif", project / "dtm" / "d.tif")


def test_a_changed_dtm_is_refused_and_dtm_overrides(project, tmp_path, capsys):
    copy = tmp_path / "p"
    shutil.copytree(project, copy)
    data = bytearray((copy / "dtm" / "d.tif").read_bytes())
    data[-1] ^= 0xFF
    (copy / "dtm" / "d.tif").write_bytes(bytes(data))
    os.rename(project / "dtm" / "d.tif", project / "dtm" / "gone.tif")
    try:
        assert main(["validate", str(copy / "plans" / "d.plan")]) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and "has changed since the plan was written" in err[0], err
        assert main(["show", str(copy / "plans" / "d.plan"), "-o", str(tmp_path / "x.png")]) == 2
        assert "has changed" in capsys.readouterr().err and not (tmp_path / "x.png").exists()
    finally:
        os.rename(project / "dtm" / "gone.tif", project / "dtm" / "d.tif")
    assert main(["validate", str(copy / "plans" / "d.plan"), "--dtm", DAMAVAND_DTM]) == 0


def test_a_file_without_a_record_asks_for_dtm(tmp_path, default_mission, capsys):
    from nica_mission.formats import write_mission

    path = tmp_path / "bare.plan"
    write_mission(path, default_mission)
    assert "nicaMission" not in json.loads(path.read_text())
    assert main(["validate", str(path)]) == 2
    err = capsys.readouterr().err
    assert "records no DTM; give --dtm" in err


def test_a_malformed_record_is_one_line_naming_it(project, tmp_path, capsys):
    doc = json.loads((project / "plans" / "d.plan").read_text())
    doc["nicaMission"]["dtm"][0]["sha256"] = "xyz"
    bad = tmp_path / "bad.plan"
    bad.write_text(json.dumps(doc))
    assert main(["validate", str(bad), "--dtm", DAMAVAND_DTM]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "nicaMission.dtm[0]" in err[0] and "sha256" in err[0], err


def test_convert_and_follow_carry_the_record(project, tmp_path, capsys):
    plan = str(project / "plans" / "d.plan")
    again = tmp_path / "again.plan"
    assert main(["convert", plan, str(again)]) == 0
    rec = _record(again)["dtm"][0]
    assert rec["absolutePath"] == str(project / "dtm" / "d.tif") and rec == {**_record(plan)["dtm"][0],
                                                                              "path": rec.get("path")}
    followed = project / "plans" / "f.plan"
    assert main(["follow", plan, "--clearance", "60", "--climb-rate", "4", "--descent-rate", "2.5", "--speed",
                 "12", "-o", str(followed)]) == 0
    assert "as recorded in d.plan" in capsys.readouterr().out
    assert _record(followed)["dtm"][0]["path"] == "../dtm/d.tif"
    assert main(["validate", str(followed), "--clearance", "60"]) == 0


def test_rehearse_takes_the_recorded_dtm(project):
    from nica_mission.cli.rehearse import _inputs

    args = argparse.Namespace(plan=str(project / "plans" / "d.plan"), spec=None, dtm=None, clearance=60.0,
                              autopilot=None)
    mission, terrain, clearance, name, rates, note = _inputs(args)
    assert os.path.samefile(terrain.path, project / "dtm" / "d.tif")
    assert "as recorded in d.plan" in note and clearance == 60.0


def test_a_mosaic_records_every_tile_in_order(tmp_path, capsys):
    """A spec's list of tiles is recorded tile by tile and comes back as the same mosaic."""
    from nica_mission.formats import read_mission
    from nica_mission.formats.plan import DtmRecord

    sys_dtm = tmp_path / "t.tif"
    shutil.copy(DAMAVAND_DTM, sys_dtm)
    spec = open(os.path.join(REPO, "missions", "damavand.toml")).read()
    spec = "\n".join(f'dtm = ["t.tif"]' if line.startswith("dtm =") else line for line in spec.splitlines())
    (tmp_path / "m.toml").write_text(spec + "\n")
    assert main(["plan", str(tmp_path / "m.toml"), "-o", str(tmp_path / "m.plan"), "--json"]) == 0
    capsys.readouterr()
    rec = read_mission(tmp_path / "m.plan").metadata["dtm"]
    assert isinstance(rec, DtmRecord) and [f.recorded for f in rec.files] == ["t.tif"]
    assert main(["validate", str(tmp_path / "m.plan")]) == 0
