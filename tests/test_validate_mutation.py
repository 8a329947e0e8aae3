"""Mutation test: validate catches every waypoint pushed under the clearance, and passes the planner's output.

For every shipped spec the planner's mission is planned once (session fixture). Then, one mutation at a time,
a waypoint is pushed 1 m below the clearance, 10 m below it and into the ground (5 m below the DTM), or a
waypoint is inserted at a leg's midpoint at those heights. Heights are above the DTM's bilinear surface (what
a person means by "AGL"), written in the item's own frame. Every mutant must give a ``clearance`` violation
whose ``seq`` is the mutated item; the unchanged missions must pass.
"""

from __future__ import annotations

import os
from dataclasses import replace

import pytest

from conftest import shipped_specs
from nica_mission.mavlink import MAV_CMD_NAV_WAYPOINT
from nica_mission.mission import renumber
from nica_mission.flight import Limits, validate

DEPTHS = {"1m": 1.0, "10m": 10.0, "ground": None}   # below the clearance; None = 5 m under the terrain
_COUNTS: dict = {}


@pytest.fixture(scope="session")
def shipped_plans(planned, planned_mission):
    """{spec name: (spec, mission, terrain)} for every shipped spec, planned once (conftest.planned)."""
    out = {}
    for path in shipped_specs():
        result = planned(path)
        assert result.feasible, f"{path}: the planner found no feasible mission"
        out[os.path.basename(path)[:-5]] = (result.spec, planned_mission(path), result.terrain)
    return out


def _z_for_agl(mission, terrain, item, lat, lon, agl):
    """The item altitude, in the item's frame, that puts it ``agl`` metres above the DTM at (lat, lon); an
    ArduPilot terrain-frame altitude is above the vehicle's own terrain grid (ap_terrain.py)."""
    ground = float(terrain.height_at_latlon(lat, lon))
    if item.frame in (10, 11):
        if mission.autopilot == "ardupilot":
            from nica_mission.ap_terrain import grid_height_m

            return agl + ground - float(grid_height_m(terrain, lat, lon))
        return agl
    if item.frame in (3, 6):
        return ground + agl - mission.home[2]
    return ground + agl


def _target_agl(spec, depth):
    return -5.0 if depth is None else spec.constraints.clearance_m - depth


def _waypoint_indices(mission):
    return [i for i, it in enumerate(mission.items) if it.command == MAV_CMD_NAV_WAYPOINT
            and not (mission.has_home_item and i == 0)]


def _pushed(mission, terrain, index, agl):
    it = mission.items[index]
    z = _z_for_agl(mission, terrain, it, it.lat_deg, it.lon_deg, agl)
    items = list(mission.items)
    items[index] = replace(it, z=z)
    return replace(mission, items=tuple(items)), it.seq


def _inserted(mission, terrain, index, agl):
    """A waypoint in the middle of the leg that ends at item ``index``."""
    a, b = mission.items[index - 1], mission.items[index]
    x, y = (a.x + b.x) // 2, (a.y + b.y) // 2
    new = replace(b, x=x, y=y)
    new = replace(new, z=_z_for_agl(mission, terrain, new, new.lat_deg, new.lon_deg, agl))
    items = list(mission.items)
    items.insert(index, new)
    items = renumber(items)
    return replace(mission, items=items), items[index].seq


def test_planner_missions_pass(shipped_plans):
    for name, (spec, mission, terrain) in shipped_plans.items():
        rep = validate(mission, terrain, Limits.from_spec(spec))
        assert rep.ok, f"{name}: {[v.describe() for v in rep.violations]}"
        assert rep.n_legs >= 2 and rep.min_clearance_m >= spec.constraints.clearance_m


def test_planner_missions_pass_after_a_file_round_trip(shipped_plans, tmp_path):
    from nica_mission.formats import read_mission, write_mission

    for name, (spec, mission, terrain) in shipped_plans.items():
        for ext in (".plan", ".waypoints"):
            path = tmp_path / f"{name}{ext}"
            write_mission(path, mission)
            back = read_mission(path, autopilot=mission.autopilot)
            rep = validate(back, terrain, Limits.from_spec(spec))
            assert rep.ok, f"{path.name}: {[v.describe() for v in rep.violations]}"


@pytest.mark.parametrize("how", ["waypoint", "midpoint"])
@pytest.mark.parametrize("depth", list(DEPTHS))
def test_mutants_are_caught_at_the_right_seq(shipped_plans, how, depth):
    caught = total = 0
    missed = []
    for name, (spec, mission, terrain) in shipped_plans.items():
        limits = Limits.from_spec(spec)
        agl = _target_agl(spec, DEPTHS[depth])
        indices = _waypoint_indices(mission)
        if how == "midpoint":  # legs ending at a waypoint, from a waypoint or the takeoff
            indices = [i for i in indices if i - 1 >= (1 if mission.has_home_item else 0)]
        for index in indices:
            mutant, seq = (_pushed if how == "waypoint" else _inserted)(mission, terrain, index, agl)
            rep = validate(mutant, terrain, limits)
            total += 1
            hits = [v for v in rep.violations if v.kind == "clearance" and v.seq == seq]
            if hits and all(v.margin <= -DEPTHS[depth] + 1e-6 for v in hits if DEPTHS[depth] is not None):
                caught += 1
            else:
                missed.append((name, seq, [v.describe() for v in rep.violations]))
            # nothing is blamed on a leg the mutation did not touch
            for v in rep.violations:
                if v.kind == "clearance":
                    assert seq in v.leg, (name, seq, v.describe())
    _COUNTS[(how, depth)] = (caught, total)
    assert total > 0
    assert not missed, f"{len(missed)} of {total} mutants missed, e.g. {missed[:3]}"
