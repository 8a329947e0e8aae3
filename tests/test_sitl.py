"""Against the real ArduCopter 4.7 SITL (tests/sitl.py): upload, download and verify every shipped mission in
every frame ArduPilot takes, the NO_SPACE-after-boot retry, the legacy MISSION_REQUEST path, DO_ commands in
MAV_FRAME_MISSION through the vehicle and back. Skipped where the SITL binary is absent."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time
from dataclasses import replace

import pytest

import sitl
from conftest import DEFAULT_DTM, REPO, shipped_specs, synthetic_mission
from nica_mission.link import LinkOptions, download, upload
from nica_mission.mission import MissionItem, build_mission, renumber

pytestmark = pytest.mark.skipif(sitl.arducopter_binary() is None, reason=sitl.MISSING)

FRAMES = ("terrain", "amsl", "relative")   # the frames ArduPilot takes (MAVLINK.md)
DEFAULT_HOME = (35.8, 51.5, 1601.75)
TERRAIN_FRAME_SPEC = os.path.join(REPO, "missions", "damavand.toml")   # the flight held to 10 % (terrain frame)


@pytest.fixture(scope="module")
def vehicle():
    """One SITL for the round trips (a mission's home does not matter to a transfer); stopped by PID."""
    s = sitl.start_arducopter(DEFAULT_HOME)
    try:
        # the first upload of the module meets the boot-time NO_SPACE; the tests below do not depend on it
        upload(s.url, synthetic_mission(2), LinkOptions(no_space_retry_s=30.0))
        yield s
    finally:
        s.stop()


@pytest.fixture(scope="module")
def shipped_missions(planned, planned_mission):
    """{(spec name, frame): Mission}: every shipped spec planned once, built in each frame for ArduPilot.

    The relative-frame mission is built from the AMSL plan: the planner's problem differs only between the
    terrain frame and the others (planner.py ``follows_terrain``), and ``build_mission`` takes the frame from
    the result's spec; tests/test_feasibility.py checks that this is the file ``plan --frame relative`` writes."""
    from nica_mission.mission import build_mission
    from nica_mission.spec import load_spec

    out = {}
    for path in shipped_specs():
        name = load_spec(path).mission.name
        out[(name, "terrain")] = planned_mission(path, frame="terrain", autopilot="ardupilot")
        out[(name, "amsl")] = planned_mission(path, frame="amsl", autopilot="ardupilot")
        amsl = planned(path, frame="amsl", autopilot="ardupilot")
        out[(name, "relative")] = build_mission(replace(amsl, spec=amsl.spec.replace("output", frame="relative")))
    return out


class _Flight:
    """``nica-mission rehearse ARGS --connect`` run in the background against a SITL booted for it at ``home``
    (its own instance number, ports and folder: tests/sitl.py), so that the module's other tests run while it
    flies: the verdict is in the vehicle's simulated seconds, which the wall clock does not change.
    :meth:`result` waits for it (bounded); :meth:`stop` ends the command and the SITL by PID."""

    def __init__(self, home, args, folder, timeout_s: float):
        self.folder, self.deadline = folder, time.monotonic() + timeout_s
        self.sitl = sitl.start_arducopter(home)
        try:
            with open(folder / "stdout", "w") as out, open(folder / "stderr", "w") as err:
                self.process = subprocess.Popen(
                    [sys.executable, "-m", "nica_mission", "rehearse", *args, "--connect", self.sitl.url],
                    env={**os.environ, "PYTHONPATH": REPO}, stdout=out, stderr=err, stdin=subprocess.DEVNULL,
                    start_new_session=True)
        except BaseException:
            self.sitl.stop()
            raise

    def result(self) -> tuple[int, str, str]:
        """(exit code, stdout, stderr) once the flight has ended; a failure at its deadline."""
        try:
            code = self.process.wait(timeout=max(1.0, self.deadline - time.monotonic()))
        except subprocess.TimeoutExpired:
            pytest.fail(f"rehearse did not end within its time: {(self.folder / 'stderr').read_text()[-2000:]}")
        return code, (self.folder / "stdout").read_text(), (self.folder / "stderr").read_text()

    def stop(self) -> None:
        sitl.stop_process(self.process, 5.0)
        self.sitl.stop()


@pytest.fixture(scope="module", autouse=True)
def flights(tmp_path_factory, planned_mission, default_mission):
    """The module's two flights, started with the module and flown while its transfer tests run, each on its
    own SITL; the tests at the end of the module judge them. Stopped by PID whatever happens."""
    started = {}
    try:
        folder = tmp_path_factory.mktemp("terrain_frame_flight")
        started["terrain"] = _Flight(
            planned_mission(TERRAIN_FRAME_SPEC).home,
            [TERRAIN_FRAME_SPEC, "--speedup", "20", "-o", str(folder / "track.csv"), "--plot",
             str(folder / "profile.png"), "--json"], folder, timeout_s=900)
        folder = tmp_path_factory.mktemp("speed_probe")
        from nica_mission.formats import write_mission

        probe = _speed_probe(default_mission.home)
        write_mission(folder / "speed_probe.plan", probe)
        started["speeds"] = _Flight(
            probe.home, [str(folder / "speed_probe.plan"), "--dtm", DEFAULT_DTM, "--clearance", "0",
                         "-o", str(folder / "track.csv"), "--json"], folder, timeout_s=600)
        yield started
    finally:
        for flight in started.values():
            flight.stop()


def _names():
    return [os.path.splitext(os.path.basename(p))[0] for p in shipped_specs()]


def test_upload_right_after_boot_retries_no_space_and_answers_legacy_requests(arducopter_sitl):
    s = arducopter_sitl(DEFAULT_HOME)
    notes = []
    rep = upload(s.url, synthetic_mission(5), LinkOptions(no_space_retry_s=30.0), notify=notes.append)
    assert any("MAV_MISSION_NO_SPACE" in n and "retrying" in n for n in notes), notes
    assert "legacy MISSION_REQUEST" in rep.notes
    assert rep.verified, rep.differences
    assert rep.autopilot == "ardupilot" and len(rep.items) == 8


@pytest.mark.parametrize("frame", FRAMES)
@pytest.mark.parametrize("name", _names())
def test_every_shipped_mission_round_trips_through_the_vehicle(vehicle, shipped_missions, name, frame):
    mission = shipped_missions[(name, frame)]
    rep = upload(vehicle.url, mission, LinkOptions(), clear=True)
    assert rep.verified, rep.differences
    back = download(vehicle.url, LinkOptions())
    sent = mission.mission_items
    got = back.mission_items
    assert len(got) == len(sent)
    for a, b in zip(sent, got):
        assert (b.frame, b.command, b.x, b.y) == (a.frame, a.command, a.x, a.y)
        assert abs(b.z - a.z) < 0.0101  # AP_Mission stores whole centimetres
    # the vehicle's own home at seq 0: where it booted, not the plan's home
    assert abs(back.home[0] - DEFAULT_HOME[0]) < 1e-6 and abs(back.home[1] - DEFAULT_HOME[1]) < 1e-6


def _with_frame_2_commands(mission):
    """``mission`` with DO_ commands in MAV_FRAME_MISSION after the takeoff, their x/y plain numbers."""
    do = [
        # DO_CHANGE_SPEED: ground speed 9.5 m/s (ArduCopter takes param1 0/1, 2, 3)
        MissionItem(0, 2, 178, param1=1.0, param2=9.5, param3=-1.0),
        # DO_DIGICAM_CONTROL: AP_Mission keeps shooting_cmd = x, cmd_id = y (uint8 each)
        MissionItem(0, 2, 203, x=1, y=7),
        # NAV_SCRIPT_TIME: arg3 = x, arg4 = y (int16); 300 was refused while x/y were scaled by 1e7
        MissionItem(0, 2, 42702, param1=3.0, param2=10.0, x=300, y=-5),
    ]
    items = list(mission.items)
    return replace(mission, items=renumber(items[:2] + do + items[2:]))


def test_do_commands_in_frame_2_survive_the_round_trip(vehicle, default_mission, tmp_path):
    mission = _with_frame_2_commands(default_mission)
    rep = upload(vehicle.url, mission, LinkOptions(), clear=True)
    assert rep.verified, rep.differences
    back = download(vehicle.url, LinkOptions())
    got = {it.command: it for it in back.items if it.frame == 2}
    assert (got[203].x, got[203].y) == (1, 7)
    assert (got[42702].x, got[42702].y, got[42702].param1) == (300, -5, 3.0)
    speeds = [(it.param1, it.param2) for it in back.items if it.command == 178]
    assert (1.0, 9.5) in speeds and len(speeds) == 4   # ours and the mission's three
    # and through the files: the CLI's download writes plain numbers into a .plan, upload reads them back
    from nica_mission.formats import read_mission, write_mission

    plan = tmp_path / "with_do.plan"
    write_mission(plan, back)
    items = json.loads(plan.read_text())["mission"]["items"]
    cam = next(it for it in items if it["command"] == 203)
    assert cam["params"][4:6] == [1, 7]
    again = upload(vehicle.url, read_mission(plan), LinkOptions(), clear=True)
    assert again.verified, again.differences


def test_cli_upload_and_download_against_the_vehicle(vehicle, tmp_path):
    """The commands a user runs: plan (AMSL frame), upload with verification, download to .waypoints."""
    env = {**os.environ, "PYTHONPATH": REPO}
    out = tmp_path / "m.plan"
    run = lambda *a: subprocess.run([sys.executable, "-m", "nica_mission", *a], env=env, capture_output=True,  # noqa: E731
                                    text=True, timeout=120)
    r = run("plan", "--frame", "amsl", "-o", str(out))
    assert r.returncode == 0, r.stderr
    r = run("upload", str(out), "--connect", vehicle.url)
    assert r.returncode == 0, r.stderr
    from nica_mission.formats import read_mission

    n = len(read_mission(out).items)   # home, 3 DO_CHANGE_SPEED, the takeoff, waypoints and landing
    assert f"verified {n} items (item 0 is the vehicle's home)" in r.stdout
    wpl = tmp_path / "back.waypoints"
    r = run("download", "--connect", vehicle.url, "-o", str(wpl))
    assert r.returncode == 0, r.stderr
    assert wpl.read_text().startswith("QGC WPL 110\n")


def _cli(*args, timeout=180):
    env = {**os.environ, "PYTHONPATH": REPO}
    return subprocess.run([sys.executable, "-m", "nica_mission", *args], env=env, capture_output=True, text=True,
                          timeout=timeout)


def test_serve_terrain_alone_loads_the_default_mission(arducopter_sitl, default_mission, tmp_path):
    """serve-terrain on its own link asks for the terrain messages; nothing else asked for streams."""
    s = arducopter_sitl(default_mission.home)
    rep = upload(s.url, default_mission, LinkOptions(no_space_retry_s=30.0))
    assert rep.verified, rep.differences
    r = _cli("serve-terrain", "--connect", s.url, "--dtm", os.path.join(REPO, "dtm", "north_tehran_globe30s.tif"),
             "--timeout", "90")
    assert r.returncode == 0, r.stdout + r.stderr
    assert "nothing pending" in r.stdout and "asked with MAV_CMD_SET_MESSAGE_INTERVAL" in r.stdout
    assert "outside the DTM" not in r.stdout


def test_upload_serve_terrain_from_a_plan(arducopter_sitl, default_mission, tmp_path):
    from nica_mission.formats import write_mission

    s = arducopter_sitl(default_mission.home)
    plan = tmp_path / "north_tehran.plan"
    write_mission(plan, default_mission)
    r = _cli("upload", str(plan), "--connect", s.url, "--serve-terrain",
             os.path.join(REPO, "dtm", "north_tehran_globe30s.tif"), "--json")
    assert r.returncode == 0, r.stdout + r.stderr
    out = json.loads(r.stdout)
    assert out["verified"] and out["terrain"]["done"] and out["terrain"]["pending"] == 0
    assert out["terrain"]["loaded"] > 0 and out["terrain"]["nothing_pending_seconds"] < 60


# ----- rehearse: flights ---------------------------------------------------------------------------------------
def _speed_probe(home):
    """Takeoff to 120 m, a level leg, a steep descent, a landing, after DO_CHANGE_SPEED of each type: which
    ones ArduCopter honours (its defaults: WPNAV_SPEED 10, _UP 2.5, _DN 1.5 m/s)."""
    from nica_mission.mission import Mission, MissionItem, deg_e7, renumber

    lat, lon, alt = home
    at = lambda north_m, east_m: (deg_e7(lat + north_m / 111_320.0),  # noqa: E731
                                  deg_e7(lon + east_m / (111_320.0 * 0.8111)))
    items = [MissionItem(0, 0, 16, x=deg_e7(lat), y=deg_e7(lon), z=alt),
             MissionItem(0, 2, 178, param1=1.0, param2=7.0, param3=-1.0),     # ground speed
             MissionItem(0, 2, 178, param1=2.0, param2=3.5, param3=-1.0),     # climb
             MissionItem(0, 2, 178, param1=3.0, param2=2.0, param3=-1.0),     # descent
             MissionItem(0, 3, 22, param4=float("nan"), x=deg_e7(lat), y=deg_e7(lon), z=120.0),
             MissionItem(0, 3, 16, param4=float("nan"), x=at(-700, 0)[0], y=at(-700, 0)[1], z=120.0),   # level
             MissionItem(0, 3, 16, param4=float("nan"), x=at(-720, 0)[0], y=at(-720, 0)[1], z=40.0),    # down
             MissionItem(0, 3, 21, param4=float("nan"), x=at(-720, 0)[0], y=at(-720, 0)[1], z=0.0)]
    return Mission(items=renumber(items), home=home, name="speed_probe")


def test_arducopter_honours_do_change_speed_ground_climb_and_descent(flights):
    """Through ``rehearse FILE.plan --dtm --clearance`` (flown in the background, :func:`flights`): the track's
    CSV per mission item."""
    import csv

    import numpy as np

    flight = flights["speeds"]
    code, stdout, stderr = flight.result()
    assert code in (0, 1), stderr
    out = json.loads(stdout)
    assert out["completed"], out
    track = flight.folder / "track.csv"
    rows = list(csv.DictReader(track.open()))
    seq = np.array([int(x["seq"]) for x in rows])
    gs = np.array([float(x["ground_speed_mps"]) for x in rows])
    climb = np.array([float(x["climb_mps"]) for x in rows])
    assert np.median(gs[(seq == 5) & (gs > 1.0)]) == pytest.approx(7.0, abs=0.4)      # not WPNAV_SPEED 10
    assert out["climb_median_mps"] == pytest.approx(3.5, abs=0.3)                      # not WPNAV_SPEED_UP 2.5
    assert np.percentile(-climb[seq == 6], 75) == pytest.approx(2.0, abs=0.25)        # not WPNAV_SPEED_DN 1.5
    # NAV_LAND descends at LAND_SPEED_HIGH, which rehearse sets to the planned descent rate
    assert out["configured"] == {"LAND_SPEED_HIGH": 200.0}
    assert out["descent_median_mps"] == pytest.approx(2.0, abs=0.25)


@pytest.fixture(scope="module")
def terrain_frame_flight(flights):
    """``nica-mission rehearse missions/damavand.toml`` (terrain frame) at speed-up 20, flown once in the
    background (:func:`flights`): about 45 s of wall time (695 s planned, about 720 s flown).

    Damavand proves what the default mission's flight (about 4 minutes) would: it is a shipped terrain-frame
    ArduCopter mission, and the one where ArduCopter's terrain-following pace (flight/legs.py TerrainFollower)
    matters most: before the flight model had it, damavand flew +30 % over the plan and the default mission
    +17 % (issue 10's closing note). The default mission is flown, with every other shipped multirotor mission
    in both frames, by benchmarks/rehearse.py (the README's table)."""
    flight = flights["terrain"]
    code, stdout, stderr = flight.result()
    assert code in (0, 1), stderr
    return json.loads(stdout), code, flight.folder / "track.csv", flight.folder / "profile.png"


def test_rehearse_flies_a_terrain_frame_mission_clear_of_the_conservative_terrain(terrain_frame_flight):
    """Done-when of issues 9 and 10: 0 segments of the flown track below S_d over the conservative terrain."""
    out, code, track, png = terrain_frame_flight
    assert track.read_text().startswith("time_s,time_boot_ms,seq,") and png.read_bytes()[:4] == b"\x89PNG"
    assert out["completed"], out
    assert out["segments_below"] == 0 and out["min_flown_clearance_m"] >= out["clearance_limit_m"], out


def test_rehearse_sets_what_the_terrain_frame_plan_assumes_on_the_vehicle(terrain_frame_flight):
    """The parameters of ArduCopter's terrain-following pace and lag (flight/legs.py TerrainFollower), PSC_JERK_Z
    among them, and LAND_SPEED_HIGH: set on the SITL and read back (its PARAM_VALUE) at the plan's values."""
    from nica_mission.mission import assumed_parameters
    from nica_mission.spec import load_spec

    out, _, _, _ = terrain_frame_flight
    v = load_spec(TERRAIN_FRAME_SPEC).vehicle
    want = assumed_parameters("multirotor", "ardupilot", v.cruise_speed_mps, v.climb_rate_mps, v.descent_rate_mps,
                              "terrain")
    assert out["configured"] == {k: want[k] for k in ("LAND_SPEED_HIGH", "WPNAV_ACCEL_Z", "WPNAV_TER_MARGIN",
                                                      "TERRAIN_SPACING", "PSC_JERK_Z")}, out


def test_rehearse_flies_a_terrain_frame_mission_within_10_percent_of_the_planned_time(terrain_frame_flight):
    """Done-when of issue 10 in the terrain frame: the flight model's time, with ArduCopter's terrain-following
    pace (flight/legs.py TerrainFollower), is what the real autopilot flies, on the steepest shipped mission."""
    out, code, _, _ = terrain_frame_flight
    assert abs(out["time_error"]) <= 0.10, out
    assert code == 0
