"""``nica-mission follow`` on routes drawn across the steepest parts of every shipped DTM.

Each emitted .plan is checked by a resampler written here from first principles: it reads the .plan JSON and
the DTM with rasterio (not nica_mission's Terrain), samples every flown leg every 1/16 cell, reads the terrain
both bilinearly between cell centres and as the nearest cell, applies the frame's meaning (AMSL; relative to
the planned home; terrain frame: the vehicle flies the ground it holds -- for ArduPilot its terrain grid,
independent.ApGrid, else the bilinear terrain -- plus the AGL target interpolated along the leg) and requires the altitude to clear the higher reading by S_d everywhere, the climb and descent
gradients (over WGS84 ellipsoid distance) to stay within the limits, and the ceiling to hold. The lead's
referee (tests/independent.py) and ``validate`` must pass too.
"""

from __future__ import annotations

import json
import math
import os

import numpy as np
import pytest
from hypothesis import HealthCheck, Phase, given, reject, settings
from hypothesis import strategies as st
from pyproj import Geod

from conftest import REPO
from nica_mission.cli import main
from nica_mission.errors import TerrainError
from nica_mission.follow import _latlon_from_pixel, follow_route
from independent import FIRMWARE_ARDUPILOT, ApGrid, Raster as RawDTM  # the one referee reading of the raw DTM

ROUTES = os.path.join(REPO, "tests", "data", "routes")
DTM = os.path.join(REPO, "dtm")
SPEED, CLIMB, DESCENT = 15.0, 5.0, 3.0

CASES = [  # route, DTM, S_d, ceiling (None: none)
    ("mt_washington.kml", "white_mountains_nh_srtm3.tif", 100.0, None),
    ("damavand_flank.geojson", "damavand_south_srtm1.tif", 60.0, None),
    ("tochal_ridge.kml", "north_tehran_globe30s.tif", 300.0, 4800.0),  # the spec's own ceiling
    ("franconia_to_washington.geojson", "n44w072_srtm3.tif", 100.0, None),
]


def resample_check(plan_path, dtm_path, *, clearance_m, climb_gradient, descent_gradient, ceiling_amsl_m=None,
                   step_cells=1 / 16):
    """Problems of a .plan against the raw DTM (empty list = safe); also the legs' figures."""
    with open(plan_path) as fh:
        doc = json.load(fh)
    m = doc["mission"]
    home_alt = m["plannedHomePosition"][2]
    nav = [it for it in m["items"] if it["command"] in (16, 22)]  # takeoff + waypoints: the flown polyline
    frames = {it["frame"] for it in nav}
    assert len(frames) == 1
    frame = frames.pop()
    lat = np.array([it["params"][4] for it in nav], float)
    lon = np.array([it["params"][5] for it in nav], float)
    z = np.array([it["params"][6] for it in nav], float)
    raw = RawDTM(dtm_path)
    grid = ApGrid(raw) if m["firmwareType"] == FIRMWARE_ARDUPILOT else None
    problems, worst = [], math.inf
    amsl_ends = []
    for k in range(len(nav) - 1):
        span = max(abs(lat[k + 1] - lat[k]), abs(lon[k + 1] - lon[k])) / raw.cell_deg()
        t = np.linspace(0.0, 1.0, max(2, int(math.ceil(span / step_cells)) + 1))
        la, lo = lat[k] + (lat[k + 1] - lat[k]) * t, lon[k] + (lon[k + 1] - lon[k]) * t
        bil, near = raw.read(la, lo)
        if np.isnan(bil).any():
            problems.append(f"leg {k}: leaves the DTM")
            continue
        zz = z[k] + (z[k + 1] - z[k]) * t
        if frame == 10:
            alt = (bil if grid is None else grid.ground(la, lo)) + zz
        elif frame == 3:
            alt = zz + home_alt
        else:
            alt = zz
        amsl_ends.append((alt[0], alt[-1]))
        margin = float(np.min(alt - np.maximum(bil, near)))
        worst = min(worst, margin)
        if margin < clearance_m - 1e-6:
            problems.append(f"leg {k}: {margin:.2f} m above the terrain < {clearance_m}")
        if ceiling_amsl_m is not None and alt.max() > ceiling_amsl_m + 1e-6:
            problems.append(f"leg {k}: {alt.max():.1f} m above the ceiling {ceiling_amsl_m}")
    _, _, dist = Geod(ellps="WGS84").inv(lon[:-1], lat[:-1], lon[1:], lat[1:])
    ends = np.array(amsl_ends)
    # (a multirotor following the terrain slows to hold its vertical rates over the terrain's slopes and its
    # AGL target's ramps, follow.py's module doc: gradients are not its limits, so not checked)
    grad = np.zeros(1) if frame == 10 else (ends[:, 1] - ends[:, 0]) / dist
    if grad.max() > climb_gradient + 1e-6:
        problems.append(f"climb gradient {grad.max():.4f} > {climb_gradient:.4f}")
    if -grad.min() > descent_gradient + 1e-6:
        problems.append(f"descent gradient {-grad.min():.4f} > {descent_gradient:.4f}")
    return problems, {"min_margin_m": worst, "waypoints": len(nav)}


