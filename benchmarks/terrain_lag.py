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

Over falling terrain the same offset leaves the vehicle above its target: per spec also the largest overshoot
bound, the highest proven height above the lowest terrain and altitude AMSL with it and without it (at the
target, what the proof took before) against the band's top and the ceiling, and the referee's simulated
terrain offset (tests/independent.py TerrainOffset) against both bounds; with ``--log BIN --dtm DTM`` the
mission the log flew (its CMD records) is judged instead of today's plan, the vehicle above its unshaped
target against the overshoot bound too.

    PYTHONPATH=$PWD python benchmarks/terrain_lag.py [--missions damavand ...] [--log 00000001.BIN [--dtm D]]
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
        # both sides: the lag and the overshoot bounds of every stretch
        bound, ex_bound = (np.concatenate(lg._lag_profile(result.terrain, x)[3]) for x in (legs, ex_legs))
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
        "clearance_limit_m": spec.constraints.clearance_m, **exact, **upper_figures(spec, report, with_lag, without)}


def upper_figures(spec, report, with_over, target):
    """The checks from above: the largest overshoot bound (the vehicle above its terrain-frame target over
    falling terrain), and the highest proven height above the lowest terrain and altitude AMSL of the legs
    with it and at the target (without it: what the proof took before), against the band's top and the
    ceiling; and validate's own figures (every leg and loiter, with it)."""
    c = spec.constraints
    ok = np.isfinite(target.clearance_m)
    top = lambda a: round(float(np.max(a[ok], initial=-np.inf)), 2)   # noqa: E731
    out = {"max_overshoot_m": round(float(with_over.overshoot_m.max(initial=0.0)), 2),
           "max_amsl_legs_m": top(with_over.max_alt_m), "max_amsl_legs_without_overshoot_m": top(target.max_alt_m),
           "ceiling_amsl_m": c.ceiling_amsl_m, "validate_max_amsl_m": round(report.max_amsl_m, 2)}
    if c.max_agl_m is not None:
        out.update(max_agl_legs_m=top(with_over.max_agl_m), max_agl_legs_without_overshoot_m=top(target.max_agl_m),
                   band_top_m=c.max_agl_m, validate_max_agl_m=round(report.max_agl_m, 2))
    return out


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
    """Each log record's deficit against the bound at the nearest point of the planned terrain legs, and the
    vehicle above its unshaped target (the deficit's other side) against the overshoot bound there."""
    from scipy.spatial import cKDTree

    from nica_mission.flight import legs as lg

    s = lg.sample(terrain, legs, step_cells=1.0 / terrain.cell_size_m)   # every metre
    f = legs.follow[s.leg]
    x, y = terrain.local_from_latlon(s.lat_deg[f], s.lon_deg[f])
    lat, lon, deficit, lag = log_deficits(log_path)
    qx, qy = terrain.local_from_latlon(lat, lon)
    dist, i = cKDTree(np.column_stack([x, y])).query(np.column_stack([qx, qy]))
    near = dist < 20.0   # on the planned track (not the takeoff, the landing or a turn's cut)
    bound, over_bound = s.lag_m[f][i], s.overshoot_m[f][i]
    excess = deficit - bound
    worst = int(np.argmax(np.where(near, excess, -np.inf)))
    above = -deficit
    over_excess = above - over_bound
    top = int(np.argmax(np.where(near, over_excess, -np.inf)))
    return {"records": int(near.sum()), "max_deficit_m": round(float(deficit[near].max()), 2),
            "max_offset_lag_m": round(float(lag[near].max()), 2),
            "max_bound_m": round(float(bound[near].max()), 2),
            "max_deficit_over_bound_m": round(float(excess[worst]), 2),
            "records_over_bound_by_0.1_m": int(np.sum(near & (excess > 0.1))),
            "worst_at": [round(float(lat[worst]), 5), round(float(lon[worst]), 5)],
            "worst_deficit_m": round(float(deficit[worst]), 2), "worst_bound_m": round(float(bound[worst]), 2),
            "max_above_target_m": round(float(above[near].max()), 2),
            "max_offset_overshoot_m": round(float(-lag[near].min()), 2),
            "max_overshoot_bound_m": round(float(over_bound[near].max()), 2),
            "max_above_over_overshoot_bound_m": round(float(over_excess[top]), 2),
            "records_above_overshoot_bound_by_0.1_m": int(np.sum(near & (over_excess > 0.1))),
            "above_worst_at": [round(float(lat[top]), 5), round(float(lon[top]), 5)],
            "above_worst_m": round(float(above[top]), 2), "above_worst_bound_m": round(float(over_bound[top]), 2)}


def logged_figures(log_path, dtm_path):
    """The mission a SITL log flew (rebuilt from its CMD records: the plan of another day may differ from
    today's), its flown legs' bounds against the log (:func:`against_log`) and the referee's simulation."""
    from offset_referee import against_referee
    from referee_step import logged_mission

    from nica_mission.flight.model import fly
    from nica_mission.terrain import open_terrain

    terrain = open_terrain(dtm_path)
    mission = logged_mission(log_path)
    legs, _ = fly(mission, terrain, vehicle_type="multirotor").legs()
    return {"log": log_path, **against_log(terrain, legs, log_path),
            **against_referee(terrain, legs, mission, dtm_path)}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--missions", nargs="+", help="spec names (default: every shipped spec)")
    ap.add_argument("--log", help="a SITL dataflash log of the flight of --missions' one spec")
    ap.add_argument("--dtm", help="with --log: judge the mission the log flew (its CMD records) over this DTM, "
                                  "not today's plan of --missions")
    args = ap.parse_args()
    if args.dtm:
        if not args.log:
            ap.error("--dtm needs --log")
        print(json.dumps(logged_figures(args.log, args.dtm)), flush=True)
        return 0

    from conftest import shipped_specs
    from nica_mission.spec import load_spec

    rows = []
    for path in shipped_specs():
        spec = load_spec(path)
        if args.missions and spec.mission.name not in args.missions:
            continue
        spec = spec.replace("output", frame="terrain", autopilot="ardupilot")
        mission, result, _, legs, row = mission_figures(spec)
        if legs.follower is not None:
            from offset_referee import against_referee

            row.update(against_referee(result.terrain, legs, mission, spec.mission.dtm))
        if args.log:
            row["log"] = against_log(result.terrain, legs, args.log)
        rows.append(row)
        print(json.dumps(row), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
