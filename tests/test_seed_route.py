"""The planner's seed route (PlanningProblem.initial_points): the fastest path over the real terrain, fitted by
the Bezier curve, put into the first population of every optimizer."""

import os

import numpy as np
import pytest

from nica_mission import trajectory as tr
from nica_mission.planner import PlanningProblem, load_terrain_for
from nica_mission.spec import load_spec

MISSIONS = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "missions")


def _problem(name):
    spec = load_spec(os.path.join(MISSIONS, f"{name}.toml"))
    return PlanningProblem(spec, load_terrain_for(spec))


def test_a_tenth_of_the_population_is_seeded_where_the_fitted_route_is_feasible_or_zones_need_a_way_round():
    for name in ("white_mountains", "damavand", "north_tehran_nofly"):
        p = _problem(name)
        seeds = p.initial_points(100, np.random.default_rng(0))
        assert seeds is not None and seeds.shape == (10, p.lower.size), name
        assert np.all((seeds >= 0) & (seeds <= 1)), name
        if p.airspace is None:
            assert p.details(seeds[:1]).violations.total[0] == 0.0, name


def test_an_infeasible_fitted_route_is_not_seeded_without_zones():
    # damavand_band: a Bezier curve raised over the valleys until it clears S_d is hundreds of metres above
    # the band's 100 m top; seeded, it cost the GA and PSO feasible runs (20 -> 18 and 16 of 20,
    # README "Where NICA stands"). The fixed wing's fitted route turns too sharply off its climb-out.
    for name in ("damavand_band", "n44w072"):
        p = _problem(name)
        path = p._grid_path()
        assert path is not None, name
        assert p.details(p._fit_control_points(path)[None]).violations.total[0] > 0, name
        assert p.initial_points(100, np.random.default_rng(0)) is None, name


def test_the_seed_takes_white_mountains_line_over_the_high_ground():
    # The two route families there (optimizers/nica.py, "What was measured"): the detour south of the high
    # ground with its free control points' mean y about 0.43 of the box, the line over it about 0.52 and
    # ~15 s faster. A uniform first population finds the line in a fraction of the runs; the seed is on it.
    p = _problem("white_mountains")
    seeds = p.initial_points(100, np.random.default_rng(0))
    mean_y = seeds.reshape(len(seeds), -1, 3)[:, :, 1].mean(axis=1)
    assert np.all(mean_y > 0.48), mean_y
    d = p.details(seeds[:1])
    assert d.violations.total[0] == 0.0           # and it clears the terrain as fitted


@pytest.mark.parametrize("name", ["white_mountains", "damavand", "north_tehran"])
def test_the_grid_path_is_no_slower_than_the_straight_chain_of_nodes(name):
    # Its edges cost the objective's segment time at every node's conservative terrain + S_d, so no chain of
    # neighbouring nodes from its first node to its last is faster; the straight one (the nodes nearest the
    # line between them, where every one is free) is such a chain.
    p = _problem(name)
    X, Y, Z, free = p._seed_grid()
    path = p._grid_path()
    step = X[0, 1] - X[0, 0]
    v = p.spec.vehicle

    def node(xy):
        return int(round((xy[1] - Y[0, 0]) / step)), int(round((xy[0] - X[0, 0]) / step))

    def time_s(cells):
        pts = np.array([[X[c], Y[c], Z[c]] for c in cells])[None]
        return float(tr.segment_times_s(pts, v.cruise_speed_mps, v.climb_rate_mps, v.descent_rate_mps).sum())

    cells = [node(xy) for xy in path[1:-1]]
    assert all(free[c] for c in cells)
    assert all(max(abs(a[0] - b[0]), abs(a[1] - b[1])) == 1 for a, b in zip(cells, cells[1:]))   # 8-connected
    (r0, c0), (r1, c1) = cells[0], cells[-1]
    n = max(abs(r1 - r0), abs(c1 - c0))
    line = [(int(round(r0 + (r1 - r0) * i / n)), int(round(c0 + (c1 - c0) * i / n))) for i in range(n + 1)]
    assert all(free[c] for c in line)
    # and strictly faster over these mountains (measured 1.0, 5.3 and 2.1 %): the climbs cost what they cost
    assert time_s(cells) < 0.995 * time_s(line)
    assert np.all(Z[free] <= p.ceiling_amsl_m)


def test_the_seed_goes_round_the_no_fly_zones():
    p = _problem("north_tehran_nofly")
    path = p._grid_path()
    assert not p.airspace.blocked_xy(path[1:-1, 0], path[1:-1, 1], 0.0).any()


def test_plans_with_via_points_are_not_seeded():
    p = _problem("white_mountains_inspection")
    assert p.pieces > 1 and p.initial_points(100, np.random.default_rng(0)) is None
