"""The planned flight time of a mission, from its items and the speeds it sets.

:func:`planned_flight_time_s` is the one place ``rehearse`` gets the figure it compares the flown time with.
It uses the planner's time model (:func:`nica_mission.trajectory.segment_times_s`, as ``plan``'s summary):
a vertical takeoff at the climb rate, straight legs between the waypoints' altitudes AMSL flown at the
horizontal speed unless the climb or descent rate is slower, and a vertical landing at the descent rate. The
speeds are the mission's own DO_CHANGE_SPEED items (speed types 0/1 horizontal, 2 climb, 3 descent), else the
vehicle's defaults given by the caller. (The flight model in ``nica_mission/flight/`` is to provide this.)
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..mission import MAV_CMD_DO_CHANGE_SPEED, MAV_CMD_NAV_LAND, MAV_CMD_NAV_TAKEOFF, MAV_CMD_NAV_WAYPOINT
from ..trajectory import segment_times_s

_TERRAIN_FRAMES = (10, 11)
_RELATIVE_FRAMES = (3, 6)


@dataclass(frozen=True)
class Speeds:
    """Horizontal speed, climb and descent rates in m/s."""

    horizontal_mps: float
    climb_mps: float
    descent_mps: float


def changed_speeds(speeds: Speeds, item) -> Speeds:
    """``speeds`` after a DO_CHANGE_SPEED item (speed type 0/1 horizontal, 2 climb, 3 descent; -1 or 0 keeps)."""
    if item.command != MAV_CMD_DO_CHANGE_SPEED or not item.param2 > 0:
        return speeds
    kind, v = int(item.param1), float(item.param2)
    if kind in (0, 1):
        return Speeds(v, speeds.climb_mps, speeds.descent_mps)
    if kind == 2:
        return Speeds(speeds.horizontal_mps, v, speeds.descent_mps)
    if kind == 3:
        return Speeds(speeds.horizontal_mps, speeds.climb_mps, v)
    return speeds


def mission_speeds(mission, default: Speeds) -> Speeds:
    """The speeds in force once all the mission's DO_CHANGE_SPEED items have run."""
    for it in mission.mission_items:
        default = changed_speeds(default, it)
    return default


def amsl_of(item, terrain, home_alt_m: float) -> float:
    """Altitude AMSL an item puts the vehicle at (terrain frame: the DTM under it + z)."""
    if item.frame in _TERRAIN_FRAMES:
        return float(terrain.height_at_latlon(item.lat_deg, item.lon_deg)) + item.z
    if item.frame in _RELATIVE_FRAMES:
        return home_alt_m + item.z
    return float(item.z)


def planned_flight_time_s(mission, terrain, default: Speeds) -> float:
    """Seconds from the start of the takeoff to the touchdown (module docstring), speed changes in order."""
    home_alt = float(mission.home[2])
    speeds = default
    total = 0.0
    here = None   # (x, y, alt_amsl) of the vehicle after the last positioned item
    for it in mission.mission_items:
        if it.command == MAV_CMD_DO_CHANGE_SPEED:
            speeds = changed_speeds(speeds, it)
            continue
        if it.command not in (MAV_CMD_NAV_TAKEOFF, MAV_CMD_NAV_WAYPOINT, MAV_CMD_NAV_LAND):
            continue
        x, y = (float(v) for v in terrain.local_from_latlon(it.lat_deg, it.lon_deg))
        if it.command == MAV_CMD_NAV_TAKEOFF:
            # a multirotor climbs where it stands; the takeoff position is where it already is
            alt = amsl_of(it, terrain, home_alt)
            total += max(alt - home_alt, 0.0) / speeds.climb_mps
            here = (x, y, alt)
            continue
        if it.command == MAV_CMD_NAV_LAND:
            ground = float(terrain.height_at_latlon(it.lat_deg, it.lon_deg))
            if here is not None:
                total += float(segment_times_s(np.array([here, (x, y, here[2])]), speeds.horizontal_mps,
                                               speeds.climb_mps, speeds.descent_mps)[0])
                total += max(here[2] - ground, 0.0) / speeds.descent_mps
            break
        alt = amsl_of(it, terrain, home_alt)
        if here is not None:
            total += float(segment_times_s(np.array([here, (x, y, alt)]), speeds.horizontal_mps, speeds.climb_mps,
                                           speeds.descent_mps)[0])
        here = (x, y, alt)
    return total
