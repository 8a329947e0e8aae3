"""Shared fixtures. Add yours; do not remove others'."""

from __future__ import annotations

import math
import os

import pytest

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
DEFAULT_SPEC = os.path.join(REPO, "missions", "north_tehran.toml")
DEFAULT_DTM = os.path.join(REPO, "dtm", "north_tehran_globe30s.tif")


# ----- suite's: the test processes (pytest-xdist; pyproject.toml's addopts run two) --------------------------
def pytest_configure(config):
    config.addinivalue_line("markers", "xdist_group(name): the tests of one group run in one test process")


#: seconds of the longest groups in one process (pytest --durations, 2-core machine): handed out first, so
#: that no long group starts last while the other process idles (a hint: a group not named is short)
GROUP_SECONDS = {"test_feasibility": 110, "test_validate_mutation": 80, "px4": 75, "test_sitl": 50,
                 "test_link_faults": 45, "test_link": 40, "test_follow_flyable": 32, "test_follow_routes": 30,
                 "test_sitl_fence": 20}


def _group(item) -> str:
    name = item.path.stem
    return "px4" if name.startswith("test_px4") else name


def pytest_collection_modifyitems(config, items):
    """Each module's tests run in one test process (``--dist loadgroup``), as under a plain ``pytest``: its
    module fixtures (one SITL, the flights it judges, test_feasibility's AMSL runs that its relative cases take)
    are made once. The PX4 modules share one group: every PX4 SITL talks to 127.0.0.1:14550, so they run one
    at a time anyway (tests/px4_sitl.py's lock), and in one process none waits for another's. In the test
    processes the longest groups come first (:data:`GROUP_SECONDS`; ``--no-loadscope-reorder`` keeps this
    order); a single process keeps the files' order."""
    for item in items:
        item.add_marker(pytest.mark.xdist_group(_group(item)))
    if hasattr(config, "workerinput"):
        order = {id(item): k for k, item in enumerate(items)}
        items.sort(key=lambda item: (-GROUP_SECONDS.get(_group(item), 0), order[id(item)]))


@pytest.fixture(scope="session")
def planned():
    """``planned(spec_path, **output)`` -> :class:`nica_mission.planner.PlanResult` of the spec with its
    ``[output]`` replaced by ``output`` (e.g. ``frame="amsl", autopilot="ardupilot"``), planned once per test
    session: the planner is deterministic for a seed (tests/test_plan_cli.py), a PlanResult is frozen, and the
    modules that need the same plan (SITL transfers, the mutation test, the PX4 rigs) share it.

    To keep the session's memory small, the plans of one spec share its terrain window (the one ``plan`` loads:
    planner.load_terrain_for, whatever the output frame), and a feasible result is kept without its
    ``problem`` (the optimizer's working arrays: 35 MB for n44w072), which only an infeasible one needs."""
    from dataclasses import replace

    from nica_mission.planner import load_terrain_for, plan
    from nica_mission.spec import load_spec

    cache, terrains = {}, {}

    def get(spec_path: str, **output):
        spec = load_spec(spec_path)
        if output:
            spec = spec.replace("output", **output)
        path = os.path.abspath(spec_path)
        key = (path, spec.output.frame, spec.output.autopilot)
        if key not in cache:
            if path not in terrains:
                terrains[path] = load_terrain_for(spec)
            result = plan(spec, terrains[path])
            cache[key] = replace(result, problem=None) if result.feasible else result
        return cache[key]

    return get


@pytest.fixture(scope="session")
def planned_mission(planned):
    """``planned_mission(spec_path, **output)`` -> ``build_mission(planned(spec_path, **output))``, converted once
    per test session: the conversion is deterministic and a Mission is frozen (a terrain-frame conversion of
    north Tehran takes about 1 s, and five modules take that mission)."""
    from nica_mission.mission import build_mission

    cache = {}

    def get(spec_path: str, **output):
        result = planned(spec_path, **output)
        key = id(result)   # planned keeps every result for the session, so an id is never reused
        if key not in cache:
            cache[key] = build_mission(result)
        return cache[key]

    return get


