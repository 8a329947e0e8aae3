"""MAVLink's numbers and what they mean for a flight: frames, commands, autopilots, vehicle types.

Every number comes from pymavlink's generated tables (ArduPilot's dialect, a superset of common.xml), never
typed by hand. What this module adds is the *flight semantics* of each command (does it move the vehicle,
how, or is it something this model cannot follow), and the autopilot rules a mission writer and a verifier
must respect (MAVLINK.md, checked against the autopilots named there).
"""

from __future__ import annotations

from dataclasses import dataclass

from pymavlink.dialects.v20 import ardupilotmega as _m

from .errors import MissionError

# ----- frames -----------------------------------------------------------------------------------------------
MAV_FRAME_GLOBAL = _m.MAV_FRAME_GLOBAL
MAV_FRAME_MISSION = _m.MAV_FRAME_MISSION
MAV_FRAME_GLOBAL_RELATIVE_ALT = _m.MAV_FRAME_GLOBAL_RELATIVE_ALT
MAV_FRAME_GLOBAL_TERRAIN_ALT = _m.MAV_FRAME_GLOBAL_TERRAIN_ALT

#: the altitude references a plan is written in, by the name specs and flags use
FRAME_CODES = {"amsl": MAV_FRAME_GLOBAL, "relative": MAV_FRAME_GLOBAL_RELATIVE_ALT,
               "terrain": MAV_FRAME_GLOBAL_TERRAIN_ALT}
FRAME_NAMES = {v: k for k, v in FRAME_CODES.items()}
#: every global frame -> its altitude reference; the superseded _INT twins mean the same (MAVLINK.md)
FRAME_KIND = {**FRAME_NAMES, _m.MAV_FRAME_GLOBAL_INT: "amsl", _m.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT: "relative",
              _m.MAV_FRAME_GLOBAL_TERRAIN_ALT_INT: "terrain"}
#: the frames a mission item may use: the global ones and MAV_FRAME_MISSION (commands with no position)
ITEM_FRAMES = {code: _m.enums["MAV_FRAME"][code].name.replace("MAV_FRAME_", "")
               for code in (*sorted(FRAME_KIND), MAV_FRAME_MISSION)}


def frame_label(code: int) -> str:
    return ITEM_FRAMES.get(code, str(code))


# ----- commands ---------------------------------------------------------------------------------------------
def _cmds(*names: str) -> frozenset[int]:
    return frozenset(getattr(_m, "MAV_CMD_" + n) for n in names)


MAV_CMD_NAV_WAYPOINT = _m.MAV_CMD_NAV_WAYPOINT
MAV_CMD_NAV_LAND = _m.MAV_CMD_NAV_LAND
MAV_CMD_NAV_TAKEOFF = _m.MAV_CMD_NAV_TAKEOFF
MAV_CMD_NAV_RETURN_TO_LAUNCH = _m.MAV_CMD_NAV_RETURN_TO_LAUNCH
MAV_CMD_NAV_LOITER_TURNS = _m.MAV_CMD_NAV_LOITER_TURNS
MAV_CMD_NAV_LOITER_TIME = _m.MAV_CMD_NAV_LOITER_TIME
MAV_CMD_NAV_LOITER_TO_ALT = _m.MAV_CMD_NAV_LOITER_TO_ALT
MAV_CMD_NAV_PAYLOAD_PLACE = _m.MAV_CMD_NAV_PAYLOAD_PLACE
MAV_CMD_NAV_SPLINE_WAYPOINT = _m.MAV_CMD_NAV_SPLINE_WAYPOINT
MAV_CMD_DO_JUMP = _m.MAV_CMD_DO_JUMP
MAV_CMD_DO_CHANGE_SPEED = _m.MAV_CMD_DO_CHANGE_SPEED

# DO_CHANGE_SPEED param1: ArduCopter's mode_auto do_change_speed takes 0/1 (horizontal), 2 (climb) and 3
# (descent); ArduPlane and PX4 take the horizontal ones.
SPEED_TYPE_AIRSPEED = _m.SPEED_TYPE_AIRSPEED
SPEED_TYPE_GROUNDSPEED = _m.SPEED_TYPE_GROUNDSPEED
SPEED_TYPE_CLIMB = _m.SPEED_TYPE_CLIMB_SPEED
SPEED_TYPE_DESCENT = _m.SPEED_TYPE_DESCENT_SPEED

