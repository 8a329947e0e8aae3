"""One mission from spec to a mission that passed its gate: what ``plan`` does, as a library call.

:func:`plan_mission` optimises the trajectory (:func:`nica_mission.planner.plan`), converts it into MISSION_ITEM_INT
items (:func:`nica_mission.mission.build_mission`) and runs the same :func:`nica_mission.flight.validate` a user
runs on any plan, under the spec's :class:`~nica_mission.flight.Limits`; the summary's figures come from that
one report (:func:`nica_mission.mission.summarize`). A mission is handed back only when it passed; otherwise
:attr:`PlannedMission.refused` says which step refused it, and the summary holds the figures that step left
(the best violations, the conversion error, the validate findings).

The summary is the dict ``plan`` prints (and ``plan --json`` writes), in the same key order; the CLI adds
``output`` (and ``plot``) once it has written the file. Nothing here writes or prints.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from .errors import MissionError


@dataclass(frozen=True)
class PlannedMission:
    """The outcome of :func:`plan_mission`.

    ``mission`` is set exactly when the mission passed every check (``feasible``); ``refused`` then is None,
    else it is a one-line reason. ``plan`` is the planner's full result (the terrain, the optimizer's
    histories) for callers that draw it; :meth:`compact` drops it before a result crosses a process boundary.
    """

    summary: dict
    mission: object | None
    refused: str | None
    plan: object | None = field(default=None, compare=False, repr=False)

    @property
    def feasible(self) -> bool:
        return self.refused is None

    def compact(self) -> "PlannedMission":
        """The same outcome without the planner's result (terrain arrays, population): cheap to pickle."""
        return PlannedMission(self.summary, self.mission, self.refused)


def plan_mission(spec, terrain=None, *, callback=None) -> PlannedMission:
    """Plan, convert and gate one mission. ``terrain`` defaults to the spec DTM's window the mission needs
    (:func:`nica_mission.planner.load_terrain_for`); ``callback(iteration, best_cost)`` follows the optimizer.

    Bad input (spec values the DTM refutes, a DTM that does not cover the mission) raises
    :class:`~nica_mission.errors.NicaError`; a mission that cannot be made safe is a refusal, not an error.
    """
    from .mission import build_mission, summarize
    from .planner import plan
    from .flight import Limits, validate

    result = plan(spec, terrain, callback=callback)
    summary = {"mission": spec.mission.name, "algorithm": spec.planner.algorithm, "seed": spec.planner.seed,
               "evaluations": int(result.optimize.nfev), "iterations": int(result.optimize.nit),
               "optimizer_seconds": round(float(result.optimize.seconds), 4)}
    seconds = round(result.seconds, 3)
    if not result.feasible:
        from .infeasible import binding_constraints

        binding = binding_constraints(result.problem, result.optimize.x)
        summary.update(feasible=False, output=None, violations=result.violations,
                       binding=[b.describe() for b in binding], seconds=seconds)
        where = (f": the best curve breaks the {binding[0].constraint} most {binding[0].dist_m / 1000:.1f} km "
                 f"along the path" if binding else "")
        if binding and binding[0].takeoff_agl_m is not None:
            where += (f", next to the {binding[0].end}: constraints.takeoff_agl_m {binding[0].takeoff_agl_m:g} m "
                      "mends it")
        return PlannedMission(summary, None, f"no feasible trajectory found{where}", result)
    try:
        mission = build_mission(result)
    except MissionError as exc:
        summary.update(feasible=False, output=None, violations={"conversion": str(exc)}, seconds=seconds)
        return PlannedMission(summary, None, f"mission conversion failed: {exc}", result)
    # The same gate users run on any plan: what the planner writes must pass it (e.g. the flown gradients of
    # a terrain-following fixed wing, which depend on the terrain and not only on the plan).
    report = validate(mission, result.terrain, Limits.from_spec(spec))
    summary.update(summarize(mission, spec, report))
    summary["curve_time_s"] = round(result.time_s, 1)   # the optimizer's model of the curve, before conversion
    if spec.constraints.max_agl_m is not None or spec.planner.agl_weight_s_per_m > 0:
        from .mission import mean_agl_m

        summary["mean_agl_m"] = round(mean_agl_m(report, result.terrain), 1)
    summary["seconds"] = seconds
    summary["validated"] = report.ok
    if not report.ok:
        summary["feasible"] = False
        summary["output"] = None
        summary["violations"] = {f"validate {i + 1}": v.describe()
                                 for i, v in enumerate(report.violations)}
        return PlannedMission(summary, None, f"the mission fails validate ({len(report.violations)} violations)",
                              result)
    return PlannedMission(summary, mission, None, result)
