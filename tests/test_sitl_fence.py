"""Geofence and rally points through the real ArduCopter 4.7 SITL (tests/sitl.py), both backends: upload,
verify against the read-back, download back into the Mission's own types. Skipped where the binary is absent."""

from __future__ import annotations

from dataclasses import replace

import pytest

import sitl
from conftest import synthetic_mission
from nica_mission.fence import FenceCircle, FencePolygon, Geofence, RallyPoint
from nica_mission.link import LinkOptions, download, upload

pytestmark = pytest.mark.skipif(sitl.arducopter_binary() is None, reason=sitl.MISSING)

HOME = (35.8, 51.5, 1601.75)
FENCE = Geofence((FencePolygon(((35.79, 51.49), (35.79, 51.52), (35.82, 51.52), (35.82, 51.49)), True),
                  FencePolygon(((35.80, 51.50), (35.801, 51.50), (35.801, 51.501)), False)),
                 (FenceCircle((35.805, 51.505), 150.5, False), FenceCircle((35.8, 51.5), 4000.0, True)),
                 (35.8, 51.5, 0.0))
RALLY = (RallyPoint(35.801, 51.501, 40.0), RallyPoint(35.802, 51.502, 55.0))


@pytest.fixture(scope="module")
def vehicle():
    """One SITL for the module (the transfers do not depend on one another), stopped by its PID."""
    s = sitl.start_arducopter(HOME)
    try:
        yield s
    finally:
        s.stop()


@pytest.mark.parametrize("backend", ["pymavlink", "mavsdk"])
def test_fence_and_rally_upload_verify_download(vehicle, backend):
    s = vehicle
    mission = replace(synthetic_mission(3), fence=FENCE, rally=RALLY)
    rep = upload(s.url, mission, LinkOptions(no_space_retry_s=30.0), backend=backend, clear=True)
    assert rep.verified, rep.differences
    assert any("geofence (10 items, MAV_MISSION_TYPE 1)" in n for n in rep.notes), rep.notes
    assert any("rally points (2 items, MAV_MISSION_TYPE 2)" in n for n in rep.notes), rep.notes
    back = download(s.url, LinkOptions(), backend=backend, fence_and_rally=True)
    assert back.fence == FENCE and back.rally == RALLY
    assert len(back.mission_items) == len(mission.mission_items)


def test_rally_altitude_is_stored_in_whole_metres_and_verify_knows_it(vehicle):
    s = vehicle
    mission = replace(synthetic_mission(2), rally=(RallyPoint(35.801, 51.501, 55.5),))
    rep = upload(s.url, mission, LinkOptions(no_space_retry_s=30.0))
    assert rep.verified, rep.differences
    back = download(s.url, LinkOptions(), fence_and_rally=True)
    assert back.rally == (RallyPoint(35.801, 51.501, 55.0),)
