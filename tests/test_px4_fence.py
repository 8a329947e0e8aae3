"""Geofence and rally points through the real PX4 1.15 SITL (tests/px4_sitl.py), both backends: upload,
verify, download into the Mission's own types. Skipped where PX4 is absent."""

from __future__ import annotations

from dataclasses import replace

import pytest

import px4_sitl
from conftest import synthetic_mission
from nica_mission.fence import FenceCircle, FencePolygon, Geofence, RallyPoint
from nica_mission.link import LinkOptions, download, upload

pytestmark = pytest.mark.skipif(px4_sitl.px4_root() is None, reason=px4_sitl.MISSING)

HOME = (47.397742, 8.545594, 488.0)
FENCE = Geofence((FencePolygon(((47.39, 8.54), (47.39, 8.55), (47.40, 8.55), (47.40, 8.54)), True),),
                 (FenceCircle((47.3975, 8.5455), 150.5, False),))
RALLY = (RallyPoint(47.398, 8.546, 40.0), RallyPoint(47.3981, 8.5461, 55.5))


@pytest.fixture(scope="module")
def px4():
    s = px4_sitl.start_px4(HOME)
    try:
        yield s
    finally:
        s.stop()


@pytest.mark.parametrize("backend", ["pymavlink", "mavsdk"])
def test_px4_fence_and_rally_round_trip(px4, backend):
    mission = replace(synthetic_mission(3, autopilot="px4", frame="relative", home=HOME), fence=FENCE, rally=RALLY)
    rep = upload(px4.url, mission, LinkOptions(), backend=backend)
    assert rep.verified, rep.differences
    back = download(px4.url, LinkOptions(), backend=backend, fence_and_rally=True)
    assert back.fence == FENCE and back.rally == RALLY   # PX4 keeps a rally altitude's decimals
