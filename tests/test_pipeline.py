"""pipeline.plan_mission: the outcome of plan as a library call (a mission that passed the gate, or why not)."""

import pickle

from conftest import DEFAULT_SPEC
from nica_mission.pipeline import plan_mission
from nica_mission.spec import load_spec


def test_a_planned_mission_passed_the_gate():
    spec = load_spec(DEFAULT_SPEC).replace("planner", population=30, iterations=30)
    out = plan_mission(spec)
    assert out.feasible and out.refused is None and out.mission is not None
    s = out.summary
    assert s["validated"] is True and s["feasible"] is True and "output" not in s
    speeds = sum(it.command == 178 for it in out.mission.items)         # DO_CHANGE_SPEED: the plan's speeds
    # home, the speed items, the waypoints (the first is the takeoff's) and the landing
    assert speeds == 3 and s["waypoints"] + 2 + speeds == s["items"] == len(out.mission.items)
    assert out.plan is not None and out.compact().plan is None and out.compact() == out
    assert len(pickle.dumps(out.compact())) < 0.2 * len(pickle.dumps(out))


def test_an_infeasible_plan_is_refused_with_its_violations():
    spec = load_spec(DEFAULT_SPEC).replace("planner", population=4, iterations=0)
    out = plan_mission(spec)
    assert not out.feasible and out.mission is None
    assert out.refused.startswith("no feasible trajectory found: the best curve breaks")
    assert out.summary["feasible"] is False and out.summary["output"] is None
    assert out.summary["violations"]["clearance_m"] > 0
