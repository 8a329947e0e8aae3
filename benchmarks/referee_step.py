"""The independent referee's terrain-offset simulation (tests/independent.py ``TerrainOffset``, 0.05 s steps) at
other steps: ArduCopter's own loop rate (SCHED_LOOP_RATE 400: 0.0025 s) and coarser ones, and against a SITL
flight.

Per shipped spec planned in the terrain frame for ArduPilot (``--seeds``): at each step the referee's verdict
(its problems), its smallest clearance over the conservative terrain, the largest simulated lag and overshoot
(the vehicle above its target over falling terrain), the largest difference of each from the 0.05 s step's at
the referee's samples, and the seconds the check took. With
``--log BIN``: an ArduCopter SITL dataflash log of a terrain-frame flight (rehearse's SITL folder, logs/), its
mission rebuilt from the log's CMD records, simulated at each step and compared record by record along the
track (POS, within 20 m of the planned legs, away from the landing point's stop and descent) with the
offset's lag the vehicle logged (PSOT: POT - TPOT).

    PYTHONPATH=$PWD python benchmarks/referee_step.py [--steps 0.0025 0.05 0.1 0.2] [--seeds 0 1]
        [--missions damavand ...] [--log 00000001.BIN --dtm dtm/damavand_south_srtm1.tif]
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
import time

import numpy as np

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, ROOT)
sys.path.insert(0, os.path.join(ROOT, "tests"))

import independent as ind  # noqa: E402


def simulated(plan_path, raster, dt_s):
    """(lat, lon, lag m, overshoot m) of the referee's offset at ``dt_s`` along every terrain-frame leg, at the
    points it simulates (every 2 m), from its own pass over the mission (tests/offset_referee.py)."""
    from offset_referee import referee_offset

    return referee_offset(plan_path, raster, dt_s)


def with_step(dt_s, fn, *args, **kwargs):
    """``fn`` with the referee's TerrainOffset stepping at ``dt_s``."""
    init = ind.TerrainOffset.__init__
    ind.TerrainOffset.__init__ = lambda self, dt=dt_s: init(self, dt)
    try:
        return fn(*args, **kwargs)
    finally:
        ind.TerrainOffset.__init__ = init


def min_clearance_m(plan_path, raster):
    pts, home, firmware, fixed_wing = ind.nav_points(plan_path)
    return min(float((amsl - top).min()) for _, kind, la, _, amsl, top, _ in
               ind.flown_samples(pts, home, firmware, raster, speeds=ind.nav_speeds(plan_path))
               if la is not None and kind != "ground")


def spec_rows(args):
    from conftest import shipped_specs
    from nica_mission.formats import write_mission
    from nica_mission.mission import build_mission
    from nica_mission.planner import plan
    from nica_mission.spec import load_spec

    for path in shipped_specs():
        spec = load_spec(path)
        if spec.vehicle.type != "multirotor" or (args.missions and spec.mission.name not in args.missions):
            continue
        raster, c = ind.Raster(spec.mission.dtm), spec.constraints
        for seed in args.seeds:
            s = spec.replace("output", frame="terrain", autopilot="ardupilot").replace("planner", seed=seed)
            with tempfile.TemporaryDirectory() as tmp:
                plan_path = os.path.join(tmp, "m.plan")
                write_mission(plan_path, build_mission(plan(s)))
                row, ref = {"mission": spec.mission.name, "seed": seed}, None
                for dt in sorted(args.steps, key=lambda d: d != 0.05):   # the referee's own step first
                    t0 = time.process_time()
                    problems = with_step(dt, ind.check_plan, plan_path, spec.mission.dtm,
                                         clearance_m=c.clearance_m, max_turn_deg=c.max_turn_deg,
                                         ceiling_amsl_m=c.ceiling_amsl_m, max_agl_m=c.max_agl_m)
                    cpu = time.process_time() - t0
                    lag, over = simulated(plan_path, raster, dt)[2:]
                    ref, ref_over = (lag, over) if ref is None else (ref, ref_over)
                    row[f"dt {dt:g} s"] = {"problems": len(problems), "check_cpu_s": round(cpu, 2),
                                           "min_clearance_m": round(with_step(dt, min_clearance_m, plan_path, raster), 3),
                                           "max_lag_m": round(float(lag.max()), 3),
                                           "max_abs_lag_diff_from_0.05_s_m": round(float(np.abs(lag - ref).max()), 3),
                                           "max_overshoot_m": round(float(over.max()), 3),
                                           "max_abs_overshoot_diff_from_0.05_s_m":
                                               round(float(np.abs(over - ref_over).max()), 3)}
            yield row


