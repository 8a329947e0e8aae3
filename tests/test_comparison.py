"""Repeated runs, Table 3, the planner comparison and the ``benchmark`` command."""

from __future__ import annotations

import json
import os

import numpy as np
import pytest

from nica_mission import comparison as cmp
from nica_mission.cli import main
from nica_mission.errors import NicaError

SPEC = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "missions", "north_tehran.toml")


def small_runs():
    return cmp.function_runs(["F2", "F4"], runs=3, iterations=8, population=20, seed=11)


def test_parallel_runs_equal_serial_runs():
    runs = small_runs()
    serial = cmp.run_all(runs)
    parallel = cmp.run_all(runs, workers=2)
    assert len(serial) == len(parallel) == 2 * 4 * 3
    assert all(a.same_outcome(b) for a, b in zip(serial, parallel))
    # The runs differ from each other: the check above is not vacuous.
    assert len({r.fun for r in serial}) > 4


def test_runs_on_a_dask_local_cluster_equal_serial_runs():
    distributed = pytest.importorskip("distributed")
    runs = small_runs()[:8]
    with distributed.LocalCluster(n_workers=1, threads_per_worker=2, processes=False, host="127.0.0.1",
                                  protocol="tcp", dashboard_address=None) as cluster:
        assert cluster.scheduler_address.startswith("tcp://127.0.0.1:")
        seen = []
        remote = cmp.run_all(runs, dask=cluster.scheduler_address, progress=lambda d, t: seen.append(d))
    serial = cmp.run_all(runs)
    assert all(a.same_outcome(b) for a, b in zip(serial, remote))
    assert seen[0] == 0 and seen[-1] == len(runs)


def test_an_unreachable_dask_scheduler_is_a_one_line_error():
    pytest.importorskip("distributed")
    with pytest.raises(NicaError, match="cannot reach"):
        cmp.run_all(small_runs()[:1], dask="tcp://127.0.0.1:9", dask_timeout_s=1.0)


def test_progress_is_reported_for_every_run():
    seen = []
    cmp.run_all(small_runs()[:5], progress=lambda done, total: seen.append((done, total)))
    assert seen == [(i, 5) for i in range(6)]


def test_table3_summary_has_the_issue_schema_and_counts_hits():
    runs = cmp.function_runs(["F2"], runs=4, iterations=60, population=40, seed=0)
    results = cmp.run_all(runs)
    summary = cmp.summarize_functions(results, seconds=1.5)
    assert set(summary) == {"seconds", "functions"} and summary["seconds"] == 1.5
    assert set(summary["functions"]) == {"F2"}
    per_alg = summary["functions"]["F2"]
    assert set(per_alg) == {"ICA", "NICA", "PSO", "GA"}
    for name, row in per_alg.items():
        assert set(row) == {"mean", "median", "mean_fitness", "hits", "evaluations"}
        best = np.array([r.fun for r in results if cmp.DISPLAY[r.algorithm] == name])
        assert row["mean"] == pytest.approx(best.mean()) and row["median"] == pytest.approx(np.median(best))
        assert row["hits"] == int(np.sum(best <= -0.3355865 + 1e-3))
        assert 0 <= row["hits"] <= 4
    assert per_alg["PSO"]["evaluations"] == 40 * 61
    text = cmp.format_table3(summary, runs=4)
    assert "Average best-so-far" in text and "(-0.336)" in text and "true minimum -0.335587" in text


def test_equal_evaluation_budgets():
    runs = cmp.function_runs(["F1"], runs=2, iterations=None, evaluations=777, population=30)
    assert all(r.nfev == 777 for r in cmp.run_all(runs))


def test_options_are_split_per_algorithm():
    algs = ["ica", "nica", "pso", "ga"]
    out = cmp.split_options(algs, {"nica.alpha": 0.5, "xi": 0.1, "w_max": 0.4})
    assert out == {"ica": {"xi": 0.1}, "nica": {"alpha": 0.5, "xi": 0.1}, "pso": {"w_max": 0.4}, "ga": {}}
    with pytest.raises(NicaError, match="no algorithm"):
        cmp.split_options(algs, {"momentum": 1})
    with pytest.raises(NicaError, match="has no option"):
        cmp.split_options(algs, {"pso.beta": 1})
    with pytest.raises(NicaError, match="not among"):
        cmp.split_options(["ica"], {"pso.c1": 1})


def test_a_bad_option_value_is_refused_before_any_run():
    runs = cmp.function_runs(["F1"], ["ga"], runs=1, iterations=2, population=10, options={"crossover": 2.0})
    with pytest.raises(NicaError, match="crossover"):
        cmp.run_all(runs)