@pytest.fixture
def random_start(monkeypatch):
    """Plans in this test start from the optimizers' random population alone, without the planner's
    terrain-aware seed route (PlanningProblem.initial_points): with it 2 generations of 10 countries already
    clear the Presidential Range, and the tests of infeasible plans need a short run that does not."""
    from nica_mission.planner import PlanningProblem

    monkeypatch.setattr(PlanningProblem, "seed_fraction", 0.0)


@pytest.fixture(scope="session")
def default_mission(planned_mission):
    """The shipped north Tehran mission, planned once per test session (about 1.5 s)."""
    return planned_mission(DEFAULT_SPEC)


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
    """The shipped single-mission specs (a network spec is plan-batch's input, not a mission)."""
    import tomllib

    paths = sorted(os.path.join(MISSIONS, f) for f in os.listdir(MISSIONS) if f.endswith(".toml"))
    out = []
    for p in paths:
        with open(p, "rb") as fh:
            if "network" not in tomllib.load(fh):
                out.append(p)
    return out


# ----- MAVLink test rigs (127.0.0.1 only; every fixture stops what it starts) -------------------------------
def free_udp_port() -> int:
    import socket

    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class MissionServer:
    """mavsdk 4's MissionRawServer playing the vehicle on ``udpin://127.0.0.1:port`` (MAVLINK.md)."""

    def __init__(self, port: int | None = None, system_id: int = 1):
        from mavsdk import ComponentType, Configuration, Mavsdk, log_subscribe
        from mavsdk.plugins.mission_raw_server import MissionRawServer

        # MAVSDK's console log stays out of the test output unless NICA_MAVSDK_LOG=1
        show = os.environ.get("NICA_MAVSDK_LOG") == "1"
        log_subscribe(lambda *a: not show)
        self.port = port or free_udp_port()
        cfg = Configuration.create_with_component_type(ComponentType.AUTOPILOT)
        if system_id != 1:
            cfg.system_id = system_id
        self.mavsdk = Mavsdk(cfg)
        result = self.mavsdk.add_any_connection(f"udpin://127.0.0.1:{self.port}")
        if int(result) != 0:
            raise RuntimeError(f"MissionRawServer: cannot listen on {self.port}: {result!r}")
        self.server = MissionRawServer(self.mavsdk.server_component())
        self.missions = []   # (result, [items]) for each incoming mission
        self.clears = 0
        self._cond = __import__("threading").Condition()
        self.server.subscribe_incoming_mission(self._incoming)
        self.server.subscribe_clear_all(self._clear)

    def _incoming(self, result, plan, _user):
        with self._cond:
            self.missions.append((result, list(plan.mission_items)))
            self._cond.notify_all()

    def _clear(self, _data, _user):
        with self._cond:
            self.clears += 1
            self._cond.notify_all()

    def wait_clears(self, n: int, timeout_s: float = 5.0) -> bool:
        """Whether ``n`` clears arrived within ``timeout_s``: MAVSDK acknowledges MISSION_CLEAR_ALL on the wire
        before its callback reaches Python (another thread), so the count can lag the GCS's answer."""
        with self._cond:
            return self._cond.wait_for(lambda: self.clears >= n, timeout_s)

    def wait_missions(self, n: int, timeout_s: float = 5.0) -> bool:
        with self._cond:
            return self._cond.wait_for(lambda: len(self.missions) >= n, timeout_s)

    @property
    def url(self) -> str:
        """Where a GCS sends to reach this vehicle (pymavlink syntax)."""
        return f"udpout:127.0.0.1:{self.port}"

    def close(self):
        self.mavsdk.destroy()


@pytest.fixture
def mission_server():
    srv = MissionServer()
    yield srv
    srv.close()


