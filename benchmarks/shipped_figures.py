"""Regenerate the figures the README shows (missions/*.png), from the shipped specs.

* ``missions/north_tehran_plan.png``: ``nica-mission plan --plot`` of the default mission;
* ``missions/north_tehran_nofly_plan.png``: ``nica-mission plan --plot`` of the no-fly spec (its zones drawn);
* ``missions/white_mountains_violation.png``: ``nica-mission show`` of the White Mountains plan with its
  waypoint over the highest terrain lowered 250 m, so it and the AMSL legs on either side of it are in the
  ridge;
* ``missions/damavand_band_plan.png`` and ``missions/white_mountains_inspection_plan.png``: ``plan --plot`` of
  the altitude-band and the via-point missions.

Run from the repository root: ``PYTHONPATH=$PWD python benchmarks/shipped_figures.py [OUT_DIR]`` (default
missions/). Prints what ``show`` prints for the violation figure.
"""

from __future__ import annotations

import os
import sys
import tempfile
from dataclasses import replace

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def lowered_white_mountains(drop_m: float = 250.0):
    """The planned White Mountains mission with the waypoint over the highest terrain ``drop_m`` lower (a plan
    cutting a ridge)."""
    from nica_mission.mavlink import MAV_CMD_NAV_WAYPOINT
    from nica_mission.mission import build_mission
    from nica_mission.planner import plan
    from nica_mission.spec import load_spec

    result = plan(load_spec(os.path.join(REPO, "missions", "white_mountains.toml")))
    mission = build_mission(result)
    k = max((i for i, it in enumerate(mission.items) if it.command == MAV_CMD_NAV_WAYPOINT and i > 0),
            key=lambda i: float(result.terrain.height_at_latlon(mission.items[i].lat_deg, mission.items[i].lon_deg)))
    items = list(mission.items)
    items[k] = replace(items[k], z=items[k].z - drop_m)
    return replace(mission, items=tuple(items))


def main(out_dir: str) -> int:
    from nica_mission.cli import main as cli
    from nica_mission.formats import write_mission

    with tempfile.TemporaryDirectory() as tmp:
        code = cli(["plan", os.path.join(REPO, "missions", "north_tehran.toml"), "-o",
                    os.path.join(tmp, "north_tehran.plan"), "--plot", os.path.join(out_dir, "north_tehran_plan.png")])
        if code != 0:
            return code
        code = cli(["plan", os.path.join(REPO, "missions", "north_tehran_nofly.toml"), "-o",
                    os.path.join(tmp, "north_tehran_nofly.plan"), "--plot",
                    os.path.join(out_dir, "north_tehran_nofly_plan.png")])
        if code != 0:
            return code
        for name in ("damavand_band", "white_mountains_inspection"):
            code = cli(["plan", os.path.join(REPO, "missions", f"{name}.toml"), "-o", os.path.join(tmp, f"{name}.plan"),
                        "--plot", os.path.join(out_dir, f"{name}_plan.png")])
            if code != 0:
                return code
        bad = os.path.join(tmp, "white_mountains_lowered.plan")
        write_mission(bad, lowered_white_mountains())
        code = cli(["show", bad, "--spec", os.path.join(REPO, "missions", "white_mountains.toml"), "-o",
                    os.path.join(out_dir, "white_mountains_violation.png")])
    return 0 if code == 1 else 1   # the lowered plan must fail validate


if __name__ == "__main__":
    sys.exit(main(sys.argv[1] if len(sys.argv) > 1 else os.path.join(REPO, "missions")))
