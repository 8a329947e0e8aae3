"""The planned flight time of a mission, from its items and the speeds it sets.

:func:`planned_flight_time_s` is the one place ``rehearse`` gets the figure it compares the flown time with:
the flight model's (:func:`nica_mission.flight.checks.flight_time_s`, the same figure ``plan`` and
``validate`` print), over the path the vehicle flies, with the mission's own DO_CHANGE_SPEED items (speed
types 0/1 horizontal, 2 climb, 3 descent), else the vehicle's defaults given by the caller. ArduCopter's
terrain-frame legs are timed at its terrain-following pace there (:class:`..flight.legs.TerrainFollower`).
"""

from __future__ import annotations

from dataclasses import dataclass



@dataclass(frozen=True)
class Speeds:
    """Horizontal speed, climb and descent rates in m/s."""

    horizontal_mps: float
    climb_mps: float
    descent_mps: float


def mission_speeds(mission, default: Speeds) -> Speeds:
    """The speeds in force once all the mission's DO_CHANGE_SPEED items have run, read by the flight model's
    rule for the mission's autopilot."""
    from ..flight.model import changed_speeds
    from ..mavlink import MAV_CMD_DO_CHANGE_SPEED, rules_for

    rules = rules_for(mission.autopilot)
    speeds = (default.horizontal_mps, default.climb_mps, default.descent_mps)
    for it in mission.mission_items:
        if it.command == MAV_CMD_DO_CHANGE_SPEED:
            speeds = changed_speeds(speeds, it, rules)
    return Speeds(*speeds)


def planned_flight_time_s(mission, terrain, default: Speeds) -> float:
    """Seconds from the start of the takeoff to the touchdown (module docstring), speed changes in order."""
    from ..flight.checks import flight_time_s
    from ..flight.model import fly

    flown = fly(mission, terrain, defaults=(default.horizontal_mps, default.climb_mps, default.descent_mps))
    return flight_time_s(flown, terrain)