class LossyRelay:
    """A UDP relay between a GCS and a vehicle that drops a fraction of datagrams each way (seeded).

    The GCS sends to ``127.0.0.1:port``; datagrams go on to ``127.0.0.1:vehicle_port``, and the vehicle's
    answers come back to the GCS's last address.
    """

    def __init__(self, vehicle_port: int, drop: float = 0.2, seed: int = 0):
        import random
        import selectors
        import socket
        import threading

        self.drop = drop
        self.rng = random.Random(seed)
        self.gcs_side = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.gcs_side.bind(("127.0.0.1", 0))
        self.port = self.gcs_side.getsockname()[1]
        self.vehicle_side = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.vehicle_side.bind(("127.0.0.1", 0))
        self.vehicle_addr = ("127.0.0.1", vehicle_port)
        self.gcs_addr = None
        self.passed = {"up": 0, "down": 0}
        self.dropped = {"up": 0, "down": 0}
        self._stop = threading.Event()
        self._sel = selectors.DefaultSelector()
        self._sel.register(self.gcs_side, selectors.EVENT_READ, "up")
        self._sel.register(self.vehicle_side, selectors.EVENT_READ, "down")
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _run(self):
        while not self._stop.is_set():
            for key, _ in self._sel.select(timeout=0.05):
                sock, way = key.fileobj, key.data
                try:
                    data, addr = sock.recvfrom(65535)
                except OSError:
                    continue
                if way == "up":
                    self.gcs_addr = addr
                lost = self.rng.random() < self.drop
                (self.dropped if lost else self.passed)[way] += 1
                if lost:
                    continue
                try:
                    if way == "up":
                        self.vehicle_side.sendto(data, self.vehicle_addr)
                    elif self.gcs_addr is not None:
                        self.gcs_side.sendto(data, self.gcs_addr)
                except OSError:
                    pass

    @property
    def url(self) -> str:
        return f"udpout:127.0.0.1:{self.port}"

    def close(self):
        self._stop.set()
        self._thread.join(timeout=2)
        self._sel.close()
        self.gcs_side.close()
        self.vehicle_side.close()


def set_mavsdk_timeout(mavsdk_instance, seconds: float) -> None:
    """MAVSDK's mission-transfer timeout (``Mavsdk::set_timeout_s``; mavsdk 4's Python API does not wrap it)."""
    import ctypes

    lib = mavsdk_instance._lib
    lib.mavsdk_set_timeout_s.argtypes = [ctypes.c_void_p, ctypes.c_double]
    lib.mavsdk_set_timeout_s.restype = None
    lib.mavsdk_set_timeout_s(mavsdk_instance._handle, float(seconds))


