"""Benchmark figures go to benchmarks-out/ (or where a flag says), never loose into the current folder, and the
output names every file written."""

from __future__ import annotations

import os

from conftest import DEFAULT_SPEC
from nica_mission.cli import main


def test_functions_figures_default_to_benchmarks_out(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    assert main(["benchmark", "functions", "--runs", "1", "--iterations", "3", "--population", "10",
                 "--functions", "F1,F2", "--algorithms", "ica", "--json", "t3.json"]) == 0
    out = capsys.readouterr().out
    assert sorted(os.listdir(tmp_path)) == ["benchmarks-out", "t3.json"]
    assert sorted(os.listdir(tmp_path / "benchmarks-out")) == ["convergence_F1.png", "convergence_F2.png"]
    for name in ("benchmarks-out/convergence_F1.png", "benchmarks-out/convergence_F2.png", "t3.json"):
        assert f"wrote {name}" in out


def test_planner_figure_defaults_to_benchmarks_out_and_no_plots_writes_nothing(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    args = ["benchmark", "planner", DEFAULT_SPEC, "--runs", "1", "--evaluations", "200", "--population", "20",
            "--algorithms", "ica"]
    assert main(args + ["--no-plots"]) == 0
    assert os.listdir(tmp_path) == []
    assert main(args) == 0
    assert os.listdir(tmp_path / "benchmarks-out") == ["fig8_north_tehran.png"]
    assert "wrote benchmarks-out/fig8_north_tehran.png" in capsys.readouterr().out