TAKEOFFS = _cmds("NAV_TAKEOFF", "NAV_VTOL_TAKEOFF")
LANDINGS = _cmds("NAV_LAND", "NAV_VTOL_LAND")
LOITERS = _cmds("NAV_LOITER_UNLIM", "NAV_LOITER_TURNS", "NAV_LOITER_TIME", "NAV_LOITER_TO_ALT")
#: commands the vehicle flies to: x/y are its position, z its altitude in the item's frame
POSITIONED = frozenset({MAV_CMD_NAV_WAYPOINT, *LOITERS, *TAKEOFFS, *LANDINGS, MAV_CMD_NAV_PAYLOAD_PLACE})
#: commands that leave the flight path alone: waits, camera and gimbal, servos and relays, ROI, markers,
#: engine and limits settings (ArduCopter's mode_auto runs them without moving the vehicle)
STILL = _cmds(
    "NAV_DELAY", "CONDITION_DELAY", "CONDITION_CHANGE_ALT", "CONDITION_DISTANCE", "CONDITION_YAW",
    "NAV_ROI", "DO_SET_RELAY", "DO_REPEAT_RELAY", "DO_SET_SERVO", "DO_REPEAT_SERVO", "DO_SET_ACTUATOR",
    "DO_LAND_START", "DO_SET_ROI_LOCATION", "DO_SET_ROI_WPNEXT_OFFSET", "DO_SET_ROI_NONE", "DO_CONTROL_VIDEO",
    "DO_SET_ROI", "DO_DIGICAM_CONFIGURE", "DO_DIGICAM_CONTROL", "DO_MOUNT_CONFIGURE", "DO_MOUNT_CONTROL",
    "DO_SET_CAM_TRIGG_DIST", "DO_FENCE_ENABLE", "DO_INVERTED_FLIGHT", "DO_SET_ROI_SYSID",
    "DO_GRIPPER", "DO_AUTOTUNE_ENABLE", "DO_SET_CAM_TRIGG_INTERVAL", "DO_MOUNT_CONTROL_QUAT",
    "DO_GUIDED_MASTER", "DO_GUIDED_LIMITS", "DO_ENGINE_CONTROL", "SET_CAMERA_MODE", "DO_TRIGGER_CONTROL",
    "LOGGING_START", "LOGGING_STOP", "DO_VTOL_TRANSITION",
    "DO_GIMBAL_MANAGER_PITCHYAW", "DO_GIMBAL_MANAGER_CONFIGURE", "IMAGE_START_CAPTURE", "IMAGE_STOP_CAPTURE",
    "VIDEO_START_CAPTURE", "VIDEO_STOP_CAPTURE", "DO_WINCH", "DO_SEND_SCRIPT_MESSAGE", "DO_SPRAYER",
    "JUMP_TAG", "SET_CAMERA_ZOOM", "SET_CAMERA_FOCUS", "DO_SET_RESUME_REPEAT_DIST",
    "DO_AUX_FUNCTION", "CAMERA_TRACK_POINT", "CAMERA_TRACK_RECTANGLE", "CAMERA_STOP_TRACKING",
)
#: commands that move the vehicle along a path this model does not follow, and why
UNSUPPORTED = {
    _m.MAV_CMD_NAV_RETURN_TO_LAUNCH: "RTL flies home at the autopilot's RTL altitude parameter, which the plan "
                                     "does not hold",
    _m.MAV_CMD_NAV_SPLINE_WAYPOINT: "a spline waypoint's curve is not a straight leg",
    _m.MAV_CMD_NAV_CONTINUE_AND_CHANGE_ALT: "NAV_CONTINUE_AND_CHANGE_ALT flies on an unmodelled heading",
    _m.MAV_CMD_DO_SET_HOME: "DO_SET_HOME moves the reference of relative altitudes",
    _m.MAV_CMD_DO_CHANGE_ALTITUDE: "DO_CHANGE_ALTITUDE changes the altitude outside the items",
    _m.MAV_CMD_DO_REPOSITION: "DO_REPOSITION moves the vehicle outside the items",
    _m.MAV_CMD_NAV_GUIDED_ENABLE: "NAV_GUIDED_ENABLE hands the path to an external controller",
    _m.MAV_CMD_DO_SET_MODE: "DO_SET_MODE may leave the mission",
}
_COMMANDS = {k: v.name.replace("MAV_CMD_", "") for k, v in _m.enums["MAV_CMD"].items()
             if not v.name.endswith("ENUM_END")}


