"""Rehearse a mission on a simulator: the real autopilot flies the real mission over the real terrain.

:func:`rehearse` connects to a simulated vehicle (an autopilot adapter, :mod:`.autopilots`, checks that it is
one and knows how to fly AUTO), uploads and verifies the mission, serves terrain from the DTM until nothing is
pending, arms in AUTO, records the flown track until the vehicle disarms after landing (answering terrain
requests meanwhile), and returns a :class:`Rehearsal`: completed or not, flown against planned time
(:func:`.planned.planned_flight_time_s`), the speeds held, and the flown clearance over the conservative
terrain (:mod:`.track`). A rehearsal passes when the mission completed, no en-route segment is below the
clearance limit and the flown time is within ``time_tolerance`` of the planned one.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

from ..errors import LinkError
from ..link import LinkOptions, PymavlinkSession, UploadReport, Vehicle, resolve_autopilot, upload
from ..link.commands import MAV_RESULT_ACCEPTED, set_message_interval
from ..link.terrain_server import TerrainServer, TerrainStats, serve_terrain
from ..mavlink import FRAME_KIND, MAV_CMD_NAV_LAND, MAV_CMD_NAV_TAKEOFF
from ..mission import assumed_parameters
from .autopilots import ADAPTERS, NotASimulator, SimulatorAutopilot, adapter_for
from .planned import Speeds, mission_speeds, planned_flight_time_s
from .track import Track, TrackFigures, figures

__all__ = ["ADAPTERS", "NotASimulator", "Rehearsal", "SimulatorAutopilot", "rehearse"]

MSG_ID_GLOBAL_POSITION_INT = 33
MSG_ID_MISSION_CURRENT = 42
HOME_TOLERANCE_M = 50.0


@dataclass
class Rehearsal:
    """What a rehearsal measured (times in simulated seconds)."""

    vehicle: Vehicle
    autopilot: str
    upload: UploadReport
    terrain: TerrainStats | None
    speedup: float
    planned_speeds: Speeds
    planned_time_s: float
    clearance_limit_m: float
    completed: bool
    flown_time_s: float
    track: Track
    figures: TrackFigures
    start_ms: int
    takeoff_seq: int
    land_seq: int
    wall_s: float
    time_tolerance: float = 0.10
    notes: list = field(default_factory=list)
    configured: dict = field(default_factory=dict)   # vehicle parameters rehearse set

    @property
    def time_error(self) -> float:
        """(flown - planned) / planned."""
        return (self.flown_time_s - self.planned_time_s) / self.planned_time_s if self.planned_time_s else math.nan

    @property
    def within_time(self) -> bool:
        return abs(self.time_error) <= self.time_tolerance

    @property
    def safe(self) -> bool:
        return self.completed and self.figures.below == 0 and math.isfinite(self.figures.min_clearance_m)

    @property
    def passed(self) -> bool:
        return self.safe and self.within_time


def _seq_of(items, command: int, last: bool = False) -> int:
    seqs = [it.seq for it in items if it.command == command]
    if not seqs:
        raise LinkError(f"the mission has no {'NAV_LAND' if command == MAV_CMD_NAV_LAND else 'NAV_TAKEOFF'}: "
                        "rehearse flies missions from a takeoff to a landing")
    return seqs[-1] if last else seqs[0]


def _distance_m(terrain, a, b) -> float:
    """Horizontal distance between (lat, lon) points, in the terrain's local metric frame."""
    xa, ya = terrain.local_from_latlon(a[0], a[1])
    xb, yb = terrain.local_from_latlon(b[0], b[1])
    return float(math.hypot(float(xb) - float(xa), float(yb) - float(ya)))


