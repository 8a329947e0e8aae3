"""The planned flight time of a mission, from its items and the speeds it sets.

:func:`planned_flight_time_s` is the one place ``rehearse`` gets the figure it compares the flown time with:
the flight model's (:func:`nica_mission.flight.checks.flight_time_s`, the same figure ``plan`` and
``validate`` print), over the path the vehicle flies, with the mission's own DO_CHANGE_SPEED items (speed
types 0/1 horizontal, 2 climb, 3 descent), else the vehicle's defaults given by the caller.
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
    """The speeds in force once all the mission's DO_CHANGE_SPEED items have run, as the flight model reads
    them for the mission's autopilot (the speed in force on its last leg)."""
    from ..flight.model import fly

    legs = [p for path in fly(mission, _NoTerrain(), defaults=(default.horizontal_mps, default.climb_mps,
                                                               default.descent_mps)).paths for p in path]
    if not legs:
        return default
    last = legs[-1]
    return Speeds(last.speed_mps, last.climb_rate_mps, last.descent_rate_mps)


class _NoTerrain:
    """Speeds do not depend on the terrain: a flat stand-in so the walk can run without a DTM."""

    @staticmethod
    def height_at_latlon(lat, lon):
        return 0.0


def planned_flight_time_s(mission, terrain, default: Speeds) -> float:
    """Seconds from the start of the takeoff to the touchdown (module docstring), speed changes in order."""
    from ..flight.checks import flight_time_s
    from ..flight.model import fly

    flown = fly(mission, terrain, defaults=(default.horizontal_mps, default.climb_mps, default.descent_mps))
    return flight_time_s(flown, terrain)
