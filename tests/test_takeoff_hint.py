"""An infeasible plan short of S_d next to its launch or landing names the takeoff altitude that lifts it clear.

The launch below is one of benchmarks/planner_routes.py's random pairs on the White Mountains DTM: the terrain
rises 52 m in the first 86 m, faster than a Bezier curve can climb away from its fixed end point, and every
optimizer ends short there by the same 11.5 m at any budget. The remedy a pilot has is a higher takeoff.
"""

import numpy as np
import pytest

from nica_mission.infeasible import binding_constraints
from nica_mission.planner import PlanningProblem, load_terrain_for
from nica_mission.spec import load_spec

from conftest import REPO

LAUNCH, LANDING = (44.29922645880957, -71.27977361660966), (44.258310375256, -71.43109424828849)


@pytest.fixture(scope="module")
def steep_launch():
    spec = load_spec(f"{REPO}/missions/white_mountains_inspection.toml")
    spec = spec.replace("mission", launch=list(LAUNCH), landing=list(LANDING), via=[])
    return spec, load_terrain_for(spec)


def test_the_takeoff_named_lifts_exactly_that_curve_clear(steep_launch):
    spec, terrain = steep_launch
    problem = PlanningProblem(spec, terrain)
    rng = np.random.default_rng(0)
    named = 0
    for _ in range(12):
        u = rng.uniform(size=problem.lower.size)
        u[2::3] = 1.0               # the free control points at the ceiling: as high as the curve can be
        short = [b for b in binding_constraints(problem, u) if b.constraint == "clearance"]
        assert short
        hint = short[0].takeoff_agl_m
        if hint is None:
            # only where some sample short of S_d hangs mostly on the inner control points
            s = problem.details(u[None], per_sample=True).samples
            assert problem.end_weights()[s.clearance_deficit_m[0] > 0].min() < 0.5
            continue
        named += 1
        assert hint > spec.constraints.takeoff_agl_m
        assert "constraints.takeoff_agl_m" in short[0].describe()
        # the same decision vector decodes to the same inner points with the higher takeoff (the box and the
        # altitude range do not depend on it): clear at the takeoff named, short one metre below it
        clear = PlanningProblem(spec.replace("constraints", takeoff_agl_m=hint), terrain)
        below = PlanningProblem(spec.replace("constraints", takeoff_agl_m=hint - 1), terrain)
        assert clear.details(u[None]).violations.clearance_m[0] == 0.0
        assert below.details(u[None]).violations.clearance_m[0] > 0.0
    assert named >= 6


def test_end_weights_are_the_end_points_share_of_every_sample(steep_launch):
    spec, terrain = steep_launch
    with_via = load_spec(f"{REPO}/missions/white_mountains_inspection.toml").replace(
        "mission", launch=list(LAUNCH), landing=list(LANDING))
    for s in (spec, with_via):   # one piece; four pieces, where only the first and the last hang on the ends
        problem = PlanningProblem(s, terrain)
        u = np.random.default_rng(1).uniform(size=problem.lower.size)
        up = PlanningProblem(s.replace("constraints", takeoff_agl_m=130.0), terrain)
        rise = (up.details(u[None], per_sample=True).samples.points[0, :, 2]
                - problem.details(u[None], per_sample=True).samples.points[0, :, 2])
        np.testing.assert_allclose(rise, 10.0 * problem.end_weights(), atol=1e-9)


def test_a_curve_above_the_band_next_to_its_landing_is_told_the_lower_takeoff_that_mends_it(planned):
    """The dual: the shipped band plan with its takeoff raised pokes above max_agl_m next to the landing, where
    Damavand's flank falls away; the takeoff named brings that curve back into the band, one metre more does
    not, and the clearance holds."""
    result = planned(f"{REPO}/missions/damavand_band.toml")
    spec, terrain, u = result.spec, result.terrain, result.optimize.x
    takeoff = spec.constraints.takeoff_agl_m
    for up in (20.0, 30.0):
        raised = PlanningProblem(spec.replace("constraints", takeoff_agl_m=takeoff + up), terrain)
        band = [b for b in binding_constraints(raised, u) if b.constraint == "max_agl"]
        assert band and band[0].end == "landing" and band[0].takeoff_agl_m is not None
        named = band[0].takeoff_agl_m
        assert named < takeoff + up and "brings this curve into the band" in band[0].describe()
        at = PlanningProblem(spec.replace("constraints", takeoff_agl_m=named), terrain).details(u[None]).violations
        assert at.max_agl_m[0] == 0.0 and at.clearance_m[0] == 0.0
        over = PlanningProblem(spec.replace("constraints", takeoff_agl_m=named + 1), terrain)
        assert over.details(u[None]).violations.max_agl_m[0] > 0.0
