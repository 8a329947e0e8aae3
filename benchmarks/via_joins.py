"""How the curve should meet a via point: the shipped tangent-matched join against free pieces.

* ``matched`` (the planner's): every piece after the first takes its first control point as the mirror of the
  previous piece's last through the via point, so the tangent direction is continuous there;
* ``free``: every piece has ``control_points`` free points of its own; the curve still passes exactly through
  each via point, and only the turn constraint (which sees the kink at the join like any other turn) keeps the
  join within theta_s.

Both optimise the same objective under the same constraints and budget (population x iterations of the spec);
for each, seeds 0..N-1: feasible curves, median curve time of the feasible ones, the turn at the via points.

    PYTHONPATH=$PWD python benchmarks/via_joins.py [--seeds 10] [--spec missions/white_mountains_inspection.toml]
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys

import numpy as np

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, REPO)

from nica_mission import trajectory as tr  # noqa: E402
from nica_mission.planner import PlanningProblem, load_terrain_for  # noqa: E402
from nica_mission.spec import load_spec  # noqa: E402


class FreeJoins(PlanningProblem):
    """The same problem with k free control points on every piece (no mirrored point)."""

    def __init__(self, spec, terrain):
        super().__init__(spec, terrain)
        self._n_inner = self.k * self.pieces
        self.lower = np.zeros(3 * self._n_inner + int(self._via_free.sum()))
        self.upper = np.ones(self.lower.size)

    def control_points(self, U):
        inner, via = self.decode(U)
        n = inner.shape[0]
        stops = [np.broadcast_to(self.launch_local, (n, 1, 3))] + [via[:, j:j + 1] for j in range(self.pieces - 1)]
        parts = []
        for j in range(self.pieces):
            parts += [stops[j], inner[:, j * self.k:(j + 1) * self.k]]
        return np.concatenate(parts + [np.broadcast_to(self.landing_local, (n, 1, 3))], axis=1)


def join_turns_deg(problem, u) -> list[float]:
    """The turn of the optimizer's samples at each via point."""
    pts = problem._sample(problem.control_points(u[None, :]))[0]
    turns = tr.turn_angles_deg(pts)
    return [float(turns[j - 1]) for j in problem._joins]


def main() -> int:
    from nica_mission.optimizers import minimize

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=10)
    ap.add_argument("--spec", default=os.path.join(REPO, "missions", "white_mountains_inspection.toml"))
    args = ap.parse_args()
    spec = load_spec(args.spec)
    terrain = load_terrain_for(spec)
    p = spec.planner
    print(f"{args.spec}: {len(spec.mission.via)} via points, population {p.population} x {p.iterations} iterations")
    print(f"{'join':<8} {'dims':>4} {'feasible':>8} {'median curve time s':>20} {'max turn at via points deg':>27}")
    for name, cls in (("matched", PlanningProblem), ("free", FreeJoins)):
        problem = cls(spec, terrain)
        times, turns, ok = [], [], 0
        for seed in range(args.seeds):
            res = minimize(problem, p.algorithm, rng=seed, max_iterations=p.iterations,
                           max_evaluations=p.max_evaluations, population=p.population, **p.options)
            d = problem.details(res.x[None, :])
            turns.append(max(join_turns_deg(problem, res.x)))
            if d.violations.feasible[0]:
                ok += 1
                times.append(float(d.time_s[0]))
        med = statistics.median(times) if times else float("nan")
        print(f"{name:<8} {problem.lower.size:>4} {ok:>4}/{args.seeds:<3} {med:>20.1f} {max(turns):>27.2f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
