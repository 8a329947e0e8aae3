"""Figures: what ``show`` and ``plan --plot`` draw (the data behind them, from the flight model), their layout
(no overlapping panels or labels, nothing clipped), and that they are written atomically."""

from __future__ import annotations

import os
import subprocess
import sys

import numpy as np
import pytest

from conftest import DEFAULT_SPEC, REPO
from nica_mission.cli import main

PNG = b"\x89PNG\r\n\x1a\n"
WHITE_SPEC = os.path.join(REPO, "missions", "white_mountains.toml")


@pytest.fixture(scope="module")
def plan_file(tmp_path_factory, default_mission):
    from nica_mission.formats import write_mission

    path = tmp_path_factory.mktemp("show") / "north_tehran.plan"
    write_mission(path, default_mission)
    return path


@pytest.fixture(scope="module")
def default_report(default_mission):
    from nica_mission.flight import Limits, validate
    from nica_mission.planner import load_terrain_for
    from nica_mission.spec import load_spec

    spec = load_spec(DEFAULT_SPEC)
    terrain = load_terrain_for(spec)
    return terrain, validate(default_mission, terrain, Limits.from_spec(spec))


@pytest.fixture(scope="module")
def ridge_case():
    """The README's violation: the White Mountains plan with the waypoint over the highest terrain 250 m lower."""
    sys.path.insert(0, os.path.join(REPO, "benchmarks"))
    try:
        from shipped_figures import lowered_white_mountains
    finally:
        sys.path.pop(0)
    from nica_mission.flight import Limits, validate
    from nica_mission.planner import load_terrain_for
    from nica_mission.spec import load_spec

    spec = load_spec(WHITE_SPEC)
    mission = lowered_white_mountains()
    terrain = load_terrain_for(spec)
    return mission, terrain, validate(mission, terrain, Limits.from_spec(spec))


# ----- the data behind the figures -------------------------------------------------------------------------------
def test_data_is_the_flight_models(default_mission, default_report):
    from nica_mission.plots import figure_data

    terrain, report = default_report
    data = figure_data(default_mission, terrain, report)
    prof = data["profile"]
    flown_seqs = sorted({p.seq for path in report.paths for p in path})
    assert [i["seq"] for i in data["items"]] == flown_seqs          # every positioned item, by seq
    assert data["highest"]["alt_amsl_m"] == report.max_amsl_m       # the flown maximum, not the ceiling
    assert data["highest"]["alt_amsl_m"] < report.limits.ceiling_amsl_m
    assert np.nanmax(prof["alt_m"]) <= report.max_amsl_m + 1e-6     # samples never exceed the exact maximum
    assert np.nanmin(prof["clearance_m"]) >= report.min_clearance_m - 1e-6
    assert not data["state"].any() and not data["violations"]       # a mission that passes: nothing red
    # the takeoff climb starts on the ground at home, the landing descent ends on the ground at the touchdown
    (climb,), (descent,) = data["climbs"], data["descents"]
    assert climb["dist_m"] == 0.0 and climb["from_m"] == report.flown.takeoffs[0].alt_amsl_m
    assert climb["to_m"] == report.paths[0][0].alt_amsl_m
    assert descent["to_m"] == report.touchdowns[0].alt_amsl_m
    assert descent["dist_m"] == pytest.approx(prof["dist_m"][-1])


def test_violations_drawn_as_validate_reports_them(ridge_case):
    from nica_mission.plots import figure_data

    mission, terrain, report = ridge_case
    assert len(report.violations) == 2 and all(v.kind == "clearance" for v in report.violations)
    data = figure_data(mission, terrain, report)
    groups = data["violations"]                                     # one marker per place, every number once
    assert sorted(n for g in groups for n in g["label"].split(",")) == ["V1", "V2"]
    for k, v in enumerate(report.violations):
        group = next(g for g in groups if f"V{k + 1}" in g["label"].split(","))
        depth = -(report.limits.clearance_m + v.margin)
        assert depth > 0 and f"{depth:.1f} m into the conservative terrain" in v.describe()
        if group["label"] == f"V{k + 1}":
            assert group["short"] == f"{depth:.0f} m into the terrain"    # the figure's number is stdout's
    # the stretch into the terrain is drawn red (state 2) exactly where the flown path is below it
    prof = data["profile"]
    red = data["state"] == 2
    assert red.any() and np.all(prof["clearance_m"][red] < 0) and np.all(prof["clearance_m"][~red] >= 0)
    for group in groups:
        assert prof["dist_m"][red].min() <= group["dist_m"] <= prof["dist_m"][red].max()
    assert any(line.startswith("V1 ") and report.violations[0].describe() in line for line in data["findings"])


