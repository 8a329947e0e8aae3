"""Shared fixtures. Add yours; do not remove others'."""

from __future__ import annotations

import math
import os

import pytest

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
DEFAULT_SPEC = os.path.join(REPO, "missions", "north_tehran.toml")
DEFAULT_DTM = os.path.join(REPO, "dtm", "north_tehran_globe30s.tif")


@pytest.fixture(scope="session")
def default_mission():
    """The shipped north Tehran mission, planned once per test session (about 1.5 s)."""
    from nica_mission.mission import build_mission
    from nica_mission.planner import plan
    from nica_mission.spec import load_spec

    return build_mission(plan(load_spec(DEFAULT_SPEC)))


def synthetic_mission(n_waypoints: int, *, autopilot: str = "ardupilot", frame: str = "terrain",
                      home=(35.8, 51.5, 1601.75)):
    """A mission of takeoff, ``n_waypoints`` waypoints on a spiral around ``home`` and a landing.

    Coordinates are irregular (not round) so that precision losses show up in comparisons.
    """
    from nica_mission.mission import Waypoint, items_from_waypoints

    wps = []
    for i in range(max(n_waypoints, 0) + 1):
        a = i * 0.37
        r = 0.001 + 0.00013 * i
        lat, lon = home[0] + r * math.cos(a) + 1.23e-7, home[1] + r * math.sin(a) - 4.56e-7
        agl = 120.0 + (i % 17) * 3.217
        wps.append(Waypoint(lat, lon, home[2] + agl, agl))
    return items_from_waypoints(wps, frame=frame, autopilot=autopilot, vehicle_type="multirotor", home=home,
                                landing=(home[0] + 0.0021, home[1] - 0.0017, home[2] - 12.5),
                                cruise_speed_mps=12.5, name="synthetic")


@pytest.fixture
def make_mission():
    """``make_mission(n_waypoints, autopilot=..., frame=...)`` -> Mission (see :func:`synthetic_mission`)."""
    return synthetic_mission


def items_equal(a, b) -> bool:
    """MissionItem sequences equal field by field, NaN equal to NaN."""
    from dataclasses import astuple

    if len(a) != len(b):
        return False
    for x, y in zip(a, b):
        for u, v in zip(astuple(x), astuple(y)):
            if not (u == v or (isinstance(u, float) and isinstance(v, float) and math.isnan(u) and math.isnan(v))):
                return False
    return True


# ----- the lead's: shipped specs, and the independent referee module beside this file -----------------------
import sys  # noqa: E402

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
MISSIONS = os.path.join(REPO, "missions")


def shipped_specs():
    return sorted(os.path.join(MISSIONS, f) for f in os.listdir(MISSIONS) if f.endswith(".toml"))