def rehearse(url: str, mission, terrain, *, clearance_m: float, speedup: float | None = None,
             options: LinkOptions | None = None, position_rate_hz: float = 4.0, arm_timeout_s: float = 90.0,
             terrain_timeout_s: float = 120.0, time_tolerance: float = 0.10, notify=None,
             rates: Speeds | None = None) -> Rehearsal:
    """Fly ``mission`` on the simulator at ``url`` (module docstring). ``position_rate_hz`` is in simulated
    time. ``rates``: the plan's speeds where known (its spec), for what the mission sets no item for (PX4's
    climb and descent), instead of the vehicle's defaults. Raises :class:`NotASimulator` for a real vehicle
    and LinkError when it cannot get airborne."""
    options = options or LinkOptions(no_space_retry_s=30.0)
    notify = notify or (lambda text: None)
    t_wall = time.monotonic()
    for command in (MAV_CMD_NAV_TAKEOFF, MAV_CMD_NAV_LAND):   # refuse before connecting
        _seq_of(mission.items, command)
    with PymavlinkSession(url, options) as session:
        link, v = session.link, session.vehicle
        autopilot, _ = resolve_autopilot(v, options, mission)
        adapter = adapter_for(autopilot)
        adapter.check_simulator(link, v)
        factor = adapter.set_speedup(link, v, speedup) if speedup else adapter.speedup(link, v)
        defaults = rates or adapter.default_speeds(link, v)
        planned_speeds = mission_speeds(mission, defaults)
        planned_s = planned_flight_time_s(mission, terrain, defaults)
        terrain_frame = any(FRAME_KIND.get(it.frame) == "terrain" for it in mission.mission_items)
        params = assumed_parameters(mission.vehicle_type, autopilot, planned_speeds.horizontal_mps,
                                    planned_speeds.climb_mps, planned_speeds.descent_mps,
                                    "terrain" if terrain_frame else None)
        configured = adapter.configure(link, v, params)
        if configured:
            notify("set what the plan assumes and no mission item sets: "
                   + ", ".join(f"{k} {x:g}" for k, x in configured.items()))
        notify(f"system {v.system}: {autopilot} simulator at speed-up {factor:g}; planned flight time "
               f"{planned_s:,.0f} s")
        up = upload(None, mission, options, session=session, notify=notify)
        if not up.verified:
            raise LinkError(f"the vehicle's read-back differs from the upload: {'; '.join(up.differences[:3])}")
        # seq as the vehicle holds the items (ArduPilot: a home item at seq 0, added if the plan had none)
        takeoff_seq = _seq_of(up.items, MAV_CMD_NAV_TAKEOFF)
        land_seq = _seq_of(up.items, MAV_CMD_NAV_LAND, last=True)
        terrain_stats = None
        if adapter.serves_terrain:
            terrain_stats = serve_terrain(link, terrain, timeout_s=terrain_timeout_s, vehicle=v,
                                          request_rate_hz=50.0, fill_outside=True)
            notify(f"terrain: {terrain_stats.summary()}")
            if not terrain_stats.done:
                raise LinkError(f"the vehicle's terrain did not load: {terrain_stats.summary()}")
        for msg_id, rate in ((MSG_ID_GLOBAL_POSITION_INT, position_rate_hz), (MSG_ID_MISSION_CURRENT, 2.0)):
            if set_message_interval(link, v, msg_id, rate) != MAV_RESULT_ACCEPTED and \
                    msg_id not in getattr(adapter, "sent_unasked", ()):
                raise LinkError(f"system {v.system} refused MAV_CMD_SET_MESSAGE_INTERVAL for message {msg_id}")
        _check_position(link, v, mission.home, terrain)
        if hasattr(adapter, "check_home"):   # PX4 SIH: its flat ground must be at the home's height
            adapter.check_home(link, v, mission.home)
        server = TerrainServer(link, terrain, fill_outside=True) if adapter.serves_terrain else None
        flight = _Flight(adapter, server, land_seq)
        adapter.start_auto(link, v, arm_timeout_s, on_other=flight.take)
        flight.started = True
        notify("armed in AUTO: flying")
        deadline = time.monotonic() + (planned_s * 2.0 + 300.0) / max(factor, 0.1) + 60.0
        while not flight.disarmed and time.monotonic() < deadline:
            msg = link.recv(None, 0.5, system=v.system)
            if msg is not None:
                flight.take(msg)
        notes = [text for _, _, text in link.statustext[-10:]]
    track = Track.from_messages(flight.samples)
    if len(track) < 2:
        raise LinkError("no GLOBAL_POSITION_INT recorded during the flight")
    start_ms = int(track.time_boot_ms[0])
    end_ms = int(flight.end_ms or track.time_boot_ms[-1])
    last = (float(track.lat_deg[-1]), float(track.lon_deg[-1]))
    land = next(it for it in up.items if it.seq == land_seq)
    if hasattr(adapter, "touchdown_ms"):   # PX4 SIH: its flat ground is not the landing station's
        end_ms = adapter.touchdown_ms(track, land, land_seq, terrain, end_ms)
    landed_near = _distance_m(terrain, last, (land.lat_deg, land.lon_deg)) <= HOME_TOLERANCE_M
    completed = flight.disarmed and flight.current == land_seq and landed_near
    figs = figures(track, terrain, clearance_m=clearance_m, takeoff_seq=takeoff_seq, land_seq=land_seq,
                   start_ms=start_ms)
    return Rehearsal(v, autopilot, up, terrain_stats, factor, planned_speeds, planned_s, clearance_m, completed,
                     (end_ms - start_ms) / 1000.0, track, figs, start_ms, takeoff_seq, land_seq,
                     time.monotonic() - t_wall, time_tolerance, notes, configured)