def test_findings_list_all_or_say_how_many_more(ridge_case):
    from dataclasses import replace

    from nica_mission.plots import findings

    mission, _, report = ridge_case
    many = replace(report, violations=report.violations * 7)        # 14 violations
    lines = findings(mission, many, max_listed=5)
    assert sum(line.startswith("V") for line in lines) == 5
    assert "and 9 more" in lines
    assert sum(line.startswith("V") for line in findings(mission, many, max_listed=20)) == 14


def test_labels_spread_apart_and_thinned():
    from nica_mission.plots import spread, thin_labels

    x = np.array([0.5, 0.5, 0.51, 0.9, 0.1])
    y = spread(x, 0.1, 0.0, 1.0)
    assert np.all(np.diff(np.sort(y)) >= 0.1 - 1e-12) and y.min() >= 0 and y.max() <= 1
    assert list(np.argsort(y, kind="stable")) == list(np.argsort(x, kind="stable"))   # order kept
    pts = np.column_stack([np.linspace(0, 1, 50), np.zeros(50)])
    keep = thin_labels(pts, 0.1, keep=(0, 49))
    assert 0 in keep and 49 in keep
    assert all(np.hypot(*(pts[a] - pts[b])) >= 0.1 for a in keep for b in keep if a < b)


# ----- layout: rendered, then measured --------------------------------------------------------------------------
def _render(fig):
    fig.canvas.draw()
    return fig.canvas.get_renderer()


def _overlap(a, b, pad=0.0) -> bool:
    return a.x0 < b.x1 - pad and b.x0 < a.x1 - pad and a.y0 < b.y1 - pad and b.y0 < a.y1 - pad


def _shown_ticklabels(ax):
    """Tick labels matplotlib draws: those of ticks inside the view limits (on a log axis, a tick position
    is compared in the axis' own scale)."""
    out = []
    if not ax.axison:   # a text panel: no axis drawn
        return out
    for axis, k, lim in ((ax.xaxis, 0, ax.get_xlim()), (ax.yaxis, 1, ax.get_ylim())):
        lo, hi = min(lim), max(lim)
        span = (hi - lo) * 1e-9
        out += [t for t in axis.get_ticklabels() if lo - span <= t.get_position()[k] <= hi + span]
    return out


def _check_layout(fig):
    """No two panels overlap, no tick label, axis label, title or annotation reaches outside the figure, and
    no violation label overlaps another."""
    import matplotlib.pyplot as plt
    from matplotlib.text import Text

    r = _render(fig)
    page = fig.bbox
    axes = [ax for ax in fig.axes if ax.get_visible()]
    assert not any(ax.name == "3d" for ax in axes)
    boxes = [ax.get_window_extent(r) for ax in axes]
    for i in range(len(boxes)):
        for j in range(i + 1, len(boxes)):
            assert not _overlap(boxes[i], boxes[j], pad=1.0), (axes[i].get_title(), axes[j].get_title())
    texts = [t for ax in axes for t in (*_shown_ticklabels(ax), ax.xaxis.label, ax.yaxis.label, ax.title,
                                        *ax.texts)] + [fig._suptitle]
    for t in texts:
        if t is None or not t.get_visible() or not t.get_text():
            continue
        b = t.get_window_extent(r)
        assert page.x0 - 1 <= b.x0 and b.x1 <= page.x1 + 1 and page.y0 - 1 <= b.y0 and b.y1 <= page.y1 + 1, \
            f"clipped: {t.get_text()!r}"
    for ax in axes:
        leg = ax.get_legend()
        if leg is not None:
            b = leg.get_window_extent(r)
            assert page.x0 - 1 <= b.x0 and b.x1 <= page.x1 + 1 and page.y0 - 1 <= b.y0, "legend clipped"
        # the label boxes (Text's extent: an Annotation's own also spans its leader line)
        labels = [Text.get_window_extent(t, r) for t in ax.texts if t.get_text().startswith(("V", "B"))
                  and t.get_color() != "black"]
        for i in range(len(labels)):
            for j in range(i + 1, len(labels)):
                assert not _overlap(labels[i], labels[j]), "violation labels overlap"
    plt.close(fig)
    return axes


