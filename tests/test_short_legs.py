"""The conversion merges away legs too short for ArduCopter to fly at speed (mission.MIN_LEG_M), and only
where the whole proof still passes without the waypoint."""

import numpy as np

from nica_mission.mavlink import MAV_CMD_NAV_WAYPOINT
from nica_mission.mission import MIN_LEG_M, build_mission, merge_short_legs
from nica_mission.flight import Limits, validate

from conftest import REPO


def test_merge_drops_short_legs_only_where_the_proof_passes():
    along = np.arange(0.0, 1000.0, 5.0)          # a dense curve point every 5 m
    idx = [0, 10, 11, 12, 40, 41, 100, 150, 199]
    needed = {40}                                 # the proof fails without waypoint 40
    def failing(k):   # the leg that spans a needed waypoint's place fails
        return [j for j, (a, b) in enumerate(zip(k[:-1], k[1:])) if any(a < w < b for w in needed)]

    out = merge_short_legs(idx, along, keep={41}, failing=failing)
    # 10, 11 and 12 end legs of 5-55 m and may go; the ends, the kept 41 and the needed 40 stay
    assert out == [0, 40, 41, 100, 150, 199]
    # what is left short is short only because the proof or a via point holds both of its ends
    short = [(a, b) for a, b in zip(out[:-1], out[1:]) if along[b] - along[a] < MIN_LEG_M]
    assert short == [(40, 41)]


def test_merge_keeps_everything_when_nothing_may_go():
    along = np.arange(0.0, 100.0, 1.0)
    idx = [0, 3, 6, 9, 99]
    assert merge_short_legs(idx, along, keep=set(), failing=lambda k: range(len(k) - 1) if k != idx else ()) == idx


def test_the_band_mission_has_no_leg_shorter_than_the_least_and_passes_validate(planned):
    # Before the merge this plan had 35 items with legs of 2-9 m where the conversion lifted it over the
    # terrain offset's lag; ArduCopter 4.7 SITL flew it in 756 s against 690 planned (+9.7 %).
    result = planned(f"{REPO}/missions/damavand_band.toml")
    mission = build_mission(result)
    wps = [it for it in mission.mission_items if it.command == MAV_CMD_NAV_WAYPOINT]
    xy = np.array([result.terrain.local_from_latlon(it.lat_deg, it.lon_deg) for it in wps], float)
    legs = np.hypot(*np.diff(xy, axis=0).T)
    assert legs.min() >= MIN_LEG_M, legs.round(1)
    assert validate(mission, result.terrain, Limits.from_spec(result.spec)).ok
