"""Benchmark ``nica-mission follow`` against the naive method on the shipped test routes.

Naive method: one waypoint per DTM cell along the route (the route sampled every cell), each at the bilinear
terrain height + S_d, flown in the AMSL frame: what a tool that "samples the terrain along the route" emits.
Both are measured the same way: waypoints, mean excess altitude over S_d above the conservative terrain
(quad maxima, sampled every 1/32 cell along the legs), the conservative minimum clearance of the flown legs
(:func:`nica_mission.flight.legs.evaluate`, the check ``validate`` runs) and how many legs fall below S_d,
the steepest climb gradient, and the seconds taken (route reading + planning + proof; DTM loading apart); for
follow also the mission's items, its legs' median and shortest length and its flight time (``validate``'s), and
with ``--referee`` in the terrain frame the offset referee's largest simulated lag and how far it is above the
lag bound the proof used (tests/offset_referee.py; negative or 0: the bound holds).

Run from the repository root::

    python benchmarks/follow_routes.py                 # AMSL frame, tolerance 10 m
    python benchmarks/follow_routes.py --frame terrain
    python benchmarks/follow_routes.py --frame terrain --referee
    python benchmarks/follow_routes.py --tolerance 2 10 30 --json
    python benchmarks/follow_routes.py --frame terrain --fly mt_washington tochal_ridge --speed 12

``--fly ROUTE...`` flies follow's mission of each named route (``--speed``, tolerance the first given) on
ArduCopter 4.7 SITL instead (tests/sitl.py boots it at the mission's home, one flight at a time, speed-up 20;
``nica_mission.rehearse`` flies it and measures the track against the DTM): one JSON line each with the
items, the legs' median and shortest length, the planned and flown time, the smallest clearance over the
conservative terrain flown, the track samples and segments below S_d, the median ground speed, and the
modelled against the flown time of its legs by length (under 20 m, 20-60 m, 60 m and more).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
REPO = os.path.dirname(HERE)
sys.path.insert(0, REPO)
sys.path.insert(0, os.path.join(REPO, "tests"))   # (offset_referee, for --referee)

ROUTES = [  # name, route file, DTM, clearance S_d (m)
    ("mt_washington", "mt_washington.kml", "white_mountains_nh_srtm3.tif", 100.0),
    ("damavand_flank", "damavand_flank.geojson", "damavand_south_srtm1.tif", 60.0),
    ("tochal_ridge", "tochal_ridge.kml", "north_tehran_globe30s.tif", 300.0),
    ("franconia_washington", "franconia_to_washington.geojson", "n44w072_srtm3.tif", 100.0),
]
SPEED, CLIMB, DESCENT = 15.0, 5.0, 3.0


def naive(route, terrain, clearance_m, *, conservative=False):
    """One waypoint per cell along the route at bilinear terrain + S_d (AMSL); its figures.

    ``conservative``: at the cell's quad maximum + S_d instead (a per-cell tool that knows about quads).
    """
    from nica_mission.follow import _e7, _latlon_from_pixel, leg_figures

    lat, lon = _e7(route.lat_deg), _e7(route.lon_deg)
    u, v = (np.asarray(a, float) for a in terrain.pixel_from_latlon(lat, lon))
    pu, pv = [u[:1]], [v[:1]]
    for k in range(len(u) - 1):
        n = max(1, int(np.ceil(max(abs(u[k + 1] - u[k]), abs(v[k + 1] - v[k])))))
        t = np.arange(1, n + 1) / n
        pu.append(u[k] + (u[k + 1] - u[k]) * t)
        pv.append(v[k] + (v[k + 1] - v[k]) * t)
    plat, plon = _latlon_from_pixel(terrain, np.concatenate(pu), np.concatenate(pv))
    plat, plon = _e7(plat), _e7(plon)
    ground = terrain.height_at_latlon(plat, plon)
    top = terrain.quad_max_at_pixel(*terrain.pixel_from_latlon(plat, plon)) if conservative else ground
    amsl = top + clearance_m
    return leg_figures(terrain, plat, plon, amsl, amsl - ground, "amsl", clearance_m)


def run(frame: str, tolerances, repeat: int = 3, referee: bool = False):
    from nica_mission.follow import follow_route
    from nica_mission.formats.route import read_route
    from nica_mission.terrain import open_terrain

    rows = []
    for name, route_file, dtm, clearance in ROUTES:
        route_path = os.path.join(REPO, "tests", "data", "routes", route_file)
        route = read_route(route_path)
        terrain = open_terrain(os.path.join(REPO, "dtm", dtm),
                               center_latlon=(float(route.lat_deg[0]), float(route.lon_deg[0])))
        t0 = time.perf_counter()
        base = naive(route, terrain, clearance)
        naive_s = time.perf_counter() - t0
        cons = naive(route, terrain, clearance, conservative=True)
        free = _follow(follow_route, read_route(route_path), terrain, clearance_m=clearance, frame=frame,
                       speed_mps=SPEED, climb_rate_mps=1e3 * SPEED, descent_rate_mps=1e3 * SPEED,
                       tolerance_m=tolerances[0])
        row = {"route": name, "dtm": dtm, "clearance_m": clearance, "cell_m": round(terrain.cell_size_m, 1),
               "length_km": round(base["length_m"] / 1000, 2), "route_points": len(route),
               "naive": {**_pick(base), "seconds": round(naive_s, 3)}, "naive_conservative": _pick(cons),
               "ours_no_gradient_limit": ({"fails": free} if isinstance(free, str) else
                                          {**_pick(free.figures), "tolerance_m": tolerances[0],
                                           "seconds": round(free.seconds, 3)}), "ours": {}}
        for tol in tolerances:
            best = None
            for _ in range(repeat):
                t0 = time.perf_counter()
                res = _follow(follow_route, read_route(route_path), terrain, clearance_m=clearance, frame=frame,
                              speed_mps=SPEED, climb_rate_mps=CLIMB, descent_rate_mps=DESCENT, tolerance_m=tol)
                dt = time.perf_counter() - t0
                best = dt if best is None else min(best, dt)
            if isinstance(res, str):
                row["ours"][tol] = {"fails": res}
                continue
            row["ours"][tol] = {**_pick(res.figures), "floor_mean_excess_m": res.figures["floor_mean_excess_m"],
                                "seconds": round(best, 3)}
            if referee and frame == "terrain":
                row["ours"][tol].update(_referee(res, terrain, os.path.join(REPO, "dtm", dtm), clearance))
        rows.append(row)
    return rows


def fly(frame: str, names, tolerance: float):
    """Each named route's follow mission flown on ArduCopter SITL (module doc); yields one dict per route."""
    import sitl

    from nica_mission.flight import Limits, validate
    from nica_mission.flight import legs as lg
    from nica_mission.follow import follow_route
    from nica_mission.formats.route import read_route
    from nica_mission.rehearse import rehearse
    from nica_mission.terrain import open_terrain

    if sitl.arducopter_binary() is None:
        raise SystemExit(sitl.MISSING)
    for name, route_file, dtm, clearance in ROUTES:
        if name not in names:
            continue
        route = read_route(os.path.join(REPO, "tests", "data", "routes", route_file))
        terrain = open_terrain(os.path.join(REPO, "dtm", dtm),
                               center_latlon=(float(route.lat_deg[0]), float(route.lon_deg[0])))
        res = follow_route(route, terrain, clearance_m=clearance, frame=frame, speed_mps=SPEED, climb_rate_mps=CLIMB,
                           descent_rate_mps=DESCENT, tolerance_m=tolerance)
        report = validate(res.mission, terrain, Limits(clearance_m=clearance, speed_mps=SPEED, climb_rate_mps=CLIMB,
                                                        descent_rate_mps=DESCENT))
        legs, pairs = report.flown.legs()
        rates = np.array([(b.speed_mps, b.climb_rate_mps, b.descent_rate_mps) for _, b in pairs], float)
        modelled = lg.flight_times_s(terrain, legs, *rates.T, follower=report.flown.follower)
        length = lg.horizontal_lengths_m(terrain, legs)
        vehicle = sitl.start_arducopter(res.mission.home, speedup=20)
        try:
            flight = rehearse(vehicle.url, res.mission, terrain, clearance_m=clearance)
        finally:
            vehicle.stop()
        track, t_s = flight.track, flight.track.time_boot_ms / 1000.0
        bins = {}
        for (_, b), m_s, h in zip(pairs, modelled, length):
            at = np.flatnonzero(track.seq == b.seq)
            if h > 1.0 and at.size:   # (a leg along the route, not the vertical takeoff or landing)
                key = "under 20 m" if h < 20 else "20-60 m" if h < 60 else "60 m and more"
                n, m_sum, f_sum = bins.get(key, (0, 0.0, 0.0))
                bins[key] = (n + 1, m_sum + float(m_s), f_sum + float(t_s[at[-1]] - t_s[at[0]]))
        f = flight.figures
        yield {"route": name, "frame": frame, "speed_mps": SPEED, "items": len(res.mission.items),
               "median_leg_m": res.figures["median_leg_m"], "min_leg_m": res.figures["min_leg_m"],
               "proven_min_clearance_m": round(res.figures["min_clearance_m"], 2),
               "planned_s": round(flight.planned_time_s, 1), "flown_s": round(flight.flown_time_s, 1),
               "time_error": round(flight.time_error, 4), "completed": flight.completed,
               "flown_min_clearance_m": round(f.min_clearance_m, 2), "track_samples": int(len(track.seq)),
               "segments_below": int(f.below),
               "ground_speed_median_mps": round(f.ground_speed_median_mps, 2),
               "legs_modelled_vs_flown_s": {k: {"legs": n, "modelled_s": round(m, 1), "flown_s": round(x, 1)}
                                            for k, (n, m, x) in bins.items()}}


