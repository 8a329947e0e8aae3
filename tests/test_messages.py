"""What a pilot reads: infeasible plans located, summaries whose numbers agree and name their kind, help texts
that work on the default spec."""

from __future__ import annotations

import os

import numpy as np
import pytest

from conftest import DEFAULT_SPEC, REPO
from nica_mission.cli import build_parser, main

WHITE_SPEC = os.path.join(REPO, "missions", "white_mountains.toml")


@pytest.fixture(scope="module")
def infeasible():
    from nica_mission.planner import PlanningProblem, plan
    from nica_mission.spec import load_spec

    # 2 generations of 10 random countries (seed 0) do not clear the Presidential Range; 3 already do. The
    # terrain-aware seed route clears it from the first generation, so it is left out here.
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(PlanningProblem, "seed_fraction", 0.0)
        result = plan(load_spec(WHITE_SPEC).replace("planner", iterations=2, population=10))
    assert not result.feasible
    return result


# ----- infeasible plans: where, which constraint, how much ------------------------------------------------------
def test_binding_constraint_is_the_worst_sample(infeasible):
    from nica_mission.infeasible import binding_constraints

    problem, u = infeasible.problem, infeasible.optimize.x
    binding = binding_constraints(problem, u)
    assert binding and binding[0].constraint == "clearance"
    b = binding[0]
    s = problem.details(u[None, :], per_sample=True).samples
    deficit = s.clearance_deficit_m[0]
    assert b.amount == pytest.approx(deficit.max()) and b.sample == int(np.argmax(deficit))
    # the aggregate the optimizer sees is max + mean of the same per-sample deficits
    assert infeasible.violations["clearance_m"] == pytest.approx(deficit.max() + deficit.mean())
    # the worst sample is where the curve is lowest against the terrain it must clear
    assert b.alt_amsl_m - b.terrain_top_m == pytest.approx(problem.clearance_m - b.amount)
    assert 0 < b.dist_m < b.length_m
    lat, lon = problem.terrain.latlon_from_local(*s.points[0, b.sample, :2])
    assert (b.lat_deg, b.lon_deg) == pytest.approx((float(lat), float(lon)))
    text = b.describe()
    assert text.startswith(f"clearance: {b.amount:.0f} m short of S_d 100 m") and "km along the path" in text


def test_per_sample_details_agree_with_the_population_figures(infeasible):
    problem = infeasible.problem
    rng = np.random.default_rng(1)
    U = rng.random((6, problem.lower.size))
    plain, full = problem.details(U), problem.details(U, per_sample=True)
    assert plain.samples is None
    np.testing.assert_array_equal(plain.time_s, full.time_s)
    np.testing.assert_array_equal(plain.violations.total, full.violations.total)
    s = full.samples
    np.testing.assert_allclose(s.turn_excess_deg.max(axis=1), full.violations.turn_deg)
    np.testing.assert_allclose(s.ceiling_excess_m.max(axis=1), full.violations.ceiling_m)
    np.testing.assert_allclose(s.clearance_deficit_m.max(axis=1) + s.clearance_deficit_m.mean(axis=1),
                               full.violations.clearance_m)


def test_plan_without_a_feasible_trajectory_says_where(tmp_path, capsys, random_start):
    import json

    code = main(["plan", WHITE_SPEC, "--iterations", "2", "--population", "10", "-o", str(tmp_path / "m.plan"),
                 "--json"])
    assert code == 1 and not (tmp_path / "m.plan").exists()
    out, err = capsys.readouterr()
    summary = json.loads(out)
    assert summary["binding"][0].startswith("clearance: ") and "km along the path" in summary["binding"][0]
    assert "no feasible trajectory found: the best curve breaks the clearance most" in err


# ----- summaries -------------------------------------------------------------------------------------------------
def test_gate_lists_every_violation_or_how_many_more():
    from nica_mission.cli.summary import MAX_LISTED_VIOLATIONS, format_summary

    n = MAX_LISTED_VIOLATIONS + 4
    text = format_summary({"feasible": False, "violations": {f"validate {i + 1}": f"seq {i}: clearance"
                                                             for i in range(n)}})
    assert text.count("violation: seq") == MAX_LISTED_VIOLATIONS
    assert "and 4 more (--json lists all)" in text
    few = format_summary({"violations": {"validate 1": "seq 3: clearance"}})
    assert "more" not in few and few.count("violation: ") == 1


def test_pipeline_gate_keeps_all_violations(monkeypatch):
    """The validate gate's summary holds every finding (the text summary cuts, --json does not): the gate is
    run under an 800 m clearance the planner (300 m) did not plan for."""
    from dataclasses import replace

    from nica_mission.flight import Limits
    from nica_mission.pipeline import plan_mission
    from nica_mission.spec import load_spec

    original = Limits.from_spec.__func__
    monkeypatch.setattr(Limits, "from_spec", classmethod(lambda cls, spec, **kw: replace(
        original(cls, spec, **kw), clearance_m=800.0)))
    planned = plan_mission(load_spec(DEFAULT_SPEC))
    assert planned.refused and planned.refused.startswith("the mission fails validate (")
    n = int(planned.refused.split("(")[1].split()[0])
    assert n > 5 and len(planned.summary["violations"]) == n