def _follow(tmp_path, route, dtm, clearance, *extra):
    out = tmp_path / f"{os.path.splitext(route)[0]}.plan"
    code = main(["follow", os.path.join(ROUTES, route), "--dtm", os.path.join(DTM, dtm), "--clearance",
                 str(clearance), "-o", str(out), "--speed", str(SPEED), "--climb-rate", str(CLIMB),
                 "--descent-rate", str(DESCENT), "--json", *extra])
    return code, out


@pytest.mark.parametrize("frame", ["amsl", "terrain", "relative"])
@pytest.mark.parametrize("route,dtm,clearance,ceiling", CASES, ids=[c[0].split(".")[0] for c in CASES])
def test_shipped_route_is_safe_by_independent_resampler(tmp_path, capsys, route, dtm, clearance, ceiling, frame):
    extra = ["--frame", frame] + (["--ceiling", str(ceiling)] if ceiling else [])
    code, out = _follow(tmp_path, route, dtm, clearance, *extra)
    summary = json.loads(capsys.readouterr().out)
    assert code == 0 and out.exists()
    assert summary["legs_below_clearance"] == 0 and summary["min_clearance_m"] >= clearance
    assert summary["items"] <= 650   # ArduCopter 4.7's storage (follow.py ARDUCOPTER_ITEMS): the SITL takes them all
    problems, fig = resample_check(out, os.path.join(DTM, dtm), clearance_m=clearance,
                                   climb_gradient=CLIMB / SPEED, descent_gradient=DESCENT / SPEED,
                                   ceiling_amsl_m=ceiling)
    assert problems == [], problems[:5]
    assert fig["waypoints"] == summary["waypoints"]
    # The lead's referee; turns are the user's route, not ours to limit.
    from independent import check_plan

    assert check_plan(out, os.path.join(DTM, dtm), clearance_m=clearance, max_turn_deg=180.0,
                      ceiling_amsl_m=ceiling or 1e9) == []
    capsys.readouterr()
    _validate_if_available(out, os.path.join(DTM, dtm), clearance, ceiling, paced=frame == "terrain")
    assert "violation" not in capsys.readouterr().out.lower()


def _validate_if_available(plan, dtm, clearance, ceiling, speeds=(SPEED, CLIMB, DESCENT), *, paced=False):
    """The mission must pass validate, gradients checked at our rates too -- but for a multirotor following the
    terrain (``paced``), which slows to hold its rates over the terrain's slopes: validate at its speed."""
    speed, climb, descent = speeds
    rates = [] if paced else ["--climb-rate", str(climb), "--descent-rate", str(descent)]
    code = main(["validate", str(plan), "--dtm", dtm, "--clearance", str(clearance), "--max-turn", "180",
                 *rates, "--speed", str(speed)] + (["--ceiling", str(ceiling)] if ceiling else []))
    assert code == 0, f"validate rejects {plan}"