def test_plan_figure_layout(default_mission, default_report):
    from nica_mission.plots import mission_figure

    terrain, report = default_report
    fig = mission_figure(default_mission, terrain, report, history=([5200, 5100, 5000, 4000], [6000] * 4,
                                                                [30.0, 2.0, 0.0, 0.0]),
                         algorithm="ica", planned_time_s=4000.0)
    titles = [ax.get_title() for ax in fig.axes]
    assert fig._suptitle.get_text().startswith(f"north_tehran: {len(default_mission.items)} items (seq 0 home")
    assert any(t.startswith("convergence (ica): best curve 4,000 s") for t in titles)
    conv = next(ax for ax in fig.axes if ax.get_title().startswith("convergence"))
    legend = [t.get_text() for t in conv.get_legend().get_texts()]
    assert f"mission as converted: {report.flight_time_s:,.0f} s (flight model)" in legend
    assert any(t.startswith("no feasible curve yet (iterations 0-1)") for t in legend)
    axes = _check_layout(fig)
    kinds = {ax.get_title(loc="left") or ax.get_title() for ax in axes}
    assert "findings" in kinds and any(k.startswith("map") for k in kinds)
    assert any(k.startswith("altitude profile") for k in kinds)


def test_show_figure_layout_has_no_blank_half(ridge_case):
    from nica_mission.plots import mission_figure

    mission, terrain, report = ridge_case
    fig = mission_figure(mission, terrain, report)
    r = _render(fig)
    axes = [ax for ax in fig.axes if ax.get_visible() and ax.get_label() != "<colorbar>"]
    top = [ax for ax in axes if ax.get_window_extent(r).y0 > fig.bbox.y1 * 0.5]
    # the top row (map, findings) spans the page: its panels start near the left and end near the right edge
    x0 = min(ax.get_window_extent(r).x0 for ax in top)
    x1 = max(ax.get_window_extent(r).x1 for ax in top)
    assert x0 < 0.15 * fig.bbox.width and x1 > 0.75 * fig.bbox.width
    prof = next(ax for ax in axes if ax.get_title().startswith("altitude profile"))
    legend = [t.get_text() for t in prof.get_legend().get_texts()]
    assert "in the terrain" in legend and f"ceiling {report.limits.ceiling_amsl_m:,.0f} m AMSL (limit)" in legend
    labels = [t.get_text() for t in prof.texts]
    depth = -(report.limits.clearance_m + report.violations[0].margin)
    assert any(t.startswith("V1") and f"seq {report.violations[0].seq}: {depth:.0f} m into the terrain" in t
               for t in labels), labels
    assert f"highest flown {report.max_amsl_m:,.0f} m" in labels
    _check_layout(fig)


# ----- the commands -------------------------------------------------------------------------------------------
def test_show_writes_a_png(plan_file, tmp_path, capsys):
    out = tmp_path / "fig.png"
    assert main(["show", str(plan_file), "--spec", DEFAULT_SPEC, "-o", str(out)]) == 0
    data = out.read_bytes()
    assert data.startswith(PNG) and len(data) > 50_000
    assert "figure written" in capsys.readouterr().out


def test_show_marks_violations_and_exits_1(plan_file, tmp_path, capsys):
    out = tmp_path / "bad.svg"
    assert main(["show", str(plan_file), "--spec", DEFAULT_SPEC, "--clearance", "700", "-o", str(out)]) == 1
    svg = out.read_text()
    text = capsys.readouterr().out
    assert "<svg" in svg and "V1" in svg   # violation labels are drawn
    lines = [line.strip() for line in text.splitlines()[1:]]
    assert lines and all(line.startswith("seq ") for line in lines)   # every violation, as validate prints it


def test_show_has_no_3d_flag(plan_file, tmp_path):
    with pytest.raises(SystemExit) as exc:
        main(["show", str(plan_file), "--spec", DEFAULT_SPEC, "--no-3d", "-o", str(tmp_path / "f.png")])
    assert exc.value.code == 2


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


def test_infeasible_plan_plot_draws_the_best_curve(tmp_path, capsys, random_start):
    out_plan, out_png = tmp_path / "m.plan", tmp_path / "m.png"
    code = main(["plan", WHITE_SPEC, "--iterations", "2", "--population", "10", "-o", str(out_plan),
                 "--plot", str(out_png)])
    assert code == 1 and not out_plan.exists()
    assert out_png.read_bytes().startswith(PNG)                       # the picture is there when it is needed
    out, err = capsys.readouterr()
    assert f"figure: {out_png}" in out and "km along the path" in out
    assert "no feasible trajectory found: the best curve breaks the clearance" in err


