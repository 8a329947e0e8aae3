"""rehearse without a simulator: the planned-time model, the refusal of a vehicle that is not one, the track
figures on a made-up track (the flights themselves are in tests/test_sitl.py)."""

from __future__ import annotations

import math
from types import SimpleNamespace

import numpy as np
import pytest

from conftest import DEFAULT_DTM, DEFAULT_SPEC
from nica_mission.cli import main
from nica_mission.rehearse.planned import Speeds, planned_flight_time_s
from nica_mission.rehearse.track import Track, figures


def test_planned_time_is_the_plan_summary_time(default_mission):
    from nica_mission.mission import summarize
    from nica_mission.spec import load_spec
    from nica_mission.terrain import open_terrain

    spec = load_spec(DEFAULT_SPEC)
    want = summarize(default_mission, spec)["flight_time_s"]
    got = planned_flight_time_s(default_mission, open_terrain(DEFAULT_DTM), Speeds(10.0, 2.5, 1.5))
    assert got == pytest.approx(want, abs=0.1)   # the mission's DO_CHANGE_SPEEDs, not the defaults given


def test_refuses_a_vehicle_without_sim_parameters(fake_vehicle, tmp_path, capsys):
    v = fake_vehicle()   # heartbeats as ArduPilot, answers no parameter
    out = tmp_path / "track.csv"
    code = main(["rehearse", DEFAULT_SPEC, "--connect", v.url, "--heartbeat-timeout", "5", "-o", str(out)])
    err = capsys.readouterr().err
    assert code == 2
    assert "has no SIM_ parameters" in err and "rehearse flies simulators only" in err and "\n" == err[-1]
    assert err.count("\n") == 1 and not out.exists()
    assert "MISSION_COUNT" not in v.received   # nothing was uploaded to it


def _track(alt_amsl_m, seq, lat, lon):
    n = len(alt_amsl_m)
    msgs = [SimpleNamespace(time_boot_ms=1000 + 250 * i, lat=int(round(lat[i] * 1e7)), lon=int(round(lon[i] * 1e7)),
                            alt=int(alt_amsl_m[i] * 1000), vx=1200, vy=0, vz=0) for i in range(n)]
    return Track.from_messages(zip(msgs, seq))


def test_track_segments_below_s_d_over_the_conservative_terrain():
    from nica_mission.terrain import open_terrain

    terrain = open_terrain(DEFAULT_DTM)
    lat = np.linspace(35.85, 35.95, 41)
    lon = np.full_like(lat, 51.40)
    u, v = terrain.pixel_from_latlon(lat, lon)
    top = np.asarray(terrain.quad_max_at_pixel(u, v), float)
    alt = np.full_like(lat, top.max() + 400.0)
    alt[20:23] = top[20:23] + 100.0          # three samples dip to 100 m over the terrain under them
    seq = [4] + [6] * 39 + [9]               # takeoff, en route, landing (not judged)
    tr = _track(alt, seq, lat, lon)
    f = figures(tr, terrain, clearance_m=300.0, takeoff_seq=4, land_seq=9, start_ms=1000)
    assert f.below >= 2 and len(f.stretches) == 1
    s = f.stretches[0]
    assert s.min_clearance_m <= 100.0 and 4.5 <= s.start_s <= 5.0 and s.end_s >= 5.5 and s.seq_from == 6
    assert f.min_clearance_m == s.min_clearance_m
    others = np.delete(f.clearance_m, np.arange(19, 23))[1:-1]   # not the dip, not takeoff or landing
    assert np.all(others >= 300.0) and np.isnan(f.clearance_m[0]) and np.isnan(f.clearance_m[-1])
    assert math.isfinite(f.min_clearance_m) and f.ground_speed_median_mps == pytest.approx(12.0)


def test_track_files(tmp_path):
    from nica_mission.errors import FormatError
    from nica_mission.rehearse.track import write_track
    from nica_mission.terrain import open_terrain

    terrain = open_terrain(DEFAULT_DTM)
    lat = np.linspace(35.85, 35.86, 5)
    lon = np.full_like(lat, 51.40)
    tr = _track(np.full_like(lat, 4500.0), [4, 6, 6, 6, 9], lat, lon)
    f = figures(tr, terrain, clearance_m=300.0, takeoff_seq=4, land_seq=9, start_ms=1000)
    write_track(tmp_path / "t.csv", tr, terrain, f, 1000, "t")
    rows = (tmp_path / "t.csv").read_text().splitlines()
    assert rows[0].startswith("time_s,time_boot_ms,seq,lat_deg") and len(rows) == 6
    assert rows[2].split(",")[:3] == ["0.250", "1250", "6"] and rows[2].split(",")[-1] != ""
    write_track(tmp_path / "t.kml", tr, terrain, f, 1000, "t")
    kml = (tmp_path / "t.kml").read_text()
    assert "<altitudeMode>absolute</altitudeMode>" in kml and kml.count(",4500.0") == 5
    with pytest.raises(FormatError, match="written as .csv or .kml"):
        write_track(tmp_path / "t.gpx", tr, terrain, f, 1000, "t")


def test_the_terrain_frame_assumes_every_parameter_of_its_pace_and_lag_and_rehearse_sets_them():
    """An ArduCopter terrain-frame plan is timed and proven with TerrainFollower's parameters (flight/legs.py):
    the plan lists each as the vehicle's parameter in its own units (PSC_JERK_Z too: the lag bound's
    square-root controller), the summary says they must be set on the vehicle, and rehearse sets (and reads
    back) every one, as no mission item can; an AMSL plan assumes none of them."""
    from nica_mission.cli.summary import format_summary
    from nica_mission.flight.legs import ARDUCOPTER_TERRAIN as f
    from nica_mission.mission import PARAMETER_UNITS, assumed_parameters
    from nica_mission.rehearse.autopilots import ArduPilotSitl

    terrain = assumed_parameters("multirotor", "ardupilot", 12.0, 5.0, 3.0, "terrain")
    amsl = assumed_parameters("multirotor", "ardupilot", 12.0, 5.0, 3.0, "amsl")
    follower = {k: v for k, v in terrain.items() if k not in amsl}
    assert follower == {"WPNAV_ACCEL_Z": f.accel_z_mps2 * 100.0, "WPNAV_TER_MARGIN": f.margin_m,
                        "TERRAIN_SPACING": f.grid_spacing_m, "PSC_JERK_Z": f.jerk_z_mps3}
    assert follower["PSC_JERK_Z"] == 5.0   # ArduCopter 4.7's default (AC_PosControl.cpp POSCONTROL_JERK_Z)
    assert set(ArduPilotSitl.NOT_SET_BY_MISSIONS) == set(follower) | {"LAND_SPEED_HIGH"}
    assert set(terrain) <= set(PARAMETER_UNITS)
    text = format_summary({"vehicle_parameters": terrain})
    assert "PSC_JERK_Z 5 m/s/s/s" in text
    assert "LAND_SPEED_HIGH, WPNAV_ACCEL_Z, WPNAV_TER_MARGIN, TERRAIN_SPACING, PSC_JERK_Z, which no mission item " \
           "sets, must be set on the vehicle" in text
    px4 = format_summary({"vehicle_parameters": assumed_parameters("multirotor", "px4", 12.0, 5.0, 3.0, "amsl")})
    assert px4.strip().startswith("assumes: MPC_XY_CRUISE 12 m/s")
