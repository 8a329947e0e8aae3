"""The summary's "assumes" line says which of the speeds the plan stands for the mission sets and which the
vehicle must already hold: the mission's DO_CHANGE_SPEED sets a PX4 multirotor's ground speed only (PX4 1.15
takes speed types 0 and 1), so its vertical rates must be set on the vehicle; an ArduCopter AMSL mission sets
all three."""

from nica_mission.cli.summary import format_summary
from nica_mission.mission import assumed_parameters, speed_items
from nica_mission.mavlink import MAV_CMD_DO_CHANGE_SPEED


def _assumes(autopilot: str, frame: str = "amsl") -> str:
    params = assumed_parameters("multirotor", autopilot, 11.0, 5.0, 3.0, frame=frame)
    line = [x for x in format_summary({"vehicle_parameters": params}).splitlines() if "assumes" in x]
    assert len(line) == 1
    return line[0]


def test_px4_vertical_rates_are_named_as_set_on_the_vehicle():
    kinds = {int(it.param1) for it in speed_items("multirotor", "px4", 11.0, 5.0, 3.0)
             if it.command == MAV_CMD_DO_CHANGE_SPEED}
    assert kinds == {1}                       # the ground speed alone
    text = _assumes("px4")
    assert text.endswith("MPC_Z_V_AUTO_UP, MPC_Z_V_AUTO_DN, which no mission item sets, must be set on the vehicle)")
    assert "MPC_XY_CRUISE, " not in text.split("and ", 1)[1]


def test_arducopter_amsl_mission_sets_all_its_speeds():
    assert len(speed_items("multirotor", "ardupilot", 11.0, 5.0, 3.0)) == 3
    text = _assumes("ardupilot")
    assert "LAND_SPEED_HIGH, which no mission item sets, must be set on the vehicle" in text
    assert "WPNAV_SPEED_UP," not in text.split("and ", 1)[1]
