"""The PX4 adapter of ``rehearse``: PX4 SITL with its SIH simulator, flown in AUTO.MISSION.

Measured on PX4 v1.15.4 SITL with SIH (../shared/sitl/px4, README "PX4 rules"):

* Simulator: SIH's parameters exist (SIH_LOC_LAT0/LON0 in degrees * 1e7, SIH_LOC_H0 metres AMSL: the home and
  the flat ground). A vehicle without them is not rehearsed.
* Speed-up: PX4_SIM_SPEED_FACTOR, fixed when PX4 starts (rcS scales its link-loss timeouts with it); there is
  no parameter to change it, so the factor in force is measured from the vehicle's clock (10 ran 9.2 times
  the wall clock on a loaded 2-core machine). PX4's mission-protocol timeouts run on that clock too: at 20 an
  upload was dropped ("Operation timeout").
* Speeds: every DO_CHANGE_SPEED sets the horizontal speed from param2 whatever its speed type, so a PX4 mission
  carries only that one (mission.speed_items); the climb, descent and takeoff rates are the parameters
  MPC_Z_V_AUTO_UP / MPC_Z_V_AUTO_DN / MPC_TKO_SPEED (3, 1.5, 1.5 m/s by default), capped by MPC_Z_VEL_MAX_UP /
  _DN and the horizontal speed by MPC_XY_VEL_MAX (12). :meth:`Px4Sih.configure` sets them; the caps first,
  since PX4's position controller constrains a rate above its cap back to the cap after the PARAM_VALUE echo.
  On a climbing leg PX4 keeps to the straight 3-D line and slows horizontally to hold its vertical limit, as
  the plan's time model does (trajectory.segment_times_s).
* SIH's quadrotor is held back by its linear drag SIH_KDV (1.0 N/(m/s) with 1 kg and 45 degrees tilt: about
  10 m/s was the most seen for any faster DO_CHANGE_SPEED); :meth:`Px4Sih.configure` lowers SIH_KDV so the
  plan's horizontal speed is reachable, and says so (14.9 m/s seen for 15 with SIH_KDV 0.5).
* Waypoints: where the next waypoint is at another altitude (beyond NAV_MC_ALT_RAD; TrajectoryConstraints
  ``altitude_stays_same``) PX4 slows to about 2 m/s at the waypoint and accelerates again (MPC_ACC_HOR 3 m/s^2,
  MPC_JERK_AUTO 4 m/s^3); at the same altitude it passes a 10 degree turn at about 6 m/s
  (sqrt(MPC_XY_TRAJ_P * MPC_ACC_HOR * NAV_ACC_RAD * tan(alpha / 2)), NAV_ACC_RAD 2 m). A terrain-following AMSL
  mission changes altitude at every waypoint, so each costs about 6 s more than the plan's constant-speed
  model: measured and reported, not tuned away.
* Flying: DO_SET_MODE with PX4's custom main mode AUTO (4) and sub mode MISSION (4), then
  COMPONENT_ARM_DISARM; PX4 refuses to arm for the first seconds after boot ("Arming denied: Resolve system
  health failures first"), so both are retried. The vehicle takes off as the mission starts, lands at NAV_LAND
  and disarms itself ("Disarmed by landing").
* SIH's ground is flat at the home's height: over a landing station higher than home the simulated vehicle
  descends on through where the real ground is, so the flight ends (:meth:`Px4Sih.touchdown_ms`) where it
  reaches the landing station's terrain height during NAV_LAND.
"""

from __future__ import annotations

import math
import time

from ..errors import LinkError
from ..link.commands import get_param, set_param
from .autopilots import MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, MAV_MODE_FLAG_SAFETY_ARMED, NotASimulator, arm_in_mode
from .planned import Speeds

PX4_MAIN_MODE_AUTO, PX4_SUB_MODE_AUTO_MISSION = 4, 4
GRAVITY_MPS2 = 9.80665
HOME_ALT_TOLERANCE_M = 2.0


