"""Fly an uploaded mission on PX4 SITL (SIH) in AUTO.MISSION and record where the simulated vehicle went.

The PX4 side of a rehearsal: the mission is already on the vehicle (:func:`nica_mission.link.upload`); this
module checks that the vehicle is a simulator at the plan's home, configures it to fly the plan's vertical
rates, flies the mission and returns its track. Measured on PX4 v1.15.4 SITL with SIH (README "PX4 rules"):

* Simulator: SIH's parameters exist (SIH_LOC_LAT0/LON0 in degrees * 1e7, SIH_LOC_H0 metres AMSL: the flat
  ground and the home). A vehicle without them is not rehearsed.
* Speeds: every DO_CHANGE_SPEED sets the horizontal cruise speed from param2 whatever its speed type (1, 2
  or 3), so a mission carries only the horizontal one; climb, descent and takeoff rates are the parameters
  MPC_Z_V_AUTO_UP / MPC_Z_V_AUTO_DN / MPC_TKO_SPEED (3, 1.5, 1.5 m/s by default; the takeoff was seen at 3),
  capped by MPC_Z_VEL_MAX_UP / _DN, and the horizontal speed by MPC_XY_VEL_MAX (12). :func:`configure` sets
  them to the plan's vehicle. On a climbing leg PX4 keeps to the straight 3-D line and slows horizontally to
  hold its vertical limit, as the plan's time model does (trajectory.segment_times_s).
* SIH's quadrotor is held back by its linear drag SIH_KDV (1.0 N/(m/s) with 1 kg and 45 degrees tilt: about
  10 m/s seen for any faster DO_CHANGE_SPEED); :func:`configure` lowers SIH_KDV so that the plan's cruise
  speed is reachable, and says so. SIH takes it at run time (14.9 m/s seen for 15 after SIH_KDV 0.5).
* Waypoints: where the next waypoint is at another altitude (beyond NAV_MC_ALT_RAD; TrajectoryConstraints
  ``altitude_stays_same``) PX4 slows to about 2 m/s at the waypoint and accelerates again (MPC_ACC_HOR
  3 m/s^2, MPC_JERK_AUTO 4 m/s^3); at the same altitude it passes a 10 degree turn at 6 m/s, which is
  sqrt(MPC_XY_TRAJ_P * MPC_ACC_HOR * NAV_ACC_RAD * tan(alpha / 2)) with NAV_ACC_RAD 2 m. A terrain-following
  AMSL mission changes altitude at every waypoint, so each costs about 6 s more than the plan's
  constant-speed model; that is measured and reported, not tuned away.
* Flying: DO_SET_MODE with PX4's custom mode AUTO (4) / MISSION (4), then COMPONENT_ARM_DISARM; PX4 refuses to
  arm for a few seconds after boot ("Resolve system health failures first") and the arm is retried. The
  vehicle takes off as the mission starts, lands at NAV_LAND and disarms itself ("Disarmed by landing").
* Time: SITL runs on a lockstep clock (PX4_SIM_SPEED_FACTOR, fixed at start; 10 ran 9.2x the wall clock on
  a loaded 2-core machine); every time here is the vehicle's (GLOBAL_POSITION_INT.time_boot_ms). PX4's
  mission-protocol timeouts run on that clock too: at 20x an upload was dropped ("Operation timeout").
"""

from __future__ import annotations

import math
import struct
import time
from dataclasses import dataclass, field

import numpy as np

from .errors import LinkError

MAV_CMD_DO_SET_MODE = 176
MAV_CMD_COMPONENT_ARM_DISARM = 400
MAV_CMD_SET_MESSAGE_INTERVAL = 511
MAV_MODE_FLAG_CUSTOM_MODE_ENABLED = 1
MAV_MODE_FLAG_SAFETY_ARMED = 128
PX4_MAIN_MODE_AUTO, PX4_SUB_MODE_AUTO_MISSION = 4, 4
PX4_AUTO_MISSION = (PX4_MAIN_MODE_AUTO << 16) | (PX4_SUB_MODE_AUTO_MISSION << 24)  # HEARTBEAT.custom_mode
MAV_PARAM_TYPE_INT32, MAV_PARAM_TYPE_REAL32 = 6, 9
LANDED_ON_GROUND, LANDED_IN_AIR, LANDED_TAKEOFF, LANDED_LANDING = 1, 2, 3, 4
MSG_GLOBAL_POSITION_INT, MSG_MISSION_CURRENT, MSG_EXTENDED_SYS_STATE = 33, 42, 245
GRAVITY = 9.80665