def _referee(res, terrain, dtm_path, clearance):
    """The offset referee's largest lag on the mission's terrain legs and its largest excess over the bound."""
    from nica_mission.flight import Limits, validate
    from offset_referee import against_referee

    report = validate(res.mission, terrain, Limits(clearance_m=clearance, speed_mps=SPEED, climb_rate_mps=CLIMB,
                                                    descent_rate_mps=DESCENT))
    legs, _ = report.flown.legs()
    row = against_referee(terrain, legs, res.mission, dtm_path)
    return {"referee_max_lag_m": row.get("referee_max_lag_m"),
            "referee_lag_over_bound_m": row.get("referee_lag_over_bound_max_m")}


def _follow(follow_route, *args, **kw):
    """follow's result, or the one line it refused the route with (a failure is a figure too)."""
    from nica_mission.errors import NicaError

    try:
        return follow_route(*args, **kw)
    except NicaError as exc:
        return str(exc)


def _pick(f):
    # (items and flight time: follow's own figures, from validate; the naive baseline has no mission items)
    return {k: (round(f[k], 3) if isinstance(f[k], float) else f[k])
            for k in ("waypoints", "items", "median_leg_m", "min_leg_m", "flight_time_s", "mean_excess_m",
                      "min_clearance_m", "legs_below_clearance", "max_climb_gradient", "max_descent_gradient")
            if k in f}


