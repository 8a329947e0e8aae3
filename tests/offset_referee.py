"""The product's bounds of ArduCopter's terrain offset (flight/legs.py ``terrain_offset_bounds_m``: the lag
under the target, the overshoot above it) against the independent referee's simulation of it
(tests/independent.py ``TerrainOffset``), at the referee's samples of a mission's terrain-frame legs. Used by
tests/test_terrain_overshoot.py and benchmarks/terrain_lag.py; the referee itself imports nothing of the
product."""

from __future__ import annotations

import os
import tempfile

import numpy as np

import independent as ind

#: how far the referee's 0.05 s step may read the offset above ArduCopter's own 0.0025 s loop
#: (benchmarks/referee_step.py on the shipped multirotor specs, seed 0: the lag within 0.25 m, the overshoot
#: within 0.25 m but at a crest, where it peaks within a step or two, 0.68 m)
STEP_TOLERANCE_M = 0.37


def referee_offset(plan_path, raster, dt_s=0.05):
    """(lat, lon, lag m, overshoot m) of the referee's offset along every terrain-frame leg of a .plan, at the
    points it simulates (every 2 m), from its own pass over the mission (flown_samples resets and carries it)."""
    pts, home, firmware, fixed_wing = ind.nav_points(plan_path)
    got, leg_lag, errors = [], ind._leg_lag, ind.TerrainOffset.errors
    init = ind.TerrainOffset.__init__

    def keep_leg(offset, grid, lat0, lon0, lat1, lon1, *rest):
        got.append([lat0, lon0, lat1, lon1])
        return leg_lag(offset, grid, lat0, lon0, lat1, lon1, *rest)

    def keep_errors(self, dist_m, *rest):
        lag, over = errors(self, dist_m, *rest)
        lat0, lon0, lat1, lon1 = got[-1]
        t = np.asarray(dist_m) / max(float(dist_m[-1]), 1e-9)
        got[-1] = (lat0 + (lat1 - lat0) * t, lon0 + (lon1 - lon0) * t, lag, over)
        return lag, over

    ind._leg_lag, ind.TerrainOffset.errors = keep_leg, keep_errors
    ind.TerrainOffset.__init__ = lambda self, dt=dt_s: init(self, dt)
    try:
        list(ind.flown_samples(pts, home, firmware, raster, fixed_wing=fixed_wing, speeds=ind.nav_speeds(plan_path)))
    finally:
        ind._leg_lag, ind.TerrainOffset.errors, ind.TerrainOffset.__init__ = leg_lag, errors, init
    if not got:
        return tuple(np.zeros(0) for _ in range(4))
    return tuple(np.concatenate(c) for c in zip(*got))


def _bound_near(terrain, legs, lat, lon, radius_m=3.0):
    """The product's (lag, overshoot) bounds at the flown terrain-frame samples (every metre) within
    ``radius_m`` of each (lat, lon), the largest of each (a point at a waypoint takes both legs' bounds), and
    the distance to the nearest sample."""
    from scipy.spatial import cKDTree

    from nica_mission.flight import legs as lg

    s = lg.sample(terrain, legs, step_cells=1.0 / terrain.cell_size_m)   # every metre
    f = legs.follow[s.leg]
    x, y = terrain.local_from_latlon(s.lat_deg[f], s.lon_deg[f])
    qx, qy = terrain.local_from_latlon(lat, lon)
    tree = cKDTree(np.column_stack([x, y]))
    dist, _ = tree.query(np.column_stack([qx, qy]))
    near = tree.query_ball_point(np.column_stack([qx, qy]), r=radius_m)
    lag, over = s.lag_m[f], s.overshoot_m[f]
    pick = [(float(lag[j].max()), float(over[j].max())) if j else (np.nan, np.nan) for j in near]
    return np.array([p[0] for p in pick]), np.array([p[1] for p in pick]), dist


def against_referee(terrain, legs, mission, dtm_path):
    """The referee's simulated terrain offset (tests/independent.py TerrainOffset, 0.05 s steps: its lag and
    its overshoot at every 2 m of each terrain-frame leg) against the product's bounds there: the largest
    simulated lag and overshoot, and the most each exceeds its bound (negative: the bound is above it)."""
    from nica_mission.formats import write_mission

    with tempfile.TemporaryDirectory() as tmp:
        plan_path = os.path.join(tmp, "m.plan")
        write_mission(plan_path, mission)
        lat, lon, lag, over = referee_offset(plan_path, ind.Raster(dtm_path))
    lag_bound, over_bound, dist = _bound_near(terrain, legs, lat, lon)
    on = dist < 3.0
    if not on.any():
        return {}
    excess_over, excess_lag = (over - over_bound)[on], (lag - lag_bound)[on]
    worst = int(np.argmax(excess_over))
    return {"referee_samples": int(on.sum()), "referee_max_lag_m": round(float(lag[on].max()), 2),
            "referee_max_overshoot_m": round(float(over[on].max()), 2),
            "referee_lag_over_bound_max_m": round(float(excess_lag.max()), 2),
            "referee_overshoot_over_bound_max_m": round(float(excess_over[worst]), 2),
            "referee_overshoot_over_bound_worst_at": [round(float(lat[on][worst]), 5), round(float(lon[on][worst]), 5)],
            "referee_overshoot_there_m": round(float(over[on][worst]), 2),
            "overshoot_bound_there_m": round(float(over_bound[on][worst]), 2)}