@dataclass(frozen=True)
class SihHome:
    """Where SIH puts the vehicle: its home and flat ground."""

    lat_deg: float
    lon_deg: float
    alt_amsl_m: float


@dataclass
class Track:
    """The flown mission: samples in vehicle time, and when it took off and landed."""

    t_s: np.ndarray
    lat_deg: np.ndarray
    lon_deg: np.ndarray
    alt_amsl_m: np.ndarray
    seq: np.ndarray              # the mission item PX4 was flying to at each sample
    takeoff_s: float | None
    touchdown_s: float | None
    completed: bool              # reached NAV_LAND, landed and disarmed
    notes: list = field(default_factory=list)

    @property
    def flown_s(self) -> float | None:
        if self.takeoff_s is None or self.touchdown_s is None:
            return None
        return self.touchdown_s - self.takeoff_s


class Px4Vehicle:
    """Commands and parameters of one PX4 over an open :class:`~nica_mission.link.MavlinkConnection`."""

    def __init__(self, link, system: int, component: int, *, answer_timeout_s: float = 3.0):
        self.link, self.system, self.component = link, system, component
        self.answer_timeout_s = answer_timeout_s

    def _recv(self, types, timeout_s):
        return self.link.recv(types, timeout_s, system=self.system)

    def param(self, name: str) -> float | None:
        """A parameter's value (INT32 ones decoded from PX4's byte-wise encoding), or None if it has none."""
        for _ in range(3):
            self.link.send(self.link.mav.param_request_read_encode(self.system, self.component, name.encode(), -1))
            deadline = time.monotonic() + self.answer_timeout_s / 3
            while (left := deadline - time.monotonic()) > 0:
                msg = self._recv(("PARAM_VALUE",), left)
                if msg is not None and msg.param_id == name:
                    return _param_value(msg)
        return None

    def set_param(self, name: str, value: float) -> None:
        """PARAM_SET of a REAL32 parameter, confirmed by the PARAM_VALUE echo."""
        for _ in range(3):
            self.link.send(self.link.mav.param_set_encode(self.system, self.component, name.encode(), float(value),
                                                          MAV_PARAM_TYPE_REAL32))
            deadline = time.monotonic() + self.answer_timeout_s / 3
            while (left := deadline - time.monotonic()) > 0:
                msg = self._recv(("PARAM_VALUE",), left)
                if msg is not None and msg.param_id == name and abs(msg.param_value - value) <= 1e-6 * max(1, abs(value)):
                    return
        raise LinkError(f"system {self.system} did not take {name} = {value:g}")

    def command(self, command: int, *params: float) -> int | None:
        """COMMAND_LONG; the COMMAND_ACK result, or None when none came."""
        p = [float(v) for v in params] + [0.0] * (7 - len(params))
        self.link.send(self.link.mav.command_long_encode(self.system, self.component, command, 0, *p))
        deadline = time.monotonic() + self.answer_timeout_s
        while (left := deadline - time.monotonic()) > 0:
            msg = self._recv(("COMMAND_ACK",), left)
            if msg is not None and msg.command == command:
                return int(msg.result)
        return None

    def stream(self, message_id: int, rate_hz: float) -> None:
        self.command(MAV_CMD_SET_MESSAGE_INTERVAL, message_id, 1e6 / rate_hz)


def _param_value(msg) -> float:
    if msg.param_type == MAV_PARAM_TYPE_INT32:  # PX4 sends integers byte-wise in the float field
        return float(struct.unpack("<i", struct.pack("<f", msg.param_value))[0])
    return float(msg.param_value)


def sih_home(vehicle: Px4Vehicle) -> SihHome:
    """SIH's home, or LinkError when the vehicle has no SIH parameters (it is not PX4's simulator)."""
    values = [vehicle.param(n) for n in ("SIH_LOC_LAT0", "SIH_LOC_LON0", "SIH_LOC_H0")]
    if any(v is None for v in values):
        raise LinkError(f"system {vehicle.system} has no SIH_LOC_* parameters: it is not PX4 SITL with SIH, and "
                        "rehearse flies simulators only")
    return SihHome(values[0] / 1e7, values[1] / 1e7, values[2])


def check_home(home: SihHome, plan_home, *, horizontal_m: float = 5.0, vertical_m: float = 1.0) -> None:
    """The simulator must start where the plan does (relative altitudes and the takeoff depend on it)."""
    lat, lon, alt = plan_home
    north = (home.lat_deg - lat) * 111_320.0
    east = (home.lon_deg - lon) * 111_320.0 * math.cos(math.radians(lat))
    if math.hypot(north, east) > horizontal_m or abs(home.alt_amsl_m - alt) > vertical_m:
        raise LinkError(f"the simulator's home is {home.lat_deg:.7f}, {home.lon_deg:.7f}, {home.alt_amsl_m:.2f} m "
                        f"(SIH_LOC_LAT0/LON0/H0) but the plan's is {lat:.7f}, {lon:.7f}, {alt:.2f} m: start "
                        "PX4 with PX4_HOME_LAT/LON and SIH_LOC_H0 at the plan's home")