def table(rows, frame) -> str:
    out = [f"frame {frame}; vehicle {SPEED:g} m/s, climb {CLIMB:g} m/s, descent {DESCENT:g} m/s "
           f"(gradient limits {CLIMB / SPEED:.3f} up, {DESCENT / SPEED:.3f} down)", "",
           "| route (DTM, S_d) | method | waypoints | items | leg median / min (m) | flight time (s) "
           "| mean excess over S_d (m) | min clearance (m) | legs < S_d | max climb grad. | seconds |",
           "|---|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|"]
    for r in rows:
        label = f"{r['route']} ({r['dtm'].split('.')[0]}, {r['clearance_m']:g} m, {r['length_km']} km)"
        n = r["naive"]
        out.append(f"| {label} | naive (every cell at terrain + S_d) | {n['waypoints']} | | {_legs(n)} | | {n['mean_excess_m']:.1f} "
                   f"| {n['min_clearance_m']:.1f} | {n['legs_below_clearance']} | {n['max_climb_gradient']:.2f} "
                   f"| {n['seconds']:.3f} |")
        c = r["naive_conservative"]
        out.append(f"| | naive, at the cell's quad max + S_d | {c['waypoints']} | | {_legs(c)} | | {c['mean_excess_m']:.1f} "
                   f"| {c['min_clearance_m']:.1f} | {c['legs_below_clearance']} | {c['max_climb_gradient']:.2f} | |")
        f = r["ours_no_gradient_limit"]
        if "fails" in f:
            out.append(f"| | follow, no gradient limits: fails: {f['fails'][:300]} | | | | | | | | | |")
        else:
            out.append(f"| | follow, no gradient limits, tolerance {f['tolerance_m']:g} m | {f['waypoints']} "
                       f"| {f['items']} | {_legs(f)} | {f['flight_time_s']:.1f} | {f['mean_excess_m']:.1f} "
                       f"| {f['min_clearance_m']:.1f} | {f['legs_below_clearance']} | {f['max_climb_gradient']:.2f} "
                       f"| {f['seconds']:.3f} |")
        for tol, o in r["ours"].items():
            if "fails" in o:
                out.append(f"| | follow, tolerance {tol:g} m: fails: {o['fails'][:300]} | | | | | | | | | |")
                continue
            ref = (f"; referee lag {o['referee_max_lag_m']:.2f} m, {o['referee_lag_over_bound_m']:+.2f} m over "
                   "the bound" if "referee_max_lag_m" in o else "")
            out.append(f"| | follow, tolerance {tol:g} m (floor {o['floor_mean_excess_m']:.1f}{ref}) | {o['waypoints']} "
                       f"| {o['items']} | {_legs(o)} | {o['flight_time_s']:.1f} | {o['mean_excess_m']:.1f} | {o['min_clearance_m']:.1f} | {o['legs_below_clearance']} "
                       f"| {o['max_climb_gradient']:.3f} | {o['seconds']:.3f} |")
    return "\n".join(out)


