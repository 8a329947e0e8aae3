"""Figures: ``show`` and ``plan --plot`` write images atomically; matplotlib stays out of start-up."""

from __future__ import annotations

import os
import subprocess
import sys

import pytest

from conftest import DEFAULT_SPEC
from nica_mission.cli import main

PNG = b"\x89PNG\r\n\x1a\n"


@pytest.fixture(scope="module")
def plan_file(tmp_path_factory, default_mission):
    from nica_mission.formats import write_mission

    path = tmp_path_factory.mktemp("show") / "north_tehran.plan"
    write_mission(path, default_mission)
    return path


def test_show_writes_a_png(plan_file, tmp_path, capsys):
    out = tmp_path / "fig.png"
    assert main(["show", str(plan_file), "--spec", DEFAULT_SPEC, "-o", str(out)]) == 0
    data = out.read_bytes()
    assert data.startswith(PNG) and len(data) > 50_000
    assert "figure written" in capsys.readouterr().out


def test_show_marks_violations_and_exits_1(plan_file, tmp_path, capsys):
    out = tmp_path / "bad.svg"
    assert main(["show", str(plan_file), "--spec", DEFAULT_SPEC, "--clearance", "700", "--no-3d",
                 "-o", str(out)]) == 1
    svg = out.read_text()
    assert "<svg" in svg and "seq " in svg   # violation labels are drawn


@pytest.mark.parametrize("target,words", [("fig.gif", "image type"), ("no/fig.png", "does not exist")])
def test_show_refuses_bad_outputs(plan_file, tmp_path, capsys, target, words):
    assert main(["show", str(plan_file), "--spec", DEFAULT_SPEC, "-o", str(tmp_path / target)]) == 2
    assert words in capsys.readouterr().err
    assert not [f for f in os.listdir(tmp_path) if f != "no"]


def test_plan_plot_writes_mission_and_convergence(tmp_path, capsys):
    out_plan, out_png = tmp_path / "m.plan", tmp_path / "m.png"
    code = main(["plan", DEFAULT_SPEC, "-o", str(out_plan), "--plot", str(out_png), "--json"])
    assert code == 0
    assert out_png.read_bytes().startswith(PNG) and out_plan.exists()
    assert '"plot"' in capsys.readouterr().out


def test_plan_plot_checks_its_path_before_planning(tmp_path, capsys):
    with pytest.raises(SystemExit) as exc:   # argparse's own usage error
        main(["plan", DEFAULT_SPEC, "-o", str(tmp_path / "m.plan"), "--plot", str(tmp_path / "x" / "m.png")])
    assert exc.value.code == 2 and not (tmp_path / "m.plan").exists()
    assert "does not exist" in capsys.readouterr().err


def test_figure_panels(default_mission):
    from nica_mission.plots import mission_figure
    from nica_mission.spec import load_spec
    from nica_mission.terrain import open_terrain
    from nica_mission.validate import Limits, validate

    spec = load_spec(DEFAULT_SPEC)
    terrain = open_terrain(spec.mission.dtm)
    rep = validate(default_mission, terrain, Limits.from_spec(spec))
    fig = mission_figure(default_mission, terrain, rep, history=([5200, 5100, 5000, 4000], [6000] * 4,
                                                                [30.0, 2.0, 0.0, 0.0]))
    titles = [ax.get_title() for ax in fig.axes]
    assert any(t.startswith("map") for t in titles) and any(t.startswith("altitude profile") for t in titles)
    assert any(t.startswith("3-D") for t in titles) and any(t.startswith("convergence") for t in titles)
    import matplotlib.pyplot as plt

    plt.close(fig)


def test_cli_start_up_does_not_import_matplotlib():
    code = ("import sys; from nica_mission.cli import build_parser; build_parser(); "
            "print(any(m.startswith('matplotlib') for m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert out.stdout.strip() == "False", out.stderr