def command_name(cmd: int) -> str | None:
    """MAVLink's name of a command (without ``MAV_CMD_``), or None if MAVLink defines no such command."""
    return _COMMANDS.get(cmd)


def has_location(cmd: int) -> bool:
    """Whether the command's x/y are a latitude and longitude (MAVLink's ``hasLocation``)."""
    entry = _m.enums["MAV_CMD"].get(cmd)
    return bool(entry is not None and getattr(entry, "has_location", False))


# ----- autopilots and vehicles ------------------------------------------------------------------------------
MAV_AUTOPILOT_GENERIC = _m.MAV_AUTOPILOT_GENERIC
MAV_AUTOPILOT_ARDUPILOTMEGA = _m.MAV_AUTOPILOT_ARDUPILOTMEGA
MAV_AUTOPILOT_PX4 = _m.MAV_AUTOPILOT_PX4
AUTOPILOT_CODES = {"ardupilot": MAV_AUTOPILOT_ARDUPILOTMEGA, "px4": MAV_AUTOPILOT_PX4}
AUTOPILOT_NAMES = {**{v: k for k, v in AUTOPILOT_CODES.items()}, MAV_AUTOPILOT_GENERIC: "generic"}
VEHICLE_CODES = {"fixed_wing": _m.MAV_TYPE_FIXED_WING, "multirotor": _m.MAV_TYPE_QUADROTOR}
VEHICLE_NAMES = {v: k for k, v in VEHICLE_CODES.items()}


@dataclass(frozen=True)
class AutopilotRules:
    """How an autopilot stores and flies a mission (MAVLINK.md; the README says which were checked on a SITL)."""

    name: str
    label: str                 # how messages name it
    home_item: bool            # seq 0 is the vehicle's home (whatever is uploaded there is replaced)
    terrain_frame: bool        # accepts MAV_FRAME_GLOBAL_TERRAIN_ALT items
    takeoff_moves: bool        # after the vertical climb, flies level to NAV_TAKEOFF's own position
    zero_alt_holds: bool       # a waypoint / loiter altitude of 0 means "hold the current altitude"
    takeoff_required: bool     # a multirotor on the ground needs NAV_TAKEOFF first
    vertical_speed_types: bool  # DO_CHANGE_SPEED types 2 / 3 set the climb / descent rate (else: horizontal)
    land_final_m: float        # the last metres of a landing are flown at ``land_final_mps``
    land_final_mps: float


AUTOPILOTS = {
    # ArduCopter: mode_auto.cpp (takeoff at the current position, alt 0 = hold, "Missing Takeoff Cmd"),
    # LAND_ALT_LOW 10 m and LAND_SPEED 0.5 m/s defaults.
    "ardupilot": AutopilotRules("ardupilot", "ArduPilot", home_item=True, terrain_frame=True, takeoff_moves=False,
                                zero_alt_holds=True, takeoff_required=True, vertical_speed_types=True,
                                land_final_m=10.0,
                                land_final_mps=0.5),
    # PX4: navigator takes off at home and then flies to the takeoff position; every DO_CHANGE_SPEED sets the
    # horizontal speed whatever its type (measured on PX4 1.15 SITL); MPC_LAND_ALT2 5 m at MPC_LAND_SPEED 0.7 m/s.
    "px4": AutopilotRules("px4", "PX4", home_item=False, terrain_frame=False, takeoff_moves=True, zero_alt_holds=False,
                          takeoff_required=False, vertical_speed_types=False, land_final_m=5.0, land_final_mps=0.7),
    "generic": AutopilotRules("generic", "the autopilot", home_item=False, terrain_frame=True, takeoff_moves=True,
                              zero_alt_holds=False, takeoff_required=False, vertical_speed_types=True,
                              land_final_m=0.0,
                              land_final_mps=1.0),
}


def rules_for(autopilot: str) -> AutopilotRules:
    return AUTOPILOTS.get(autopilot, AUTOPILOTS["generic"])


def frame_refusal(autopilot: str) -> str:
    """The one sentence that says an autopilot refuses terrain-frame items."""
    return f"{rules_for(autopilot).label} rejects terrain-frame items (MAV_MISSION_UNSUPPORTED_FRAME)"


def check_frame(autopilot: str, frame: str) -> None:
    """Refuse a plan frame the autopilot cannot take, naming the flag that fixes it."""
    if frame == "terrain" and not rules_for(autopilot).terrain_frame:
        raise MissionError(f"{frame_refusal(autopilot)}: use --frame amsl (or relative)")