def logged_mission(log_path):
    """The mission a dataflash log flew, rebuilt from its CMD records (the last upload's items)."""
    from pymavlink import mavutil

    from nica_mission.mission import Mission, MissionItem

    m = mavutil.mavlink_connection(log_path)
    cmds = {}
    while (c := m.recv_match(type=["CMD"], blocking=False)) is not None:
        cmds[c.CNum] = c
    items = tuple(MissionItem(k, c.Frame, c.CId, param1=c.Prm1, param2=c.Prm2, param3=c.Prm3, param4=c.Prm4,
                              x=round(c.Lat * 1e7), y=round(c.Lng * 1e7), z=float(c.Alt))
                  for k, c in sorted(cmds.items()))
    return Mission(items, home=(items[0].lat_deg, items[0].lon_deg, items[0].z))


def log_rows(args):
    from pymavlink import mavutil
    from scipy.spatial import cKDTree

    from nica_mission.formats import write_mission
    from nica_mission.terrain import open_terrain

    m = mavutil.mavlink_connection(args.log)
    rows = {"PSOT": [], "POS": []}
    while (msg := m.recv_match(type=list(rows), blocking=False)) is not None:
        t = msg.get_type()
        rows[t].append((msg.TimeUS, msg.TPOT, msg.POT) if t == "PSOT" else (msg.TimeUS, msg.Lat, msg.Lng))
    mission = logged_mission(args.log)
    items = mission.items
    o, p = np.array(rows["PSOT"]), np.array(rows["POS"])
    lat, lon = (np.interp(o[:, 0], p[:, 0], p[:, i]) for i in (1, 2))
    logged = o[:, 2] - o[:, 1]   # POT - TPOT: the shaped offset below the terrain
    terrain, raster = open_terrain(args.dtm), ind.Raster(args.dtm)
    qx, qy = terrain.local_from_latlon(lat, lon)
    land = items[-1]
    lx, ly = terrain.local_from_latlon(np.array([land.lat_deg]), np.array([land.lon_deg]))
    with tempfile.TemporaryDirectory() as tmp:
        plan_path = os.path.join(tmp, "logged.plan")
        write_mission(plan_path, mission)
        for dt in args.steps:
            la, lo, lag, _ = simulated(plan_path, raster, dt)
            sx, sy = terrain.local_from_latlon(la, lo)
            dist, i = cKDTree(np.column_stack([sx, sy])).query(np.column_stack([qx, qy]))
            on = (np.abs(o[:, 1]) > 1e-3) & (dist < 20.0) & (np.hypot(qx - lx[0], qy - ly[0]) > 60.0)
            d = lag[i] - logged
            big = on & (logged > 4.0)
            yield {"log": os.path.basename(args.log), "dt_s": dt, "records": int(on.sum()),
                   "logged_max_lag_m": round(float(logged[on].max()), 3), "simulated_max_lag_m": round(float(lag.max()), 3),
                   "simulated_minus_logged_m": {"min": round(float(d[on].min()), 3), "p1": round(float(np.percentile(d[on], 1)), 3),
                                                "median": round(float(np.median(d[on])), 3),
                                                "p99": round(float(np.percentile(d[on], 99)), 3), "max": round(float(d[on].max()), 3)},
                   "where_logged_over_4_m": {"min": round(float(d[big].min()), 3), "median": round(float(np.median(d[big])), 3)}}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=float, nargs="+", default=[0.0025, 0.05, 0.1, 0.2])
    ap.add_argument("--seeds", type=int, nargs="+", default=[0, 1])
    ap.add_argument("--missions", nargs="+", help="spec names (default: every shipped multirotor spec)")
    ap.add_argument("--log", help="an ArduCopter SITL dataflash log of a terrain-frame flight")
    ap.add_argument("--dtm", help="the DTM the logged mission was flown over (with --log)")
    args = ap.parse_args()
    if args.log and not args.dtm:
        ap.error("--log needs --dtm")
    for row in (log_rows(args) if args.log else spec_rows(args)):
        print(json.dumps(row), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
