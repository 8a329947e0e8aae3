"""The clearance ArduCopter's terrain-frame legs lose to AC_WPNav's terrain-offset lag (flight/legs.py
``terrain_lag_m``), per shipped spec planned in the terrain frame for ArduPilot, and against a SITL flight.

Per spec: the largest lag bound on the mission, its proven minimum clearance over the conservative terrain
with the lag and without it (what the flight model proved before the lag was in the proof), the legs the
conversion lifted because of the lag, and what the proof's closed-form relaxation (flight/legs.py
``wright_omega_bound``) costs against the exact one (scipy.special.wrightomega): the largest excess of the lag
bound over any stretch and the smallest clearance with the exact relaxation. With ``--log BIN --track CSV``: an ArduCopter SITL dataflash log of
that mission's flight (``nica-mission rehearse``, its SITL folder's logs/) read for PSOT (terrain offset
target and shaped offset) and PSCD (position target and position, down): the vehicle's deficit against its
unshaped target at each record, placed on the planned legs by its position (POS), against the bound there.

    PYTHONPATH=$PWD python benchmarks/terrain_lag.py [--missions damavand ...] [--log 00000001.BIN --spec S]
"""

from __future__ import annotations

import argparse
import json
import os
import sys

import numpy as np

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, ROOT)
sys.path.insert(0, os.path.join(ROOT, "tests"))


def exact_relaxation(follower):
    """``follower`` with TerrainFollower.relaxed_m solved exactly (scipy.special.wrightomega for omega)."""
    from dataclasses import asdict, dataclass

    from scipy.special import wrightomega

    from nica_mission.flight import legs as lg

    @dataclass(frozen=True)
    class Exact(lg.TerrainFollower):
        def relaxed_m(self, lag_m, rate_mps, time_s, climb_mps, omega=None):
            return super().relaxed_m(lag_m, rate_mps, time_s, climb_mps, omega=wrightomega)

    return Exact(**asdict(follower))


def mission_figures(spec):
    from dataclasses import replace

    from nica_mission.flight import Limits, validate
    from nica_mission.flight import legs as lg
    from nica_mission.mission import build_mission
    from nica_mission.planner import plan

    result = plan(spec)
    mission = build_mission(result)
    report = validate(mission, result.terrain, Limits.from_spec(spec))
    legs, _ = report.flown.legs()
    with_lag = lg.evaluate(result.terrain, legs)
    without = lg.evaluate(result.terrain, replace(legs, follower=None))
    en_route = np.isfinite(without.clearance_m) & legs.follow
    exact = {}
    if legs.follower is not None:
        ex_legs = replace(legs, follower=exact_relaxation(legs.follower))
        bound, ex_bound = lg._lag_profile(result.terrain, legs)[3][0], lg._lag_profile(result.terrain, ex_legs)[3][0]
        ex = lg.evaluate(result.terrain, ex_legs)
        exact = {"lag_bound_over_exact_relaxation_max_m": float((bound - ex_bound).max(initial=0.0)),
                 "lag_bound_under_exact_relaxation_max_m": float((ex_bound - bound).max(initial=0.0)),
                 "min_terrain_leg_clearance_exact_relaxation_m": round(
                     float(ex.clearance_m[en_route].min(initial=np.inf)), 4),
                 "min_terrain_leg_clearance_m_4dp": round(float(with_lag.clearance_m[en_route].min(initial=np.inf)), 4)}
    return mission, result, report, legs, {
        "mission": spec.mission.name, "vehicle": spec.vehicle.type, "feasible": report.ok,
        "max_lag_m": round(float(with_lag.lag_m.max(initial=0.0)), 2),
        "min_clearance_m": round(report.min_clearance_m, 2),
        "min_terrain_leg_clearance_without_lag_m": round(float(without.clearance_m[en_route].min(initial=np.inf)), 2),
        "min_terrain_leg_clearance_m": round(float(with_lag.clearance_m[en_route].min(initial=np.inf)), 2),
        "lag_lifts": int(mission.metadata.get("lag_lifts", 0)), "waypoints": len(mission.metadata["waypoints"]),
        "clearance_limit_m": spec.constraints.clearance_m, **exact}


def log_deficits(path):
    """(lat, lon, deficit m, shaped-offset lag m) per PSCD record while the terrain offset is active."""
    from pymavlink import mavutil

    m = mavutil.mavlink_connection(path)
    rows = {"PSOT": [], "PSCD": [], "POS": []}
    while (msg := m.recv_match(type=list(rows), blocking=False)) is not None:
        t = msg.get_type()
        rows[t].append((msg.TimeUS, msg.TPOT, msg.POT) if t == "PSOT" else
                       (msg.TimeUS, msg.TPD, msg.PD) if t == "PSCD" else (msg.TimeUS, msg.Lat, msg.Lng))
    o, c, p = (np.array(rows[k]) for k in ("PSOT", "PSCD", "POS"))
    tpot, pot = (np.interp(c[:, 0], o[:, 0], o[:, i]) for i in (1, 2))
    # NED down: the unshaped target is TPD - POT + TPOT; the vehicle below it by PD - that
    deficit = c[:, 2] - (c[:, 1] - pot + tpot)
    on = np.abs(tpot) > 1e-3
    lat, lon = (np.interp(c[:, 0], p[:, 0], p[:, i]) for i in (1, 2))
    return lat[on], lon[on], deficit[on], (pot - tpot)[on]


def against_log(terrain, legs, log_path):
    """Each log record's deficit against the bound at the nearest point of the planned terrain legs."""
    from scipy.spatial import cKDTree

    from nica_mission.flight import legs as lg

    s = lg.sample(terrain, legs, step_cells=1.0 / terrain.cell_size_m)   # every metre
    f = legs.follow[s.leg]
    x, y = terrain.local_from_latlon(s.lat_deg[f], s.lon_deg[f])
    lat, lon, deficit, lag = log_deficits(log_path)
    qx, qy = terrain.local_from_latlon(lat, lon)
    dist, i = cKDTree(np.column_stack([x, y])).query(np.column_stack([qx, qy]))
    near = dist < 20.0   # on the planned track (not the takeoff, the landing or a turn's cut)
    bound = s.lag_m[f][i]
    excess = deficit - bound
    worst = int(np.argmax(np.where(near, excess, -np.inf)))
    return {"records": int(near.sum()), "max_deficit_m": round(float(deficit[near].max()), 2),
            "max_offset_lag_m": round(float(lag[near].max()), 2),
            "max_bound_m": round(float(bound[near].max()), 2),
            "max_deficit_over_bound_m": round(float(excess[worst]), 2),
            "records_over_bound_by_0.1_m": int(np.sum(near & (excess > 0.1))),
            "worst_at": [round(float(lat[worst]), 5), round(float(lon[worst]), 5)],
            "worst_deficit_m": round(float(deficit[worst]), 2), "worst_bound_m": round(float(bound[worst]), 2)}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--missions", nargs="+", help="spec names (default: every shipped spec)")
    ap.add_argument("--log", help="a SITL dataflash log of the flight of --missions' one spec")
    args = ap.parse_args()

    from conftest import shipped_specs
    from nica_mission.spec import load_spec

    rows = []
    for path in shipped_specs():
        spec = load_spec(path)
        if args.missions and spec.mission.name not in args.missions:
            continue
        spec = spec.replace("output", frame="terrain", autopilot="ardupilot")
        _, result, _, legs, row = mission_figures(spec)
        if args.log:
            row["log"] = against_log(result.terrain, legs, args.log)
        rows.append(row)
        print(json.dumps(row), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