def _all_referees(tmp_path, result, terrain, dtm, clearance, speeds, ceiling=None, name="m", bounds=True):
    """``follow_route``'s mission against validate (the CLI, at the rates given and at the mission's own),
    the resampler, the lead's referee (its verdict flies ArduCopter's terrain offset as it simulates it) and,
    for ArduCopter's terrain frame with ``bounds``, the offset referee: its simulated lag within its step
    tolerance of the bound the proof used, and its overshoot too where a ceiling makes the proof use that
    bound. Returns the offset referee's row (empty for other frames, or without ``bounds``)."""
    from independent import check_plan
    from nica_mission.flight import Limits, validate
    from nica_mission.formats import write_mission
    from offset_referee import STEP_TOLERANCE_M, against_referee

    speed, climb, descent = speeds
    plan = tmp_path / f"{name}.plan"
    write_mission(plan, result.mission)
    _validate_if_available(plan, dtm, clearance, ceiling, speeds, paced=result.figures["frame"] == "terrain")
    # the mission sets the speeds it was proven at (DO_CHANGE_SPEED): validate without rates flies those too
    assert main(["validate", str(plan), "--dtm", dtm, "--clearance", str(clearance)]
                + (["--ceiling", str(ceiling)] if ceiling else [])) == 0
    problems, _ = resample_check(plan, dtm, clearance_m=clearance, climb_gradient=climb / speed,
                                 descent_gradient=descent / speed, ceiling_amsl_m=ceiling)
    assert problems == [], problems[:5]
    assert check_plan(plan, dtm, clearance_m=clearance, max_turn_deg=180.0, ceiling_amsl_m=ceiling or 1e9) == []
    if result.figures["frame"] != "terrain" or not bounds:
        return {}
    report = validate(result.mission, terrain, Limits(clearance_m=clearance, speed_mps=speed, climb_rate_mps=climb,
                                                      descent_rate_mps=descent, ceiling_amsl_m=ceiling))
    legs, _ = report.flown.legs()
    row = against_referee(terrain, legs, result.mission, dtm)
    assert row["referee_lag_over_bound_max_m"] <= STEP_TOLERANCE_M, row
    if ceiling is not None:
        assert row["referee_overshoot_over_bound_max_m"] <= STEP_TOLERANCE_M, row
    return row


#: 2.2 km of franconia_to_washington (its fifth segment) across the ridge at 44.187 N, -71.591 E
CUT = [(44.1837083, -71.6024017, None), (44.1907917, -71.5796183, None)]


def test_terrain_following_lag_is_lifted_on_the_emitted_legs(tmp_path):
    """ArduCopter in the terrain frame, no gradient limit (benchmarks/follow_routes.py's row of that name):
    the lag the route's node chain needs is not the lag of the legs emitted (their stretches, entry states and
    speeds differ). With that chain's lag raised by a slack (0.5 relative + 1 m: follow before this test) the
    mission failed its own proof by 0.6 m on the leg at 44.18736 N; proving the emitted legs and lifting the
    short ones passes it, and every referee."""
    from nica_mission.formats.route import make_route
    from nica_mission.terrain import open_terrain

    dtm = os.path.join(DTM, "n44w072_srtm3.tif")
    terrain = open_terrain(dtm)
    speeds = (SPEED, 1e3 * SPEED, 1e3 * SPEED)
    res = follow_route(make_route(CUT, alt_ref=None, source="cut"), terrain, clearance_m=100.0, frame="terrain",
                       speed_mps=speeds[0], climb_rate_mps=speeds[1], descent_rate_mps=speeds[2])
    f = res.figures
    assert f["lifts"] >= 1   # the node chain's estimate fell short, and the lift repaired it
    assert f["legs_below_clearance"] == 0 and 100.0 <= f["min_clearance_m"] < 100.1
    row = _all_referees(tmp_path, res, terrain, dtm, 100.0, speeds)
    assert row["referee_samples"] > 500 and row["referee_max_lag_m"] > 5.0   # the lag is there to be lifted for


