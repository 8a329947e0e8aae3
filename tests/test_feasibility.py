"""Every shipped spec, seeds 0-9: the emitted mission is safe by an independent referee."""

import os

import pytest

from conftest import shipped_specs
from independent import check_plan
from nica_mission.cli import main
from nica_mission.spec import load_spec

SEEDS = range(10)


@pytest.mark.parametrize("spec_path", shipped_specs(), ids=os.path.basename)
def test_every_seed_emits_a_safe_mission(spec_path, tmp_path, capsys):
    spec = load_spec(spec_path)
    c = spec.constraints
    emitted = 0
    for seed in SEEDS:
        out = tmp_path / f"{seed}.plan"
        code = main(["plan", spec_path, "--seed", str(seed), "-o", str(out), "--json"])
        capsys.readouterr()
        assert code == 0, f"seed {seed}: no feasible mission"
        emitted += 1
        problems = check_plan(out, spec.mission.dtm, clearance_m=c.clearance_m, max_turn_deg=c.max_turn_deg,
                              ceiling_amsl_m=c.ceiling_amsl_m)
        assert problems == [], f"seed {seed}: {problems[:5]}"
    assert emitted == len(SEEDS)