class Px4Sih:
    """PX4 SITL with SIH (see the module docstring)."""

    name = "px4"
    serves_terrain = False   # PX4 flies AMSL and relative frames only; SIH's ground is flat
    # MAV_CMD_SET_MESSAGE_INTERVAL for MISSION_CURRENT is answered MAV_RESULT_FAILED: PX4's mission manager
    # sends it by itself (about once a simulated second), as it does HOME_POSITION.
    sent_unasked = frozenset({42})

    def check_simulator(self, link, vehicle) -> None:
        if get_param(link, vehicle, "SIH_LOC_H0") is None:
            raise NotASimulator(f"system {vehicle.system} has no SIH_ parameters (no answer for SIH_LOC_H0): it "
                                "is not PX4 SITL with SIH, and rehearse flies simulators only")

    def check_home(self, link, vehicle, home) -> None:
        """SIH's ground must be at the plan's home height: relative altitudes and the takeoff depend on it."""
        h0 = get_param(link, vehicle, "SIH_LOC_H0")
        if h0 is None or abs(h0 - home[2]) > HOME_ALT_TOLERANCE_M:
            raise LinkError(f"the simulator's ground is at SIH_LOC_H0 = {h0} m but the plan's home is at "
                            f"{home[2]:.2f} m AMSL: set SIH_LOC_H0 {home[2]:.2f} (PARAM_SET) and restart PX4 with "
                            "the same working folder")

    def speedup(self, link, vehicle, window_s: float = 2.0) -> float:
        """The factor in force, from the vehicle's clock against the wall clock over ``window_s``."""
        # any stamped message (PX4 streams LOCAL_POSITION_NED and others from boot on; GLOBAL_POSITION_INT waits
        # for a position fix)
        first = last = None
        deadline = time.monotonic() + window_s
        while (left := deadline - time.monotonic()) > 0:
            msg = link.recv(None, left, system=vehicle.system)
            stamp = getattr(msg, "time_boot_ms", None)
            if stamp is not None and (last is None or stamp >= last[1]):
                now = (time.monotonic(), stamp)
                first = first or now
                last = now
        if first is None or last[0] - first[0] < 0.5 * window_s:
            raise LinkError(f"system {vehicle.system} sent too few stamped messages to measure its speed-up")
        return round((last[1] - first[1]) / 1000.0 / (last[0] - first[0]), 1)

    def set_speedup(self, link, vehicle, speedup: float) -> float:
        factor = self.speedup(link, vehicle)
        if not 0.5 * speedup <= factor <= 1.5 * speedup:
            raise LinkError(f"PX4 SITL's speed-up is fixed when it starts (PX4_SIM_SPEED_FACTOR): this one runs "
                            f"{factor:g} times the wall clock, not {speedup:g}; restart it with "
                            f"PX4_SIM_SPEED_FACTOR={speedup:g}")
        return factor

    def default_speeds(self, link, vehicle) -> Speeds:
        values = {}
        for name, default in (("MPC_XY_CRUISE", 5.0), ("MPC_Z_V_AUTO_UP", 3.0), ("MPC_Z_V_AUTO_DN", 1.5)):
            v = get_param(link, vehicle, name)
            values[name] = v if v else default
        return Speeds(values["MPC_XY_CRUISE"], values["MPC_Z_V_AUTO_UP"], values["MPC_Z_V_AUTO_DN"])

    def configure(self, link, vehicle, params: dict) -> dict:
        """The vertical rates (no PX4 mission item sets them), their caps, the takeoff rate, and SIH's drag when
        it keeps the quadrotor below the planned speed; MPC_XY_CRUISE is the mission's DO_CHANGE_SPEED's."""
        cruise, climb, descent = params["MPC_XY_CRUISE"], params["MPC_Z_V_AUTO_UP"], params["MPC_Z_V_AUTO_DN"]
        wanted = {}
        for cap, rate in (("MPC_Z_VEL_MAX_UP", climb), ("MPC_Z_VEL_MAX_DN", descent), ("MPC_XY_VEL_MAX", cruise)):
            now = get_param(link, vehicle, cap)
            if now is not None and now < rate:
                wanted[cap] = rate
        wanted.update({"MPC_Z_V_AUTO_UP": climb, "MPC_Z_V_AUTO_DN": descent, "MPC_TKO_SPEED": climb})
        mass, kdv, tilt = (get_param(link, vehicle, n) for n in ("SIH_MASS", "SIH_KDV", "MPC_TILTMAX_AIR"))
        if None not in (mass, kdv, tilt) and kdv > 0:
            # level flight at full tilt: the drag kdv * v balances mass * g * tan(tilt); keep 30 % in hand
            push = mass * GRAVITY_MPS2 * math.tan(math.radians(tilt))
            if push / kdv < 1.3 * cruise:
                wanted["SIH_KDV"] = round(push / (1.3 * cruise), 3)
        changed = {}
        for name, value in wanted.items():
            now = get_param(link, vehicle, name)
            if now is not None and abs(now - value) <= 1e-4 * max(1.0, abs(value)):
                continue
            got = set_param(link, vehicle, name, value)
            if got is None or abs(got - value) > 1e-4 * max(1.0, abs(value)):
                raise LinkError(f"system {vehicle.system} did not take {name} {value:g} (it reports {got})")
            changed[name] = value
        time.sleep(1.5)   # the controllers apply (and may constrain) new values on their next update
        for name, value in changed.items():
            got = get_param(link, vehicle, name)
            if got is None or abs(got - value) > 1e-4 * max(1.0, abs(value)):
                raise LinkError(f"system {vehicle.system} holds {name} {got} after it was set to {value:g}"
                                f"{link.vehicle_says(time.monotonic() - 10)}")
        return changed

    def start_auto(self, link, vehicle, timeout_s: float, on_other=None) -> None:
        arm_in_mode(link, vehicle, (MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, PX4_MAIN_MODE_AUTO, PX4_SUB_MODE_AUTO_MISSION),
                    "AUTO.MISSION", timeout_s, on_other)

    def armed(self, heartbeat) -> bool:
        return bool(heartbeat.base_mode & MAV_MODE_FLAG_SAFETY_ARMED)

    def touchdown_ms(self, track, land_item, land_seq: int, terrain, end_ms: int) -> int:
        """When the vehicle, landing, reached the landing station's terrain height (else ``end_ms``)."""
        ground = float(terrain.height_at_latlon(land_item.lat_deg, land_item.lon_deg))
        at = (track.seq == land_seq) & (track.alt_amsl_m <= ground + 0.5)
        idx = at.nonzero()[0]
        return int(track.time_boot_ms[idx[0]]) if idx.size else end_ms
