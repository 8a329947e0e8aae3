"""Spec validation messages and the pure geometry of trajectory.py."""

import numpy as np
import pytest

from conftest import REPO, shipped_specs
from nica_mission import trajectory as tr
from nica_mission.errors import SpecError
from nica_mission.spec import load_spec

BASE = """
[mission]
name = "t"
dtm = "{dtm}"
launch = [35.8, 51.5]
landing = [36.06, 51.15]
{extra}
"""


def write(tmp_path, extra="", dtm=f"{REPO}/dtm/north_tehran_globe30s.tif"):
    p = tmp_path / "s.toml"
    p.write_text(BASE.format(dtm=dtm, extra=extra))
    return p


def test_shipped_specs_load():
    specs = [load_spec(p) for p in shipped_specs()]
    assert {s.mission.name for s in specs} >= {"north_tehran", "damavand", "white_mountains", "n44w072"}


def test_defaults_and_relative_dtm(tmp_path):
    s = load_spec(write(tmp_path, dtm="x.tif"))
    assert s.mission.dtm == str(tmp_path / "x.tif")
    assert s.planner.algorithm == "nica" and s.output.frame == "terrain"


@pytest.mark.parametrize("extra, key", [
    ("[vehicle]\ntype = 'blimp'", "vehicle.type"),
    ("[vehicle]\ncruise_speed_mps = 0", "vehicle.cruise_speed_mps"),
    ("[constraints]\nmax_turn_deg = 200", "constraints.max_turn_deg"),
    ("[constraints]\nclearance_m = 'high'", "constraints.clearance_m"),
    ("[planner]\npopulation = 2.5", "planner.population"),
    ("[planner]\nzeta9 = 1", "planner.zeta9"),
    ("[planner]\nalgorithm = 'ica'\nzeta0 = 3", "planner.zeta0"),
    ("[output]\nframe = 'agl'", "output.frame"),
    ("[output]\nautopilot = 'px4'", "output.frame"),
    ("[extras]\na = 1", "[extras]"),
    ("[mission.sub]\na = 1", "mission.sub"),
])
def test_each_bad_value_names_its_key(tmp_path, extra, key):
    with pytest.raises(SpecError) as err:
        load_spec(write(tmp_path, extra))
    assert key in str(err.value) and "\n" not in str(err.value)


def test_latlon_ranges(tmp_path):
    p = tmp_path / "s.toml"
    p.write_text(BASE.format(dtm="x.tif", extra="").replace("[35.8, 51.5]", "[91, 51.5]"))
    with pytest.raises(SpecError, match=r"mission.launch\[0\]"):
        load_spec(p)


def test_replace_revalidates(tmp_path):
    s = load_spec(write(tmp_path))
    assert s.replace("planner", seed=4).planner.seed == 4
    with pytest.raises(SpecError, match="constraints.clearance_m"):
        s.replace("constraints", clearance_m=-1.0)


def test_bernstein_is_a_partition_of_unity_and_hits_the_ends():
    B = tr.bernstein_matrix(7, np.linspace(0, 1, 50))
    assert np.allclose(B.sum(axis=1), 1.0)
    cp = np.random.default_rng(0).normal(size=(5, 8, 3))
    pts = tr.bezier_points(cp, 50)
    assert pts.shape == (5, 50, 3)
    assert np.allclose(pts[:, 0], cp[:, 0]) and np.allclose(pts[:, -1], cp[:, -1])


def test_angles_and_times():
    line = np.array([[0, 0, 0], [1, 0, 0], [2, 0, 0]], float)
    corner = np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0]], float)
    assert tr.turn_angles_deg(line)[0] == pytest.approx(0.0)
    assert tr.turn_angles_deg(corner)[0] == pytest.approx(90.0)
    climb = np.array([[0, 0, 0], [100, 0, 100]], float)
    assert tr.climb_angles_deg(climb)[0] == pytest.approx(45.0)
    # 100 m at 10 m/s = 10 s, 100 m climb at 5 m/s = 20 s: the slower governs
    assert tr.segment_times_s(climb, 10.0, 5.0, 2.0)[0] == pytest.approx(20.0)
    assert tr.segment_times_s(climb[::-1], 10.0, 5.0, 2.0)[0] == pytest.approx(50.0)
    assert tr.arc_length(corner) == pytest.approx(2.0)
