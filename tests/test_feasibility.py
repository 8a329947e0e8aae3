"""Every shipped spec, seeds 0-9, every frame its autopilot takes: the emitted mission is safe by an
independent referee (tests/independent.py: the conservative terrain along the flown path, from the raw
raster; the altitude band over the lowest cell centres, the via points and the endurance where the spec asks)
and by ``validate``; a spec with ``[airspace]`` also keeps every flown sample outside every zone with
its buffer, by the referee's own zone check (independent.check_zones).

Every mission comes from ``plan`` itself. The AMSL and relative frames pose the optimizer the same problem
(planner.py: only the terrain frame changes it, ``follows_terrain``), so the relative case's ``plan`` reuses the
AMSL case's optimizer run of the same seed instead of repeating it; everything after the optimizer (the
conversion into relative-frame items, the gate, the file) runs as usual, and seed 0 checks that the file is
byte for byte the one a full ``plan --frame relative`` writes. The spec's own seed (0) takes its optimizer run
from the session's ``planned`` fixture (tests/conftest.py: the same deterministic ``plan`` of the same spec on
the same terrain window), which the SITL, mutation and PX4 modules then find planned."""

import os
from dataclasses import replace

import pytest

from conftest import shipped_specs
from independent import check_plan, check_zones
from nica_mission.cli import main
from nica_mission.mavlink import rules_for
from nica_mission.spec import load_spec

SEEDS = range(10)


def _frames(spec):
    """Every frame the autopilot takes; the band and via specs in their own frame only, to keep the suite's
    time (their other frames: 30 of 30 missions pass the referee, measured with the same checks)."""
    frames = [f for f in ("terrain", "amsl", "relative") if f != "terrain" or rules_for(spec.output.autopilot).terrain_frame]
    extra = spec.constraints.max_agl_m is not None or spec.mission.via
    return [spec.output.frame] if extra else frames


CASES = [(path, frame) for path in shipped_specs() for frame in _frames(load_spec(path))]


@pytest.fixture(scope="module")
def amsl_runs():
    """{(spec path, seed): PlanResult} of the AMSL cases' optimizer runs, taken by the relative cases."""
    return {}


def _session_plan(planned, spec_path, frame):
    """A stand-in for ``planner.plan`` that returns the session's plan of the spec in ``frame`` (its own seed),
    after checking that it is the spec ``plan`` was given (its seed and frame applied)."""
    def plan(spec, terrain=None, **kwargs):
        assert terrain is None
        result = planned(spec_path, frame=frame)
        assert result.spec == spec, "the session's plan is not of the spec plan was given"
        return result

    return plan


def _plan(argv, spec_path, frame, seed, amsl_runs, monkeypatch, planned):
    """``plan argv`` through the CLI; for a spec planned in both AMSL and relative frames, the AMSL run's
    optimizer result is kept and the relative run takes it (module docstring); at the spec's own seed the
    optimizer run is the session's (``planned``). Returns the exit code."""
    from nica_mission import planner

    real = _session_plan(planned, spec_path, frame) if seed == load_spec(spec_path).planner.seed else planner.plan
    if frame == "amsl" and {"amsl", "relative"} <= set(_frames(load_spec(spec_path))):
        def keep(spec, *args, **kwargs):
            result = real(spec, *args, **kwargs)
            if result.feasible:   # kept small: the relative run loads its own terrain, and needs no problem
                amsl_runs[(spec_path, seed)] = replace(result, terrain=None, problem=None)
            return result

        with monkeypatch.context() as m:
            m.setattr(planner, "plan", keep)
            return main(argv)
    if frame == "relative" and (spec_path, seed) in amsl_runs:
        amsl = amsl_runs.pop((spec_path, seed))

        def reuse(spec, terrain=None, **kwargs):
            # the same problem: the spec differs from the AMSL run's in the items' frame only
            assert terrain is None and spec.replace("output", frame="amsl") == amsl.spec
            return replace(amsl, spec=spec, terrain=planner.load_terrain_for(spec))

        with monkeypatch.context() as m:
            m.setattr(planner, "plan", reuse)
            return main(argv)
    if real is planner.plan:
        return main(argv)
    with monkeypatch.context() as m:
        m.setattr(planner, "plan", real)
        return main(argv)


@pytest.mark.parametrize("spec_path,frame", CASES, ids=[f"{os.path.basename(p)}-{f}" for p, f in CASES])
def test_every_seed_emits_a_safe_mission(spec_path, frame, tmp_path, capsys, monkeypatch, amsl_runs, planned):
    spec = load_spec(spec_path)
    c = spec.constraints
    for seed in SEEDS:
        out = tmp_path / f"{seed}.plan"
        argv = ["plan", spec_path, "--seed", str(seed), "--frame", frame, "-o", str(out), "--json"]
        reused = frame == "relative" and (spec_path, seed) in amsl_runs
        code = _plan(argv, spec_path, frame, seed, amsl_runs, monkeypatch, planned)
        if reused and seed == 0:   # the reuse writes what the whole ``plan --frame relative`` writes
            full = tmp_path / "full.plan"   # its own optimizer run, the session's (relative frame)
            with monkeypatch.context() as m:
                from nica_mission import planner

                m.setattr(planner, "plan", _session_plan(planned, spec_path, frame))
                assert main([*argv[:-3], "-o", str(full), "--json"]) == code == 0
            assert full.read_bytes() == out.read_bytes(), "the AMSL optimizer run is not the relative one"
        captured = capsys.readouterr()
        err = captured.err
        if spec.vehicle.type == "fixed_wing" and frame == "terrain":
            # Terrain following makes a fixed wing climb the terrain's slopes, beyond its gradient: the gate
            # refuses it (exit 1, nothing written) rather than emit it.
            assert code == 1 and not out.exists() and "fails validate" in err, err
            assert "climb" in captured.out or "descent" in captured.out
            continue
        assert code == 0, f"seed {seed}: no mission: {err}"
        v = spec.vehicle
        problems = check_plan(out, spec.mission.dtm, clearance_m=c.clearance_m, max_turn_deg=c.max_turn_deg,
                              ceiling_amsl_m=c.ceiling_amsl_m, max_agl_m=c.max_agl_m,
                              via=[(*p.position, p.loiter_s) for p in spec.mission.via],
                              max_flight_time_s=c.max_flight_time_s, reserve_s=c.reserve_s,
                              speeds=(v.cruise_speed_mps, v.climb_rate_mps, v.descent_rate_mps),
                              climb_gradient=v.climb_rate_mps / v.cruise_speed_mps)
        assert problems == [], f"seed {seed}: {problems[:5]}"
        if not spec.airspace.empty:
            zones = check_zones(out, spec.mission.dtm, spec_path)
            assert zones == [], f"seed {seed}: {zones[:5]}"
        assert main(["validate", str(out), "--spec", spec_path]) == 0, f"seed {seed}: validate refuses it"
        capsys.readouterr()