def test_summary_numbers_agree_with_the_figure(default_mission):
    from nica_mission.cli.summary import format_summary
    from nica_mission.flight import Limits, validate
    from nica_mission.mission import summarize
    from nica_mission.planner import load_terrain_for
    from nica_mission.plots import findings, items_phrase
    from nica_mission.spec import load_spec

    spec = load_spec(DEFAULT_SPEC)
    report = validate(default_mission, load_terrain_for(spec), Limits.from_spec(spec))
    summary = summarize(default_mission, spec, report)
    summary["curve_time_s"] = 1234.0
    text = format_summary(summary)
    phrase = items_phrase(len(default_mission.items), default_mission.has_home_item)
    assert f"items: {phrase.replace(' items', '', 1)}" in text            # the figure title's count
    assert findings(default_mission, report)[0].startswith(phrase)
    assert f"max altitude: {report.max_amsl_m:,.0f} m AMSL flown (ceiling 4,800 m AMSL: a limit)" in text
    assert ", the converted mission as the flight model flies it" in text
    assert "curve time: 1,234 s (the optimizer's time model of its best curve" in text
    assert "frame: terrain (QGC: Terrain Frame; MAV_FRAME_GLOBAL_TERRAIN_ALT)" in text


# ----- help and defaults -----------------------------------------------------------------------------------------
def _subparser(name):
    parser = build_parser()
    sub = next(a for a in parser._actions if a.__class__.__name__ == "_SubParsersAction")
    return parser, sub.choices[name]


def test_every_plan_option_has_help():
    _, plan = _subparser("plan")
    missing = [a.option_strings for a in plan._actions if a.option_strings and not a.help]
    assert not missing


@pytest.mark.parametrize("argv", [["--option", "n_imperialists=8"], ["--algorithm", "nica", "--option", "zeta0=10"]])
def test_plan_help_examples_work_on_the_default_spec(argv):
    from nica_mission.cli.plan import apply_overrides
    from nica_mission.spec import load_spec

    _, plan = _subparser("plan")
    help_text = plan.format_help().replace("\n", " ")
    assert " ".join(argv).replace("  ", " ") in " ".join(help_text.split())
    args = plan.parse_args(argv)
    spec = apply_overrides(load_spec(DEFAULT_SPEC), args)   # raises SpecError if the example is wrong
    key, value = argv[-1].split("=")
    assert spec.planner.options[key] == int(value)


def test_planner_keys_listed_once():
    from nica_mission.spec import known_planner_keys

    for algorithm in ("ica", "nica", "pso", "ga"):
        keys = known_planner_keys(algorithm)
        assert len(keys) == len(set(keys)) and "population" in keys


def test_help_texts_name_the_truth():
    parser, convert = _subparser("convert")
    assert "NICA." not in parser.description and "ICA by default" in parser.description
    text = convert.format_help()
    assert ".kml" in text and ".geojson" in text
    _, plan = _subparser("plan")
    text = " ".join(plan.format_help().split())
    assert "QGC: Terrain Frame" in text and "QGC: Relative To Launch" in text and "3-D" not in text


def test_benchmark_progress_shows_one_total(monkeypatch):
    import io

    from nica_mission.cli import benchmark
    from nica_mission.cli._common import Progress

    class Tty(io.StringIO):
        def isatty(self):
            return True

    stream = Tty()
    seen = {}

    def fake_run_all(runs, workers, dask, progress):
        for done in range(1, len(runs) + 1):
            progress(done, len(runs))
        seen["ok"] = True
        return []

    monkeypatch.setattr("nica_mission.comparison.run_all", fake_run_all)
    import nica_mission.cli._common as common

    monkeypatch.setattr(common, "Progress", lambda total, label: Progress(total, label, stream))

    class Args:
        workers, dask = 1, None

    benchmark._run([1, 2, 3], Args, "runs")
    assert seen["ok"]
    bars = [chunk for chunk in stream.getvalue().split("\r") if "/3" in chunk]
    assert bars and bars[-1].rstrip().endswith("3/3"), bars   # "3/3", not "3/3 3"


def test_shipped_specs_by_name_from_anywhere(tmp_path, monkeypatch, capsys):
    from nica_mission.cli._common import shipped_specs

    monkeypatch.chdir(tmp_path)
    assert "damavand" in shipped_specs() and "white_mountains_network" not in shipped_specs()
    for arg in ("damavand", "missions/damavand.toml"):
        assert main(["plan", arg, "--iterations", "3", "--population", "10", "-o", "d.plan"]) == 0
        assert (tmp_path / "d.plan").exists()
        (tmp_path / "d.plan").unlink()
    assert main(["plan", "nowhere", "-o", "d.plan"]) == 2
    err = capsys.readouterr().err
    assert "nowhere: no such spec file" in err and "damavand" in err and "north_tehran" in err


def test_benchmark_json_and_png_are_as_readable_as_missions(tmp_path):
    import stat

    from nica_mission.cli.benchmark import _write_json
    from nica_mission.comparison import plot_convergence

    umask = os.umask(0o022)
    try:
        _write_json(str(tmp_path / "b.json"), {"a": 1})
        plot_convergence({"ica": ([0, 1], [2.0, 1.0], None)}, str(tmp_path / "c.png"), title="t")
    finally:
        os.umask(umask)
    for name in ("b.json", "c.png"):
        assert stat.S_IMODE(os.stat(tmp_path / name).st_mode) == 0o644, name