def test_curve_figure_layout_and_labels(random_start):
    from nica_mission.infeasible import binding_constraints
    from nica_mission.planner import plan
    from nica_mission.plots import curve_figure
    from nica_mission.spec import load_spec

    spec = load_spec(WHITE_SPEC).replace("planner", iterations=2, population=10)
    result = plan(spec)
    assert not result.feasible
    binding = binding_constraints(result.problem, result.optimize.x)
    fig = curve_figure(result, binding, algorithm="ica")
    texts = [t.get_text() for ax in fig.axes for t in ax.texts]
    assert any(binding[0].describe() in t.replace("\n", " ") or t.startswith("B1 ") for t in texts)
    prof = next(ax for ax in fig.axes if ax.get_title().startswith("altitude profile of the best curve"))
    assert f"B1 {binding[0].short()}" in [t.get_text() for t in prof.texts]
    _check_layout(fig)


def test_cli_start_up_does_not_import_matplotlib():
    code = ("import sys; from nica_mission.cli import build_parser; build_parser(); "
            "print(any(m.startswith('matplotlib') for m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert out.stdout.strip() == "False", out.stderr


def test_lowest_terrain_leaves_the_launch_marker_visible(default_report):
    """gist_earth starts at black: the map's colour scale starts below the lowest cell, so the lowest terrain
    (where launch sites usually are) is mid-blue under the dark-edged, white-rimmed launch marker."""
    from nica_mission.plots import _all_latlon, _mpl, terrain_map

    terrain, report = default_report
    _, plt = _mpl()
    fig, ax = plt.subplots()
    terrain_map(ax, terrain, *_all_latlon(report))
    rgb = np.asarray(ax.images[0].get_array())[..., :3]
    luminance = rgb @ np.array([0.2126, 0.7152, 0.0722])
    plt.close(fig)
    assert luminance.min() > 0.15


def test_fixed_wing_profile_draws_the_climb_out_and_the_glide_as_flown(default_mission, default_report):
    """A fixed wing climbs out and glides in (flight/model.py): the profile draws them as flown legs from and to
    the ground (no vertical segment), colours them by the terrain they must stay out of, not by S_d, and says so."""
    from nica_mission.flight import Limits, validate
    from nica_mission.plots import figure_data, mission_figure

    terrain, report = default_report
    fw = validate(default_mission, terrain, Limits(**{**report.limits.to_dict(), "vehicle_type": "fixed_wing",
                                                      "check_gradients": False}))
    assert fw.vehicle_type == "fixed_wing"
    first, last = fw.paths[0][0], fw.paths[-1][-1]
    assert first.role == "ground" and last.role == "touchdown" and first.alt_agl_m == 0 == last.alt_agl_m
    data = figure_data(default_mission, terrain, fw)
    (climb,) = data["climbs"]
    assert climb["from_m"] == climb["to_m"] == first.alt_amsl_m          # nothing vertical to draw
    prof = data["profile"]
    low = prof["clearance_m"] < fw.limits.clearance_m
    assert low[0] and low[-1]                                             # near the ground at both ends ...
    assert data["state"][0] == 0 and data["state"][-1] == 0               # ... and not drawn as a shortfall
    fig = mission_figure(default_mission, terrain, fw)
    ax = next(ax for ax in fig.axes if ax.get_title().startswith("altitude profile"))
    assert any(t.get_text().startswith("fixed wing: climb-out towards the first waypoint and glide slope")
               for t in ax.texts)
    assert not any("vertical, as modelled" in (line.get_label() or "") for line in ax.lines)
    _check_layout(fig)


def test_many_violations_keep_their_labels_apart(default_mission, default_report):
    """Seven violations along the profile (a 700 m clearance the mission was not planned for): the labels
    fall back to their numbers, on two lanes if need be, and none overlaps another."""
    from dataclasses import replace

    from nica_mission.flight import validate
    from nica_mission.plots import label_lanes, mission_figure

    terrain, report = default_report
    strict = validate(default_mission, terrain, replace(report.limits, clearance_m=700.0))
    assert len(strict.violations) >= 5
    fig = mission_figure(default_mission, terrain, strict)
    prof = next(ax for ax in fig.axes if ax.get_title().startswith("altitude profile"))
    assert sum(t.get_text().startswith("V") for t in prof.texts) == len({(v.lat_deg, v.lon_deg)
                                                                          for v in strict.violations})
    _check_layout(fig)
    texts, lanes, pos = label_lanes([["a long label " * 5] * 6, ["V1"] * 6], np.linspace(0, 1, 6), 600.0)
    assert texts == ["V1"] * 6 and np.all(np.diff(pos[lanes == 0]) > 0)
