"""The terrain offset's bounds, computed once and fast (flight/legs.py ``_carried_m``, ``_entry_states``,
``_held``, ``offset_profile``).

The chains recompute, pass after pass, only the stretches whose entered state changed: they must give what
the full iteration (every stretch, every pass: the code before, kept here as the reference) gives, bit for
bit, over random profiles with groups, standstills and NaNs. validate and the airspace proof build the whole
mission's profile once per set of legs, not once per violation or breached volume."""

from __future__ import annotations

import os

import numpy as np
import pytest

from conftest import DEFAULT_DTM, REPO, synthetic_mission
from nica_mission.flight import legs as lg

F = lg.ARDUCOPTER_TERRAIN


def _same_bits(a, b) -> bool:
    a, b = np.asarray(a, float), np.asarray(b, float)
    return a.shape == b.shape and bool(np.all(a.view(np.int64) == b.view(np.int64)))


def _full_carried(f, steady, rate, dt, limit_s, first_of_group):
    """The relaxation chain as it was solved before: every stretch on every pass."""
    end = steady.copy()
    for _ in range(end.size):
        entered = np.where(first_of_group, 0.0, np.r_[0.0, end[:-1]])
        new = np.maximum(steady, f.relaxed_m(entered, rate, dt, limit_s))
        if np.all(new <= end + 1e-6):
            break
        end = new
    return end


def _full_entry_states(f, slope, v, track, dx, climb, descent, first_of_group):
    """_entry_states as it was solved before: every stretch on every pass."""
    e = lg._EntryStart.of(f, slope, v, track, climb, descent, first_of_group)
    a_z, tz, a_xy, txy = e.a_z, e.tz, e.a_xy, e.txy
    rate, steady_u, track, slowed_before = e.rate, e.steady_u, e.track, e.slowed_before
    e_b, c_b, entered = e.e_b, e.c_b, e.entered
    lo, hi, vh = e.start()

    for _ in range(rate.size):
        lo0, hi0, vh0 = entered(lo, hi, vh)
        with np.errstate(divide="ignore", invalid="ignore"):
            du = a_z * np.maximum(np.where(vh0 > 0, dx / vh0, np.inf) - tz, 0.0)
        du = np.where(np.isfinite(du), du, np.where(dx > 0, np.inf, 0.0))
        faster = np.sqrt(np.minimum(track * track, vh0 * vh0 + 2.0 * a_xy * dx))
        braked = np.sqrt(np.maximum(vh0 * vh0 - 2.0 * a_xy * np.maximum(dx - vh0 * txy, 0.0), 0.0))
        grown = np.zeros(rate.shape, bool)
        for g, lim, carried in ((slope, climb, hi0), (-slope, descent, -lo0)):
            with np.errstate(divide="ignore", invalid="ignore"):
                u_max = np.minimum(lim, np.maximum(c_b, carried))
                growth = np.where(vh0 > 0, np.maximum(g - u_max / vh0, 0.0), 0.0) * dx
            cs = np.cumsum(growth)
            run = cs - np.maximum.accumulate(np.where(first_of_group | (growth <= 0), cs - growth, -np.inf))
            grown |= ~first_of_group & (np.r_[0.0, run[:-1]] >= e_b)
        new = (np.minimum(steady_u, lo0 + du), np.maximum(steady_u, hi0 - du),
               np.maximum(v, np.where(vh0 < v, np.where(slowed_before, v, faster), np.where(grown, braked, vh0))))
        if all(np.allclose(n, o, atol=1e-6, rtol=0.0) for n, o in zip(new, (lo, hi, vh))):
            break
        lo, hi, vh = new
    return entered(lo, hi, vh)


def _full_held(peak, lasts_s, start_s, dt, first_of_group):
    """_held as it was: each peak spread stretch by stretch."""
    out = peak.copy()
    j = np.flatnonzero(peak > 0)
    if not j.size:
        return out
    group = np.cumsum(first_of_group)
    reach = np.searchsorted(start_s + 1e6 * group, start_s[j] + 1e6 * group[j] + lasts_s[j], side="right")
    span = reach - j
    for d in range(1, int(span.max())):
        i = j + d
        ok = d < span
        np.maximum.at(out, i[ok], peak[j[ok]])
    return out