def _legs(f) -> str:
    return f"{f['median_leg_m']:.1f} / {f['min_leg_m']:.1f}"


def main(argv=None) -> int:
    global SPEED
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--frame", choices=["amsl", "relative", "terrain"], default="amsl")
    p.add_argument("--tolerance", type=float, nargs="+", default=[10.0])
    p.add_argument("--repeat", type=int, default=3, help="best of N timings (default 3)")
    p.add_argument("--json", action="store_true")
    p.add_argument("--referee", action="store_true",
                   help="terrain frame: the offset referee's lag against the proof's bound (tests/offset_referee.py)")
    p.add_argument("--speed", type=float, default=SPEED, help=f"cruise speed, m/s (default {SPEED:g})")
    p.add_argument("--fly", nargs="+", metavar="ROUTE", choices=[r[0] for r in ROUTES],
                   help="fly these routes' missions on ArduCopter SITL instead (module doc)")
    args = p.parse_args(argv)
    SPEED = args.speed
    if args.fly:
        for row in fly(args.frame, args.fly, args.tolerance[0]):
            print(json.dumps(row), flush=True)
        return 0
    rows = run(args.frame, args.tolerance, args.repeat, args.referee)
    print(json.dumps(rows, indent=2) if args.json else table(rows, args.frame))
    return 0


if __name__ == "__main__":
    sys.exit(main())