def configure(vehicle: Px4Vehicle, *, cruise_speed_mps: float, climb_rate_mps: float,
              descent_rate_mps: float, settle_s: float = 1.5) -> list[str]:
    """Set the simulated vehicle to the plan's rates (module docstring); returns what was changed."""
    notes = []

    def setting(name, value, why):
        old = vehicle.param(name)
        if old is None:
            raise LinkError(f"system {vehicle.system} has no parameter {name}")
        if abs(old - value) > 1e-6:
            vehicle.set_param(name, value)
            notes.append(f"{name} {old:g} -> {value:g} ({why})")

    # Caps first: PX4's position controller constrains a rate above its cap back to the cap afterwards
    # ("Ascent speed has been constrained by max speed"), even once the PARAM_VALUE echo said otherwise.
    for name, rate in (("MPC_Z_VEL_MAX_UP", climb_rate_mps), ("MPC_Z_VEL_MAX_DN", descent_rate_mps),
                       ("MPC_XY_VEL_MAX", cruise_speed_mps)):
        cap = vehicle.param(name)
        if cap is not None and cap < rate:
            setting(name, rate, "its cap was below the plan's rate")
    rates = {"MPC_Z_V_AUTO_UP": (climb_rate_mps, "the plan's climb rate"),
             "MPC_Z_V_AUTO_DN": (descent_rate_mps, "the plan's descent rate"),
             "MPC_TKO_SPEED": (climb_rate_mps, "the plan's takeoff at its climb rate")}
    for name, (value, why) in rates.items():
        setting(name, value, why)
    mass, kdv, tilt = (vehicle.param(n) for n in ("SIH_MASS", "SIH_KDV", "MPC_TILTMAX_AIR"))
    if None not in (mass, kdv, tilt) and kdv > 0:
        # level flight at full tilt: drag kdv * v balances mass * g * tan(tilt); keep 30 % in hand
        top = mass * GRAVITY * math.tan(math.radians(tilt)) / kdv
        if top < 1.3 * cruise_speed_mps:
            setting("SIH_KDV", round(mass * GRAVITY * math.tan(math.radians(tilt)) / (1.3 * cruise_speed_mps), 3),
                    f"SIH's drag held its quadrotor to {top:.1f} m/s, below the plan's {cruise_speed_mps:g} m/s")
    time.sleep(settle_s)  # the controller applies (and may constrain) new values on its next update
    for name, (value, _) in rates.items():
        now = vehicle.param(name)
        if now is None or abs(now - value) > 1e-4:
            raise LinkError(f"system {vehicle.system} holds {name} = {now} after it was set to {value:g}"
                            f"{vehicle.link.vehicle_says(time.monotonic() - 10)}")
    return notes


def fly(vehicle: Px4Vehicle, *, land_seq: int, timeout_s: float, sample_hz: float = 5.0,
        arm_timeout_s: float = 60.0) -> Track:
    """AUTO.MISSION, arm, and record until the vehicle has landed and disarmed (or ``timeout_s`` wall time)."""
    v = vehicle
    for mid, hz in ((MSG_GLOBAL_POSITION_INT, sample_hz), (MSG_MISSION_CURRENT, 2.0), (MSG_EXTENDED_SYS_STATE, 2.0)):
        v.stream(mid, hz)
    result = v.command(MAV_CMD_DO_SET_MODE, MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, PX4_MAIN_MODE_AUTO,
                       PX4_SUB_MODE_AUTO_MISSION)
    if result != 0:
        raise LinkError(f"system {v.system} refused AUTO.MISSION (COMMAND_ACK result {result})"
                        f"{v.link.vehicle_says(time.monotonic() - 5)}")
    _arm(v, arm_timeout_s)
    samples, seq, landed_state = [], -1, None
    takeoff = touchdown = None
    reached_land = was_armed = disarmed = False
    t_last = None
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline and not disarmed:
        msg = v._recv(("GLOBAL_POSITION_INT", "MISSION_CURRENT", "EXTENDED_SYS_STATE", "HEARTBEAT"), 1.0)
        if msg is None:
            continue
        kind = msg.get_type()
        if kind == "GLOBAL_POSITION_INT":
            t_last = msg.time_boot_ms / 1e3
            samples.append((t_last, msg.lat / 1e7, msg.lon / 1e7, msg.alt / 1e3, seq))
        elif kind == "MISSION_CURRENT":
            seq = int(msg.seq)
            reached_land |= seq >= land_seq
        elif kind == "EXTENDED_SYS_STATE" and msg.landed_state != landed_state:
            if takeoff is None and msg.landed_state in (LANDED_TAKEOFF, LANDED_IN_AIR):
                takeoff = t_last
            if takeoff is not None and msg.landed_state == LANDED_ON_GROUND:
                touchdown = t_last
            landed_state = msg.landed_state
        elif kind == "HEARTBEAT" and msg.get_srcComponent() == v.component:
            armed = bool(msg.base_mode & MAV_MODE_FLAG_SAFETY_ARMED)
            was_armed |= armed
            disarmed = was_armed and not armed
    if not samples:
        raise LinkError(f"system {v.system} sent no GLOBAL_POSITION_INT while flying")
    a = np.array(samples, dtype=float)
    completed = bool(reached_land and disarmed and touchdown is not None)
    notes = [] if completed else [f"not completed within {timeout_s:g} s (reached NAV_LAND: {reached_land}, "
                                  f"landed: {touchdown is not None}, disarmed: {disarmed})"]
    return Track(a[:, 0], a[:, 1], a[:, 2], a[:, 3], a[:, 4].astype(int), takeoff, touchdown, completed, notes)


