"""Geofence and rally points through the real ArduCopter 4.7 SITL (tests/sitl.py), both backends: upload,
verify against the read-back, download back into the Mission's own types. Skipped where the binary is absent."""

from __future__ import annotations

import contextlib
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


def _fenced_plan(exclusion_center):
    """A QGC plan: takeoff, a Survey of two 450 m rows 330 m apart east of home, landing; an inclusion square,
    a 60 m exclusion circle and two rally points."""
    import json

    from nica_mission.formats.plan import loads_plan
    from test_formats_corpus import plan_doc, simple, survey

    items = [simple(22, 3, *HOME[:2], 200),
             survey(lat0=35.8, lon0=51.5005, rows=2, alt=200, width_deg=0.0045, spacing_deg=0.003),
             simple(21, 3, 35.803, 51.5005, 0)]
    rally = {"points": [[35.801, 51.499, 60], [35.8, 51.501, 60]], "version": 2}
    fence = {"version": 2, "circles": [{"circle": {"center": exclusion_center, "radius": 60}, "inclusion": False,
                                        "version": 1}],
             "polygons": [{"inclusion": True, "version": 1,
                           "polygon": [[35.79, 51.49], [35.79, 51.52], [35.81, 51.52], [35.81, 51.49]]}]}
    return loads_plan(json.dumps(plan_doc(items, fence=fence, rally=rally, home=list(HOME))))


FENCED = {"circle-on-the-first-row": ((35.8, 51.503), True), "circle-beside-the-survey": ((35.8015, 51.51), False)}


def _fly_fenced(exclusion, started):
    """Boot a SITL at HOME (appended to ``started``), turn its fence on (FENCE_TYPE 4: the uploaded polygons
    and circles; FENCE_ACTION 1: RTL), rehearse the fenced plan: the :class:`Rehearsal`."""
    from conftest import DEFAULT_DTM
    from nica_mission.link.commands import set_param
    from nica_mission.link.pymavlink_backend import PymavlinkSession
    from nica_mission.rehearse import rehearse
    from nica_mission.terrain import open_terrain

    s = sitl.start_arducopter(HOME)
    started.append(s)
    with PymavlinkSession(s.url, LinkOptions(no_space_retry_s=30.0)) as session:
        for name, value in (("FENCE_TYPE", 4), ("FENCE_ACTION", 1), ("FENCE_ENABLE", 1)):
            got = set_param(session.link, session.vehicle, name, value)
            assert got == value, f"{name}: {got}"
    return rehearse(s.url, _fenced_plan(list(exclusion)), open_terrain(DEFAULT_DTM), clearance_m=30)


@pytest.fixture(scope="module")
def fenced_flights():
    """{case id: Future of its Rehearsal}: both fenced flights, started together when the first is judged and
    flown side by side, each on its own SITL (own instance, ports and folder: tests/sitl.py) in its own
    thread: the verdicts are ArduCopter's, in its simulated time. Every SITL stopped by PID at the end, once
    its flight has ended (rehearse bounds each flight's time)."""
    from concurrent.futures import ThreadPoolExecutor

    started = []
    pool = ThreadPoolExecutor(max_workers=len(FENCED))
    futures = {case: pool.submit(_fly_fenced, exclusion, started) for case, (exclusion, _) in FENCED.items()}
    try:
        yield futures
    finally:
        for f in futures.values():
            with contextlib.suppress(Exception):
                f.result(timeout=600)
        pool.shutdown(wait=False, cancel_futures=True)
        for s in started:
            s.stop()


@pytest.mark.parametrize("case", list(FENCED))
def test_validate_fence_verdict_is_what_arducopter_flies(fenced_flights, case):
    """validate's verdict on a QGC plan with a survey, a fence and rally points against ArduCopter flying it
    with its fence on (FENCE_ENABLE 1,
    FENCE_TYPE 4 polygons and circles of the uploaded fence, FENCE_ACTION 1): a leg validate says enters the
    exclusion circle makes ArduCopter report the breach and leave the mission; the other completes."""
    from conftest import DEFAULT_DTM
    from nica_mission.flight import Limits, validate
    from nica_mission.terrain import open_terrain

    exclusion, breach = FENCED[case]
    terrain = open_terrain(DEFAULT_DTM)
    mission = _fenced_plan(list(exclusion))
    report = validate(mission, terrain, Limits(clearance_m=30))
    fence_hits = [v for v in report.violations if v.kind == "fence"]
    assert [v.kind for v in report.violations] == ["fence"] * len(fence_hits)   # the fence is the only question
    assert bool(fence_hits) == breach
    assert 206 in [it.command for it in mission.mission_items] and len(mission.rally) == 2   # survey, rally
    flight = fenced_flights[case].result(timeout=600)   # flown by fenced_flights
    assert flight.upload.verified
    assert any("geofence" in n for n in flight.upload.notes) and any("rally" in n for n in flight.upload.notes)
    breached = any("fence breach" in text.lower() for text in flight.notes)
    assert breached == breach and flight.completed == (not breach), flight.notes