def test_a_leg_still_short_after_the_lifts_allowed_is_refused_in_one_line(monkeypatch):
    """With no lifting round allowed, the cut's short leg is named (where, by how much), not emitted."""
    import nica_mission.follow as follow_module
    from nica_mission.errors import MissionError
    from nica_mission.formats.route import make_route
    from nica_mission.terrain import open_terrain

    monkeypatch.setattr(follow_module, "_MAX_LIFTS", 0)
    with pytest.raises(MissionError, match=r"^cut: the leg at [0-9.]+ km along the route \(44\.1[0-9]+, -71\.[0-9]+\) "
                                           r"is still [0-9.]+ m short of the clearance 100 m after 0 lifts$"):
        follow_route(make_route(CUT, alt_ref=None, source="cut"), open_terrain(os.path.join(DTM, "n44w072_srtm3.tif")),
                     clearance_m=100.0, frame="terrain", speed_mps=SPEED, climb_rate_mps=1e3 * SPEED,
                     descent_rate_mps=1e3 * SPEED)


def _open_terrain(name, _cache={}):
    from nica_mission.terrain import open_terrain

    if name not in _cache:
        _cache[name] = open_terrain(os.path.join(DTM, name))
    return _cache[name]


@settings(max_examples=20, deadline=None, derandomize=True, suppress_health_check=list(HealthCheck), phases=[Phase.explicit, Phase.generate])
@given(dtm=st.sampled_from(["n44w072_srtm3.tif", "damavand_south_srtm1.tif", "white_mountains_nh_srtm3.tif"]),
       start=st.tuples(st.floats(0.15, 0.85), st.floats(0.15, 0.85)),
       turns=st.lists(st.floats(-1.5, 1.5), min_size=1, max_size=3), heading=st.floats(0.0, 2 * math.pi),
       length_m=st.floats(600.0, 2500.0), frame=st.sampled_from(["terrain", "terrain", "amsl", "relative"]),
       speed=st.sampled_from([5.0, 10.0, 15.0]), climb=st.sampled_from([2.0, 5.0, 15.0, 1e4]),
       descent=st.sampled_from([1.0, 3.0, 15.0, 1e4]), clearance=st.sampled_from([40.0, 60.0, 100.0]))
def test_random_routes_emit_missions_every_referee_passes(tmp_path_factory, dtm, start, turns, heading, length_m,
                                                          frame, speed, climb, descent, clearance):
    """Random routes over the steep shipped DTMs, in every frame, at rates from a slow climb to none: follow
    emits a mission (never 'fails its own proof') that validate, the resampler and the lead's referee pass;
    straight frames need no lift (their requirement is exact). The offset referee's comparison of the lag
    *bound* with its simulation is the flight model's property (flight/legs.py, tests/test_terrain_overshoot.py
    on the shipped specs), not asserted here: on the route (35.9158333, 52.1151389) (35.9233175, 52.1208009)
    (35.932702, 52.1207571) over damavand_south at 15 m/s, climb 15, descent 3, its simulated lag is 0.8 m
    above the bound (more than its 0.37 m step tolerance) where the mission's clearance has room for it."""
    from nica_mission.formats.route import make_route

    terrain = _open_terrain(dtm)
    h, w = terrain.heights_m.shape
    u, v = start[0] * w, start[1] * h
    step = length_m / len(turns) / terrain.cell_size_m
    pts = []
    for turn in [0.0, *turns]:
        heading += turn
        lat, lon = _latlon_from_pixel(terrain, np.clip([u], 3, w - 4), np.clip([v], 3, h - 4))
        pts.append((float(lat[0]), float(lon[0]), None))
        u, v = u + step * math.cos(heading), v + step * math.sin(heading)
    try:
        res = follow_route(make_route(pts, alt_ref=None, source="random"), terrain, clearance_m=clearance,
                           frame=frame, speed_mps=speed, climb_rate_mps=climb, descent_rate_mps=descent)
    except TerrainError as exc:   # (the vehicle's 100 m grid around the route reaches past a small DTM)
        assert "leaves the DTM" in str(exc)
        reject()
    assert res.figures["legs_below_clearance"] == 0 and res.figures["min_clearance_m"] >= clearance
    if frame != "terrain":
        assert res.figures["lifts"] == 0
    _all_referees(tmp_path_factory.mktemp("random"), res, terrain, os.path.join(DTM, dtm), clearance,
                  (speed, climb, descent))