class FakeVehicle:
    """A small pymavlink vehicle on ``udpin:127.0.0.1:port`` for error injection (the happy paths use
    :class:`MissionServer`). It heartbeats, stores uploads and serves downloads.

    ``on_count(n, attempt) -> MAV_MISSION_RESULT | None``: an error ACK to answer MISSION_COUNT with (None:
    accept); ``legacy_requests``: ask with MISSION_REQUEST as ArduPilot SITL does; ``stored(item) -> item``:
    what the vehicle gives back on download (e.g. ArduPilot's normalisations); ``home``: item 0 on download.
    """

    def __init__(self, *, autopilot=3, system=1, on_count=None, legacy_requests=False, stored=None, home=None,
                 signing_key=None):
        import os
        import threading

        os.environ["MAVLINK20"] = "1"
        from pymavlink import mavutil

        mavutil.set_dialect("ardupilotmega")
        self.port = free_udp_port()
        self.conn = mavutil.mavlink_connection(f"udpin:127.0.0.1:{self.port}", source_system=system,
                                               source_component=1, dialect="ardupilotmega")
        if signing_key is not None:
            self.conn.setup_signing(signing_key, sign_outgoing=True)
        self.autopilot, self.system = autopilot, system
        self.on_count = on_count or (lambda n, attempt: None)
        self.legacy = legacy_requests
        self.stored = stored or (lambda it: it)
        self.home = home
        self.items = []
        self.counts = 0
        self.received = []         # every message type received, in order
        self.signed = []           # for each message received: was it signed
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    @property
    def url(self):
        return f"udpout:127.0.0.1:{self.port}"

    def _run(self):
        import time

        from pymavlink import mavutil

        mav = self.conn.mav
        last_hb = 0.0
        upload = None  # [count, next_seq, items]
        while not self._stop.is_set():
            now = time.monotonic()
            if now - last_hb > 0.5:  # pymavlink's udpin sends only to peers it has heard from
                mav.heartbeat_send(mavutil.mavlink.MAV_TYPE_QUADROTOR, self.autopilot, 0, 0, 4)
                last_hb = now
            msg = self.conn.recv_match(blocking=True, timeout=0.05)
            if msg is None or msg.get_type() == "BAD_DATA":
                continue
            self.received.append(msg.get_type())
            self.signed.append(bool(getattr(msg, "_signed", False)))
            t = msg.get_type()
            src = (msg.get_srcSystem(), msg.get_srcComponent())
            if getattr(msg, "target_system", self.system) not in (0, self.system):
                continue
            if t == "MISSION_COUNT":
                self.counts += 1
                err = self.on_count(msg.count, self.counts)
                if err is not None:
                    mav.mission_ack_send(*src, err, msg.mission_type)
                    continue
                upload = [msg.count, 0, []]
                self._request(0, src)
            elif t == "MISSION_ITEM_INT" and upload is not None:
                if msg.seq != upload[1]:
                    mav.mission_ack_send(*src, mavutil.mavlink.MAV_MISSION_INVALID_SEQUENCE, 0)
                    continue
                upload[2].append(msg)
                upload[1] += 1
                if upload[1] == upload[0]:
                    self.items = upload[2]
                    upload = None
                    mav.mission_ack_send(*src, 0, 0)
                else:
                    self._request(upload[1], src)
            elif t == "MISSION_REQUEST_LIST":
                mav.mission_count_send(*src, len(self.items), 0)
            elif t == "MISSION_REQUEST_INT":
                it = self._as_item(msg.seq)
                mav.mission_item_int_send(*src, it.seq, it.frame, it.command, 0, it.autocontinue, it.param1,
                                          it.param2, it.param3, it.param4, it.x, it.y, it.z, 0)
            elif t == "MISSION_CLEAR_ALL":
                self.items = []
                mav.mission_ack_send(*src, 0, 0)

    def _request(self, seq, src):
        if self.legacy:
            self.conn.mav.mission_request_send(*src, seq, 0)
        else:
            self.conn.mav.mission_request_int_send(*src, seq, 0)

    def _as_item(self, seq):
        from nica_mission.mission import MissionItem

        m = self.items[seq]
        it = MissionItem(m.seq, m.frame, m.command, m.current, m.autocontinue, m.param1, m.param2, m.param3,
                         m.param4, m.x, m.y, m.z, m.mission_type)
        if seq == 0 and self.home is not None:
            return self.home
        return self.stored(it)

    def close(self):
        self._stop.set()
        self._thread.join(timeout=2)
        self.conn.close()


@pytest.fixture
def fake_vehicle():
    """``fake_vehicle(**kwargs)`` -> a started :class:`FakeVehicle`, closed at the end of the test."""
    made = []

    def make(**kwargs):
        v = FakeVehicle(**kwargs)
        made.append(v)
        return v

    yield make
    for v in made:
        v.close()


# ----- sitl's: the real ArduCopter SITL (tests/sitl.py) ------------------------------------------------------
@pytest.fixture
def arducopter_sitl():
    """``arducopter_sitl(home, speedup=20)`` -> a booted :class:`sitl.ArduCopterSitl`, stopped by its PID after
    the test whatever happens; the test is skipped where the binary is absent."""
    import sitl

    if sitl.arducopter_binary() is None:
        pytest.skip(sitl.MISSING)
    started = []

    def start(home, **kwargs):
        s = sitl.start_arducopter(home, **kwargs)
        started.append(s)
        return s

    try:
        yield start
    finally:
        for s in started:
            s.stop()