def _profile(rng, n):
    """A random terrain-following profile of ``n`` stretches every 10 m: groups, legs of other speeds, slopes
    from level to steep (runs of one slope, so lags carry), a standstill here and there."""
    first = rng.random(n) < 0.01
    first[0] = True
    slope = np.repeat(rng.choice([0.0, 0.05, -0.05, 0.3, -0.3, 0.6, -0.6], n // 20 + 1) *
                      rng.uniform(0.5, 1.0, n // 20 + 1), 20)[:n]
    track = np.repeat(rng.uniform(4.0, 15.0, n // 50 + 1), 50)[:n]
    track[rng.random(n) < 0.005] = 0.0
    climb = np.repeat(rng.uniform(1.5, 5.0, n // 50 + 1), 50)[:n]
    descent = np.repeat(rng.uniform(1.0, 4.0, n // 50 + 1), 50)[:n]
    dx = np.where(rng.random(n) < 0.01, 0.0, 10.0)
    v = F.speeds_mps(track, slope, climb, descent)
    return first, slope, track, climb, descent, dx, v


@pytest.mark.parametrize("seed", range(8))
def test_the_relaxation_chain_is_the_full_iteration_bit_for_bit(seed):
    rng = np.random.default_rng(seed)
    n = 1500
    first, slope, track, climb, _, dx, v = _profile(rng, n)
    rate = v * slope
    with np.errstate(divide="ignore", invalid="ignore"):
        dt = np.where(v > 0, dx / v, 0.0)
    steady = np.where(rng.random(n) < 0.05, rng.uniform(0.0, 14.0, n), F.lag_m(rate, v, track))
    if seed % 4 == 3:
        steady[rng.integers(n)] = np.nan              # a NaN lag fails the stop test on every pass
    got = lg._carried_m(F, steady, rate, dt, climb, first)
    assert _same_bits(got, _full_carried(F, steady, rate, dt, climb, first))
    assert np.nanmax(got - steady) > 1.0              # (lags were carried: the chain had work to do)


@pytest.mark.parametrize("seed", range(8))
def test_the_entry_states_are_the_full_iteration_bit_for_bit(seed):
    rng = np.random.default_rng(100 + seed)
    first, slope, track, climb, descent, dx, v = _profile(rng, 1500)
    if seed % 4 == 3:
        v = v.copy()
        v[rng.integers(v.size)] = np.nan
    got = lg._entry_states(F, slope, v, track, dx, climb, descent, first)
    want = _full_entry_states(F, slope, v, track, dx, climb, descent, first)
    assert all(_same_bits(a, b) for a, b in zip(got, want))


@pytest.mark.parametrize("seed", range(6))
def test_held_peaks_are_the_stretch_by_stretch_spread(seed):
    rng = np.random.default_rng(200 + seed)
    n = 3000
    first = rng.random(n) < 0.01
    first[0] = True
    dt = rng.uniform(0.2, 2.0, n)
    start = lg._group_clock_s(dt, first)
    peak = np.where(rng.random(n) < 0.1, rng.uniform(0.0, 15.0, n), 0.0)
    lasts = rng.choice([0.0, 1.0, 10.0, 200.0], n) * rng.random(n)
    got = lg._held(peak, lasts, start, first)
    assert _same_bits(got, _full_held(peak, lasts, start, dt, first))
    assert np.sum(got > peak) > 10                    # (peaks were spread)


def _counting(monkeypatch):
    calls = []
    real = lg._lag_profile

    def counted(terrain, legs):
        calls.append(len(legs))
        return real(terrain, legs)

    monkeypatch.setattr(lg, "_lag_profile", counted)
    return calls


def test_validate_builds_the_profile_once_however_many_violations(monkeypatch):
    from nica_mission.flight import validate
    from nica_mission.terrain import open_terrain

    mission = synthetic_mission(60)   # ArduPilot terrain frame at 120-175 m AGL, into the terrain in places
    terrain = open_terrain(DEFAULT_DTM)
    calls = _counting(monkeypatch)
    report = validate(mission, terrain)
    clear = [v for v in report.violations if v.kind == "clearance"]
    assert len(clear) > 5
    assert len(calls) == len(report.flown.paths) == 1   # (before: once more for each clearance violation)


def test_leg_breaches_builds_the_profile_once_for_every_leg_in_a_volume(monkeypatch):
    from nica_mission.airspace import Airspace, Zone, leg_breaches
    from nica_mission.planner import load_terrain_for
    from nica_mission.spec import load_spec

    terrain = load_terrain_for(load_spec(os.path.join(REPO, "missions", "north_tehran_nofly.toml")))
    lat0, lon0 = 35.93, 51.30
    x, y = (float(v) for v in terrain.local_from_latlon(lat0, lon0))
    lat, lon = terrain.latlon_from_local(np.full(6, x), y + np.linspace(-2500.0, 2500.0, 6))
    agl = np.full(6, 150.0)
    legs = lg.Legs.chain(lat, lon, agl, agl, True, 100.0, F, (12.0, 2.5, 1.5))
    volume = Zone("v", center=(lat0, lon0), radius_m=3000.0, floor_amsl_m=0.0, ceiling_amsl_m=9000.0)
    calls = _counting(monkeypatch)
    breaches = leg_breaches(terrain, legs, Airspace((volume,), (), 50.0))
    assert len(breaches) == len(legs) == 5
    assert calls == [5]                                 # (before: once for each leg in the volume)
    # a query given the profile answers as one that builds it
    profile = lg.offset_profile(terrain, legs)
    below, above = lg.terrain_offset_bounds_m(terrain, legs, [2], [0.0], [1.0], profile)
    alone = lg.terrain_offset_bounds_m(terrain, legs, [2], [0.0], [1.0])
    assert _same_bits(below, alone[0]) and _same_bits(above, alone[1])
