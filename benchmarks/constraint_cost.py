"""What the altitude band, the endurance and the via points cost: mission time with and without each, and how
many seeds plan a mission that passes the gate.

Each row plans one spec variant for seeds 0..N-1 through the library call ``plan`` uses
(:func:`nica_mission.pipeline.plan_mission`: optimise, convert, validate under the spec's limits) and prints
the feasible count, the median flight time of the feasible missions (flight model) and their median mean
height above the DTM along the flown path. The variants are the shipped specs with one constraint removed or
changed (``spec.replace``), so each pair differs in that constraint only.

    python benchmarks/constraint_cost.py [--seeds 10] [--workers 2] [--json out.json]
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import sys
import time

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, REPO)

from nica_mission.parallel import map_ordered  # noqa: E402
from nica_mission.spec import load_spec  # noqa: E402

BAND = os.path.join(REPO, "missions", "damavand_band.toml")
VIA = os.path.join(REPO, "missions", "white_mountains_inspection.toml")


def _variants():
    """(label, spec path, {section: changes}) rows; pairs differ in one constraint."""
    no_band = {"constraints": {"max_agl_m": None}, "planner": {"agl_weight_s_per_m": 0.0}}
    return [
        ("damavand_band as shipped (band 30-120 m, agl weight 1 s/m, endurance 900 - 180 s)", BAND, {}),
        ("  without the agl weight", BAND, {"planner": {"agl_weight_s_per_m": 0.0}}),
        ("  without the band (clearance 30 m only) and the weight", BAND, no_band),
        ("  without the endurance", BAND, {"constraints": {"max_flight_time_s": None, "reserve_s": 0.0}}),
        ("  endurance 600 s - 60 s reserve (binding: 540 s)", BAND,
         {"constraints": {"max_flight_time_s": 600.0, "reserve_s": 60.0}}),
        ("white_mountains_inspection as shipped (3 via points, 30 s hold)", VIA, {}),
        ("  without the hold", VIA, {"mission": {"via": [[44.2690, -71.3530], [44.2590, -71.3187],
                                                         [44.2706, -71.3033]]}}),
        ("  without the via points", VIA, {"mission": {"via": []}}),
    ]


def _spec(path, changes, seed):
    spec = load_spec(path)
    for section, kv in changes.items():
        spec = spec.replace(section, **kv)
    return spec.replace("planner", seed=seed)


def _one(task):
    from nica_mission.flight import Limits, validate
    from nica_mission.mission import mean_agl_m
    from nica_mission.pipeline import plan_mission

    path, changes, seed = task
    t0 = time.perf_counter()
    spec = _spec(path, changes, seed)
    out = plan_mission(spec)
    s = out.summary
    mean = s.get("mean_agl_m")
    if mean is None and out.feasible:   # the summary gives it only with a band or a weight
        terrain = out.plan.terrain
        mean = round(mean_agl_m(validate(out.mission, terrain, Limits.from_spec(spec)), terrain), 1)
    return {"seed": seed, "feasible": out.feasible, "flight_time_s": s.get("flight_time_s"),
            "curve_time_s": s.get("curve_time_s"), "mean_agl_m": mean, "refused": out.refused,
            "seconds": round(time.perf_counter() - t0, 2)}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=10)
    ap.add_argument("--workers", type=int, default=1)
    ap.add_argument("--json", help="write every run to this file")
    args = ap.parse_args()
    rows = _variants()
    tasks = [(path, changes, seed) for _, path, changes in rows for seed in range(args.seeds)]
    results = map_ordered(_one, tasks, workers=args.workers)
    out = []
    print(f"{'variant':<84} {'feasible':>8} {'median time s':>13} {'median mean AGL m':>17}")
    for r, (label, path, changes) in enumerate(rows):
        runs = results[r * args.seeds:(r + 1) * args.seeds]
        ok = [x for x in runs if x["feasible"]]
        med_t = statistics.median(x["flight_time_s"] for x in ok) if ok else float("nan")
        med_a = statistics.median(x["mean_agl_m"] for x in ok) if ok else float("nan")
        print(f"{label:<84} {len(ok):>4}/{len(runs):<3} {med_t:>13.1f} {med_a:>17.1f}")
        for x in runs:
            if not x["feasible"]:
                print(f"{'':<6}seed {x['seed']}: {x['refused']}")
        out.append({"variant": label, "runs": runs})
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(out, fh, indent=1)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
