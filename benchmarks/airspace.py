"""What no-fly zones cost, and what seeding the first population from a grid path around them buys.

For the shipped no-fly spec (missions/north_tehran_nofly.toml) and two harder variants of it (its circle
grown to 8 km; a barrier across the route with one 6 km gap), seeds 0..N-1, the whole pipeline
(nica_mission.pipeline.plan_mission: optimise, convert with the airspace proof, validate under the spec's
limits) with the planner's grid-path seeds (PlanningProblem.seed_fraction 0.1, the default) and without them
(0: the optimizers' uniform random population only), against the same mission without any zone
(missions/north_tehran.toml). Prints, per case: missions emitted (feasible and passing validate) out of N,
the median flight time of the emitted missions (flight model) and the median planning seconds; "seeded" is
the share of the first population seeded from the grid path.

    python benchmarks/airspace.py [--seeds 10] [--algorithm nica]
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import statistics
import sys
import time

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, REPO)

from nica_mission.airspace import Airspace, Zone  # noqa: E402
from nica_mission.pipeline import plan_mission  # noqa: E402
from nica_mission.planner import PlanningProblem, load_terrain_for  # noqa: E402
from nica_mission.spec import load_spec  # noqa: E402


def cases():
    nofly = load_spec(os.path.join(REPO, "missions", "north_tehran_nofly.toml"))
    plain = load_spec(os.path.join(REPO, "missions", "north_tehran.toml"))
    a = nofly.airspace
    big = dataclasses.replace(a, exclusions=(dataclasses.replace(a.exclusions[0], radius_m=8000.0),
                                             *a.exclusions[1:]))
    barrier = Airspace((Zone("barrier north-east", ((35.85, 51.20), (35.86, 51.195), (36.30, 51.62), (36.29, 51.63))),
                        Zone("barrier south-west", ((35.60, 50.96), (35.61, 50.955), (35.81, 51.145), (35.80, 51.15)))),
                       (), 300.0)
    return [("no zones (north_tehran.toml)", plain, (0.0,)),
            ("north_tehran_nofly.toml", nofly, (0.1, 0.0)),
            ("circle grown to 8 km", dataclasses.replace(nofly, airspace=big), (0.1, 0.0)),
            ("barrier with a 6 km gap", dataclasses.replace(plain, airspace=barrier), (0.1, 0.0))]


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=10)
    ap.add_argument("--algorithm", default="nica")
    args = ap.parse_args()
    terrain = None
    print(f"{'case':32s} {'seeded':>6s} {'emitted':>8s} {'median flight time s':>21s} {'median plan s':>14s}")
    for name, spec, fractions in cases():
        spec = spec.replace("planner", algorithm=args.algorithm)
        terrain = terrain or load_terrain_for(spec)
        for frac in fractions:
            PlanningProblem.seed_fraction = frac
            times, secs, ok = [], [], 0
            for seed in range(args.seeds):
                t0 = time.perf_counter()
                out = plan_mission(spec.replace("planner", seed=seed), terrain)
                secs.append(time.perf_counter() - t0)
                if out.feasible:
                    ok += 1
                    times.append(out.summary["flight_time_s"])
            med = f"{statistics.median(times):,.0f}" if times else "-"
            label = "-" if spec.airspace.empty else f"{frac:g}"
            print(f"{name:32s} {label:>6s} {ok:>5d}/{args.seeds:<2d} {med:>21s} {statistics.median(secs):>14.2f}",
                  flush=True)
    PlanningProblem.seed_fraction = 0.1
    return 0


if __name__ == "__main__":
    sys.exit(main())