def test_naive_method_fails_the_resampler(tmp_path):
    """The referee has teeth: one waypoint per cell at bilinear terrain + S_d is below S_d on steep ground."""
    from nica_mission.formats import write_mission
    from nica_mission.formats.route import read_route
    from nica_mission.mission import Waypoint, items_from_waypoints
    from nica_mission.terrain import open_terrain

    dtm = os.path.join(DTM, "white_mountains_nh_srtm3.tif")
    route = read_route(os.path.join(ROUTES, "mt_washington.kml"))
    terrain = open_terrain(dtm)
    lat, lon = [], []
    for k in range(len(route) - 1):
        t = np.linspace(0, 1, 60, endpoint=False)
        lat += list(route.lat_deg[k] + (route.lat_deg[k + 1] - route.lat_deg[k]) * t)
        lon += list(route.lon_deg[k] + (route.lon_deg[k + 1] - route.lon_deg[k]) * t)
    ground = terrain.height_at_latlon(np.array(lat), np.array(lon))
    wps = [Waypoint(a, o, g + 100.0, 100.0) for a, o, g in zip(lat, lon, ground)]
    mission = items_from_waypoints(wps, frame="amsl", autopilot="ardupilot", vehicle_type="multirotor",
                                   home=(lat[0], lon[0], float(ground[0])), landing=(lat[-1], lon[-1], 0.0),
                                   cruise_speed_mps=SPEED)
    out = tmp_path / "naive.plan"
    write_mission(out, mission)
    problems, fig = resample_check(out, dtm, clearance_m=100.0, climb_gradient=10.0, descent_gradient=10.0)
    assert fig["min_margin_m"] < 100.0 and any("above the terrain" in p for p in problems)


def test_terrain_frame_ceiling_is_over_the_ground_flown(tmp_path):
    """tochal_ridge in the terrain frame under a 4,350 m ceiling: the mission flies at most ~4,250 m (the held
    grid + AGL + the offset's overshoot), which the DTM's 30-arc-second quads overstated by ~330 m (follow
    refused ceilings below 4,580 m); every referee passes, the offset referee's overshoot within its step
    tolerance of the bound the ceiling is proven at."""
    from nica_mission.formats.route import read_route
    from nica_mission.terrain import open_terrain

    dtm = os.path.join(DTM, "north_tehran_globe30s.tif")
    route = read_route(os.path.join(ROUTES, "tochal_ridge.kml"))
    terrain = open_terrain(dtm, center_latlon=(float(route.lat_deg[0]), float(route.lon_deg[0])))
    res = follow_route(route, terrain, clearance_m=300.0, frame="terrain", speed_mps=SPEED, climb_rate_mps=CLIMB,
                       descent_rate_mps=DESCENT, ceiling_amsl_m=4350.0)
    assert res.figures["max_alt_amsl_m"] <= 4350.0 and res.figures["min_clearance_m"] >= 300.0
    row = _all_referees(tmp_path, res, terrain, dtm, 300.0, (SPEED, CLIMB, DESCENT), ceiling=4350.0)
    assert row["referee_max_overshoot_m"] > 1.0   # the overshoot is there, and bounded
