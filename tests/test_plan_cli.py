"""`nica-mission plan`: the default run, reproducibility, and one-line errors for bad inputs."""

import json
import os
import re
import subprocess
import sys

import pytest

from conftest import REPO

DEFAULT_SPEC = os.path.join(REPO, "missions", "north_tehran.toml")


def run_cli(*args, cwd):
    return subprocess.run([sys.executable, "-m", "nica_mission", *args], cwd=cwd, capture_output=True,
                          text=True, timeout=120)


def test_plan_without_arguments_writes_the_default_mission(tmp_path):
    r = run_cli("plan", cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    out = tmp_path / "north_tehran.plan"
    assert out.is_file()
    doc = json.loads(out.read_text())
    assert doc["fileType"] == "Plan"
    for word in ("path length", "flight time", "min clearance", "max turn", "waypoints", "algorithm",
                 "evaluations", "seconds"):
        assert word in r.stdout


def test_json_summary_has_the_documented_keys(tmp_path):
    r = run_cli("plan", DEFAULT_SPEC, "--seed", "3", "-o", str(tmp_path / "a.plan"), "--json", cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    s = json.loads(r.stdout)
    for key in ("feasible", "length_m", "flight_time_s", "min_clearance_m", "max_turn_deg", "waypoints",
                "algorithm", "seed", "evaluations", "seconds"):
        assert key in s
    assert s["feasible"] is True and s["seed"] == 3 and s["algorithm"] == "nica"
    assert s["min_clearance_m"] >= 300.0 and s["max_turn_deg"] <= 60.0


def test_same_seed_same_bytes(tmp_path):
    from nica_mission.cli import main

    a, b = tmp_path / "a.plan", tmp_path / "b.plan"
    assert main(["plan", DEFAULT_SPEC, "--seed", "5", "-o", str(a)]) == 0
    assert main(["plan", DEFAULT_SPEC, "--seed", "5", "-o", str(b)]) == 0
    assert a.read_bytes() == b.read_bytes()
    c = tmp_path / "c.plan"
    assert main(["plan", DEFAULT_SPEC, "--seed", "6", "-o", str(c)]) == 0
    assert a.read_bytes() != c.read_bytes()


def _spec(tmp_path, text):
    base = open(DEFAULT_SPEC).read().replace('"../dtm/', f'"{REPO}/dtm/')
    p = tmp_path / "bad.toml"
    p.write_text(text(base))
    return str(p)


BAD = {
    "unknown key": (lambda s: s.replace("[vehicle]", "[vehicle]\ncruise_sped_mps = 3"), "vehicle.cruise_sped_mps"),
    "launch outside": (lambda s: s.replace("launch = [35.800, 51.500]", "launch = [40.0, 51.5]"),
                       "mission.launch"),
    "negative clearance": (lambda s: s.replace("clearance_m = 300.0", "clearance_m = -5"),
                           "constraints.clearance_m"),
    "unknown algorithm": (lambda s: re.sub(r'(?m)^algorithm = .*$', 'algorithm = "simplex"', s),
                          "planner.algorithm"),
    "missing dtm": (lambda s: s.replace("north_tehran_globe30s.tif", "nowhere.tif"), "nowhere.tif"),
    "not toml": (lambda s: "this is [not toml\n", "not valid TOML"),
}


@pytest.mark.parametrize("case", sorted(BAD))
def test_bad_input_one_line_exit_2_no_file(case, tmp_path):
    edit, must_name = BAD[case]
    spec = _spec(tmp_path, edit)
    out = tmp_path / "out.plan"
    r = run_cli("plan", spec, "-o", str(out), cwd=tmp_path)
    assert r.returncode == 2, (r.stdout, r.stderr)
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1, r.stderr
    assert "Traceback" not in r.stderr and must_name in lines[0]
    assert not out.exists()
    assert not [p for p in os.listdir(tmp_path) if p.endswith(".plan") or p.startswith(".nica-")]


def test_bad_flag_values(tmp_path):
    r = run_cli("plan", DEFAULT_SPEC, "--clearance", "-1", "-o", str(tmp_path / "x.plan"), cwd=tmp_path)
    assert r.returncode == 2 and "clearance_m" in r.stderr and len(r.stderr.strip().splitlines()) == 1
    r = run_cli("plan", DEFAULT_SPEC, "--autopilot", "px4", "--frame", "terrain", "-o", str(tmp_path / "x.plan"),
                cwd=tmp_path)
    assert r.returncode == 2 and "--frame amsl" in r.stderr
    assert not (tmp_path / "x.plan").exists()


def test_infeasible_exits_1_and_writes_nothing(tmp_path):
    out = tmp_path / "x.plan"
    # A ceiling below the ridge with a clearance the valley cannot give: no trajectory can exist.
    spec = _spec(tmp_path, lambda s: s.replace("ceiling_amsl_m = 4800.0", "ceiling_amsl_m = 2700.0"))
    r = run_cli("plan", spec, "--iterations", "20", "-o", str(out), cwd=tmp_path)
    assert r.returncode == 1, r.stderr
    assert "no feasible" in r.stderr and "violation" in r.stdout
    assert not out.exists()