def _arm(v: Px4Vehicle, timeout_s: float) -> None:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        v.link.send(v.link.mav.command_long_encode(v.system, v.component, MAV_CMD_COMPONENT_ARM_DISARM, 0,
                                                   1, 0, 0, 0, 0, 0, 0))
        until = time.monotonic() + 1.0
        while (left := until - time.monotonic()) > 0:
            msg = v._recv(("HEARTBEAT",), left)
            if msg is not None and msg.get_srcComponent() == v.component and \
                    msg.base_mode & MAV_MODE_FLAG_SAFETY_ARMED:
                return
    raise LinkError(f"system {v.system} did not arm within {timeout_s:g} s{v.link.vehicle_says(deadline - timeout_s)}")


@dataclass(frozen=True)
class Rehearsal:
    """A flown mission against its plan: clearance over the conservative terrain and time."""

    completed: bool
    samples: int                 # cruise samples checked (between NAV_TAKEOFF and NAV_LAND)
    samples_below: int           # of those, legs to the next sample below ``clearance_m``
    min_clearance_m: float
    clearance_m: float
    flown_s: float | None        # takeoff to touchdown at the landing station's ground height
    planned_s: float
    flown_to_sih_ground_s: float | None   # takeoff to touchdown on SIH's flat ground (at the home's height)

    @property
    def time_error(self) -> float | None:
        return None if self.flown_s is None else self.flown_s / self.planned_s - 1.0


def rehearsal(track: Track, terrain, *, clearance_m: float, planned_s: float, takeoff_seq: int,
              land_seq: int, landing_ground_m: float) -> Rehearsal:
    """Judge ``track``: every straight piece between consecutive samples flown while PX4 was between its takeoff
    and its landing item, against the conservative terrain (:func:`nica_mission.flight.legs.evaluate`).

    SIH's ground is flat at the home's height, so over a landing station higher than home the simulated
    vehicle descends on through where the real ground is: the flight ends, as the plan's does, where it
    reaches ``landing_ground_m`` (the landing station's terrain) during NAV_LAND, else at SIH's touchdown.
    """
    landing = np.flatnonzero((track.seq >= land_seq) & (track.alt_amsl_m <= landing_ground_m + 0.5))
    flown = track.flown_s
    if track.takeoff_s is not None and landing.size:
        flown = float(track.t_s[landing[0]]) - track.takeoff_s
    cruise = (track.seq > takeoff_seq) & (track.seq < land_seq)
    idx = np.flatnonzero(cruise[:-1] & cruise[1:])
    from .flight.legs import Legs, evaluate

    # main replaced Terrain.leg_clearance by the flight model's exact leg evaluation (as rehearse/track.py)
    lat, lon, alt = track.lat_deg, track.lon_deg, track.alt_amsl_m
    clear = evaluate(terrain, Legs(lat[idx], lon[idx], alt[idx], lat[idx + 1], lon[idx + 1], alt[idx + 1],
                                   np.zeros(idx.size, bool))).clearance_m
    return Rehearsal(track.completed, int(idx.size), int(np.sum(clear < clearance_m)),
                     float(clear.min()) if idx.size else math.inf, clearance_m, flown, planned_s, track.flown_s)