def _check_position(link, vehicle, home, terrain, timeout_s: float = 30.0) -> None:
    """The simulated vehicle stands at the plan's home (else the takeoff is somewhere else)."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        msg = link.recv(("GLOBAL_POSITION_INT",), 1.0, system=vehicle.system)
        if msg is None or (msg.lat == 0 and msg.lon == 0):
            continue   # no position fix yet
        here = (msg.lat / 1e7, msg.lon / 1e7)
        off = _distance_m(terrain, here, home[:2])
        if off > HOME_TOLERANCE_M:
            raise LinkError(f"the simulator stands at {here[0]:.6f}, {here[1]:.6f}, {off:,.0f} m from the plan's "
                            f"home: start it there (ArduPilot SITL: --home {home[0]:.7f},{home[1]:.7f},"
                            f"{home[2]:.2f},0)")
        return
    raise LinkError(f"system {vehicle.system} reported no position within {timeout_s:g} s")


class _Flight:
    """The receive side of a flight: samples, the current item, armed state, in-flight terrain requests."""

    def __init__(self, adapter: SimulatorAutopilot, server: TerrainServer | None, land_seq: int):
        self.adapter, self.server, self.land_seq = adapter, server, land_seq
        self.samples: list = []
        self.current = 0
        self.started = False       # the arming command was accepted
        self.armed_seen = False
        self.disarmed = False
        self.end_ms: int | None = None
        self._last_ms: int | None = None

    def take(self, msg) -> None:
        kind = msg.get_type()
        if kind == "GLOBAL_POSITION_INT":
            self._last_ms = msg.time_boot_ms
            if self.started and not self.disarmed:
                self.samples.append((msg, self.current))
        elif kind == "MISSION_CURRENT":
            # once landing, stay there: ArduPilot resets its mission to the start when it disarms
            if self.current != self.land_seq:
                self.current = int(msg.seq)
        elif kind == "HEARTBEAT" and msg.autopilot != 8:
            armed = self.adapter.armed(msg)
            if armed and self.started:
                self.armed_seen = True
            elif self.armed_seen and not armed and not self.disarmed:
                self.disarmed = True
                self.end_ms = self._last_ms
        elif kind in ("TERRAIN_REQUEST", "TERRAIN_REPORT") and self.server is not None:
            self.server.handle(msg)
