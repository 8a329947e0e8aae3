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
from pyproj import Geod

from conftest import REPO
from nica_mission.cli import main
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
    grad = (ends[:, 1] - ends[:, 0]) / dist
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
    _validate_if_available(out, os.path.join(DTM, dtm), clearance, ceiling)
    assert "violation" not in capsys.readouterr().out.lower()


def _validate_if_available(plan, dtm, clearance, ceiling):
    """The mission must pass validate, gradients checked at our rates too."""
    code = main(["validate", str(plan), "--dtm", dtm, "--clearance", str(clearance), "--max-turn", "180",
                 "--climb-rate", str(CLIMB), "--descent-rate", str(DESCENT), "--speed", str(SPEED)]
                + (["--ceiling", str(ceiling)] if ceiling else []))
    assert code == 0, f"validate rejects {plan}"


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
