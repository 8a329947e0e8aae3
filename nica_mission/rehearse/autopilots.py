"""What ``rehearse`` needs to know per autopilot: is it a simulator, how to speed it up, how to fly AUTO.

An adapter implements :class:`SimulatorAutopilot`; :data:`ADAPTERS` maps the autopilot name the link resolves
("ardupilot", "px4") to it (PX4 SITL with SIH: :mod:`.px4`). Everything else in a rehearsal (upload, terrain, the track, the report) is shared.

ArduPilot (measured on ArduCopter 4.7 SITL, ../shared/sitl/README.md)
--------------------------------------------------------------------
* A SITL build has the ``SIM_*`` parameters (SITL/SITL.cpp); a real vehicle does not answer a read of
  ``SIM_SPEEDUP``. ``SIM_SPEEDUP`` sets how many times faster than the wall clock it runs.
* Flying AUTO from the ground: ``AUTO_OPTIONS`` = 3 (bit 0 allow arming in AUTO, bit 1 take off without
  raising the throttle), then mode AUTO (custom mode 3, MAV_CMD_DO_SET_MODE) and arm
  (MAV_CMD_COMPONENT_ARM_DISARM); arming fails while pre-arm checks fail (EKF, GPS, terrain), so it is retried.
* Its default speeds, where a mission sets none: WPNAV_SPEED, WPNAV_SPEED_UP, WPNAV_SPEED_DN (cm/s).
* It asks the ground station for terrain (TERRAIN_REQUEST) and, with ``SIM_TERRAIN`` 1, simulates its ground
  from the terrain it was given.
"""

from __future__ import annotations

import time
from typing import Protocol

from ..errors import LinkError
from ..link.commands import MAV_RESULT_ACCEPTED, command, get_param, result_text, set_param
from ..mission import ARDUPILOT_NOT_SET_BY_MISSIONS
from .planned import Speeds

MAV_CMD_DO_SET_MODE = 176
MAV_CMD_COMPONENT_ARM_DISARM = 400
MAV_MODE_FLAG_CUSTOM_MODE_ENABLED = 1
MAV_MODE_FLAG_SAFETY_ARMED = 128


class NotASimulator(LinkError):
    """The vehicle is not a simulator: rehearse refuses to fly it."""


class SimulatorAutopilot(Protocol):
    name: str
    serves_terrain: bool   # the autopilot asks the ground station for terrain (TERRAIN_REQUEST)

    def check_simulator(self, link, vehicle) -> None:
        """Raise :class:`NotASimulator` (saying why) unless the vehicle is a simulator."""

    def set_speedup(self, link, vehicle, speedup: float) -> float:
        """Run the simulation ``speedup`` times faster than the wall clock; return the factor in force."""

    def speedup(self, link, vehicle) -> float:
        """The simulation's current speed-up factor."""

    def default_speeds(self, link, vehicle) -> Speeds:
        """The horizontal, climb and descent speeds the vehicle flies where the mission sets none."""

    def configure(self, link, vehicle, params: dict) -> dict:
        """Of the parameters the plan assumes (:func:`nica_mission.mission.assumed_parameters`), set those no
        mission item can set (the mission's DO_CHANGE_SPEED sets the rest); return what was set."""

    def start_auto(self, link, vehicle, timeout_s: float, on_other=None) -> None:
        """Arm in AUTO so that the mission starts from the ground; raise LinkError after ``timeout_s``."""

    def armed(self, heartbeat) -> bool:
        """Whether a HEARTBEAT says the vehicle is armed."""


def arm_in_mode(link, vehicle, mode_params: tuple, mode_name: str, timeout_s: float, on_other=None) -> None:
    """MAV_CMD_DO_SET_MODE with ``mode_params``, then arm; both retried each second until ``timeout_s``
    (pre-arm checks pass within seconds of simulated time after boot)."""
    deadline = time.monotonic() + timeout_s
    since = time.monotonic()
    last = None
    while time.monotonic() < deadline:
        mode = command(link, vehicle, MAV_CMD_DO_SET_MODE, *mode_params, on_other=on_other)
        if mode == MAV_RESULT_ACCEPTED:
            arm = command(link, vehicle, MAV_CMD_COMPONENT_ARM_DISARM, 1, on_other=on_other)
            if arm == MAV_RESULT_ACCEPTED:
                return
            last = f"arming: {result_text(arm)}"
        else:
            last = f"mode {mode_name}: {result_text(mode)}"
        time.sleep(1.0)
    raise LinkError(f"system {vehicle.system} would not arm in {mode_name} within {timeout_s:g} s ({last})"
                    f"{link.vehicle_says(since)}")


class ArduPilotSitl:
    """ArduPilot SITL (see the module docstring)."""

    name = "ardupilot"
    serves_terrain = True
    AUTO_MODE = 3

    def check_simulator(self, link, vehicle) -> None:
        if get_param(link, vehicle, "SIM_SPEEDUP") is None:
            raise NotASimulator(f"system {vehicle.system} has no SIM_ parameters (no answer for SIM_SPEEDUP): it "
                                "is not an ArduPilot SITL, and rehearse flies simulators only")

    def speedup(self, link, vehicle) -> float:
        value = get_param(link, vehicle, "SIM_SPEEDUP")
        return float(value) if value else 1.0

    def set_speedup(self, link, vehicle, speedup: float) -> float:
        got = set_param(link, vehicle, "SIM_SPEEDUP", speedup)
        if got is None:
            raise LinkError(f"system {vehicle.system} did not confirm SIM_SPEEDUP {speedup:g}")
        return got

    def default_speeds(self, link, vehicle) -> Speeds:
        values = {}
        for name, default in (("WPNAV_SPEED", 1000.0), ("WPNAV_SPEED_UP", 250.0), ("WPNAV_SPEED_DN", 150.0)):
            v = get_param(link, vehicle, name)
            values[name] = (v if v else default) / 100.0
        return Speeds(values["WPNAV_SPEED"], values["WPNAV_SPEED_UP"], values["WPNAV_SPEED_DN"])

    NOT_SET_BY_MISSIONS = ARDUPILOT_NOT_SET_BY_MISSIONS

    def configure(self, link, vehicle, params: dict) -> dict:
        params = {k: v for k, v in params.items() if k in self.NOT_SET_BY_MISSIONS}
        for name, value in params.items():
            got = set_param(link, vehicle, name, value)
            if got is None or abs(got - value) > 1e-3 * max(1.0, abs(value)):
                raise LinkError(f"system {vehicle.system} did not take {name} {value:g} (it reports {got})")
        return params

    def start_auto(self, link, vehicle, timeout_s: float, on_other=None) -> None:
        if set_param(link, vehicle, "AUTO_OPTIONS", 3) != 3:
            raise LinkError(f"system {vehicle.system} did not take AUTO_OPTIONS 3 (arm in AUTO, take off "
                            "without throttle)")
        arm_in_mode(link, vehicle, (MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, self.AUTO_MODE), "AUTO", timeout_s, on_other)

    def armed(self, heartbeat) -> bool:
        return bool(heartbeat.base_mode & MAV_MODE_FLAG_SAFETY_ARMED)


from .px4 import Px4Sih  # noqa: E402  (it takes NotASimulator and the command numbers from above)

ADAPTERS: dict[str, type] = {"ardupilot": ArduPilotSitl, "px4": Px4Sih}


def adapter_for(autopilot: str) -> SimulatorAutopilot:
    try:
        return ADAPTERS[autopilot]()
    except KeyError:
        raise LinkError(f"rehearse cannot fly a {autopilot} vehicle (it knows {', '.join(ADAPTERS)})") from None