def test_convergence_plot_is_written(tmp_path):
    results = cmp.run_all(cmp.function_runs(["F4"], runs=2, iterations=5, population=10))
    curves = cmp.convergence_curves(results, "F4")
    assert set(curves) == {"ica", "nica", "pso", "ga"}
    gen, y, nfev = curves["pso"]
    assert gen.tolist() == list(range(6)) and np.all(np.diff(y) <= 0) and nfev[-1] == 60
    path = tmp_path / "c.png"
    cmp.plot_convergence(curves, str(path), title="F4", reference=-18.5547)
    assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert os.listdir(tmp_path) == ["c.png"]


# ----- the command line -------------------------------------------------------------------------------------
def test_benchmark_functions_command(tmp_path, capsys):
    out = tmp_path / "t3.json"
    code = main(["benchmark", "functions", "--runs", "2", "--iterations", "10", "--population", "20",
                 "--functions", "F1,F4", "--json", str(out), "--plots", str(tmp_path), "--workers", "2"])
    assert code == 0
    text = capsys.readouterr().out
    assert "Median best-so-far" in text and "F4 = x sin(4x)" in text and "note:" in text
    data = json.loads(out.read_text())
    assert set(data) == {"seconds", "functions"} and set(data["functions"]) == {"F1", "F4"}
    assert set(data["functions"]["F1"]["NICA"]) == {"mean", "median", "mean_fitness", "hits", "evaluations"}
    assert (tmp_path / "convergence_F1.png").exists() and (tmp_path / "convergence_F4.png").exists()


def test_benchmark_functions_options_reach_the_algorithms(tmp_path, capsys):
    args = ["benchmark", "functions", "--runs", "1", "--iterations", "3", "--population", "10", "--functions",
            "F2", "--no-plots", "--algorithms", "pso", "--json", "-"]
    main(args)
    base = json.loads(capsys.readouterr().out)
    main(args + ["--option", "pso.c1=0.0", "--option", "c2=0"])
    changed = json.loads(capsys.readouterr().out)
    assert base["functions"]["F2"]["PSO"] != changed["functions"]["F2"]["PSO"]


@pytest.mark.parametrize("argv, message", [
    (["--functions", "F9"], "unknown 'F9'"),
    (["--algorithms", "de"], "unknown 'de'"),
    (["--runs", "0"], "--runs"),
    (["--option", "nica.alpha=2"], "alpha"),
    (["--option", "nonsense"], "KEY=VALUE"),
    (["--plots", "/nonexistent/dir"], "not a directory"),
])
def test_benchmark_functions_bad_input_is_exit_2(argv, message, capsys):
    base = ["benchmark", "functions", "--runs", "1", "--iterations", "2"]
    code = main(base + ([] if "--plots" in argv else ["--no-plots"]) + argv)
    assert code == 2
    err = capsys.readouterr().err
    assert message in err and "Traceback" not in err and len(err.strip().splitlines()) == 1


def test_benchmark_planner_command(tmp_path, capsys):
    out = tmp_path / "p.json"
    png = tmp_path / "fig8.png"
    code = main(["benchmark", "planner", SPEC, "--runs", "2", "--evaluations", "300", "--population", "20",
                 "--json", str(out), "--plot", str(png)])
    assert code == 0
    text = capsys.readouterr().out
    assert "feasible" in text and "north_tehran" in text
    data = json.loads(out.read_text())
    rows = data["scenarios"]["north_tehran"]
    assert set(rows) == {"ICA", "NICA", "PSO", "GA"}
    for row in rows.values():
        assert row["runs"] == 2 and row["evaluations"] == 300 and 0 <= row["feasible"] <= 2
        if row["feasible"]:
            assert row["best"] <= row["median"] == pytest.approx(row["mean"])     # 2 runs: median = mean
        else:
            assert row["best"] is row["median"] is row["mean"] is None
    assert sorted(r["rank"] for r in rows.values()) == [1, 2, 3, 4]
    assert data["budgets"]["north_tehran"]["evaluations"] == 300
    assert png.read_bytes()[:4] == b"\x89PNG"


def test_the_planning_problem_returns_cost_and_violation_apart():
    """evaluate(U) -> (mission time, Violations.total): no sentinel cost; feasible rows have cv == 0."""
    res = cmp.execute(cmp.Run(algorithm="nica", seed=(0, 0), max_iterations=30, options={"population": 30},
                              factory=cmp.build_planning_problem, factory_args=(SPEC, ())))
    assert res.extra["feasible"] and res.maxcv == 0 and np.all(np.diff(res.history_maxcv) <= 0)
    problem = cmp.build_planning_problem(SPEC)
    U = np.vstack([res.x, np.random.default_rng(0).random((63, problem.lower.size))])
    f, cv = problem.evaluate(U)
    d = problem.details(U)
    assert np.array_equal(f, d.time_s) and np.array_equal(cv, d.violations.total)
    assert np.all(cv >= 0) and np.array_equal(cv == 0, d.violations.feasible)
    assert cv[0] == 0 and f[0] == res.fun and (cv[1:] > 0).any() and f.max() < 1e5    # times plain, no offset
