"""The profile figure of a rehearsal: planned and flown altitude over the terrain, against distance flown.

The planned altitude is drawn as the flight model flies it (terrain frame: the DTM under the leg plus the
AGL interpolated along it; AMSL and relative frames: the straight line between the waypoints' altitudes),
against the distance along the planned path; the flown one against the distance along the flown
track. The terrain under the flown track is drawn both bilinear (the DTM) and conservative (the highest
corner of the DTM quad: what the clearance is measured against), with S_d above the conservative terrain,
and every en-route stretch below S_d in red.
"""

from __future__ import annotations

import numpy as np


_LEG_STEP_M = 50.0


def planned_profile(mission, terrain):
    """(distance_m, alt_amsl_m) of the planned path from the takeoff to the touchdown, as the flight model flies
    it (:func:`nica_mission.flight.model.fly`, sampled by :func:`nica_mission.flight.legs.sample`)."""
    from ..flight.legs import sample
    from ..flight.model import fly, legs_of

    flown = fly(mission, terrain)
    pairs = [(a, b) for path in flown.paths for a, b in zip(path[:-1], path[1:])]
    if not pairs:
        return np.zeros(0), np.zeros(0)
    s = sample(terrain, legs_of(pairs, flown.ground_grid_m, flown.follower),
               step_cells=_LEG_STEP_M / terrain.cell_size_m)
    dist = np.concatenate(([0.0], s.dist_m, [s.dist_m[-1]] * len(flown.touchdowns)))
    start = flown.takeoffs[0].alt_amsl_m if flown.takeoffs else s.alt_m[0]
    alt = np.concatenate(([start], s.alt_m, [td.alt_amsl_m for td in flown.touchdowns]))
    return dist, alt


def draw_profile(path, rehearsal, terrain, mission, *, title: str) -> None:
    """Write the profile PNG of ``rehearsal`` (a :class:`~nica_mission.rehearse.Rehearsal`) to ``path``."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    tr = rehearsal.track
    x, y = terrain.local_from_latlon(tr.lat_deg, tr.lon_deg)
    flown_d = np.concatenate(([0.0], np.cumsum(np.hypot(np.diff(x), np.diff(y)))))
    u, v = terrain.pixel_from_latlon(tr.lat_deg, tr.lon_deg)
    ground = np.asarray(terrain.height_at_latlon(tr.lat_deg, tr.lon_deg), float)
    conservative = np.asarray(terrain.quad_max_at_pixel(u, v), float)
    plan_d, plan_z = planned_profile(mission, terrain)
    s_d = rehearsal.clearance_limit_m
    fig, ax = plt.subplots(figsize=(11, 4.8), dpi=110)
    ax.fill_between(flown_d / 1000, np.nanmin(ground) - 100, ground, color="#c8b89a", label="DTM (bilinear)")
    ax.plot(flown_d / 1000, conservative, color="#7a5c2e", lw=0.8, label="conservative terrain (quad maximum)")
    ax.plot(flown_d / 1000, conservative + s_d, color="#7a5c2e", lw=0.8, ls="--", label=f"S_d = {s_d:g} m above it")
    ax.plot(plan_d / 1000, plan_z, color="#1f4e9c", lw=1.6, label="planned")
    ax.plot(flown_d / 1000, tr.alt_amsl_m, color="#d62728", lw=1.2, alpha=0.85, label="flown (SITL)")
    for st in rehearsal.figures.stretches:
        t = tr.seconds_from(rehearsal.start_ms)
        m = (t >= st.start_s) & (t <= st.end_s)
        ax.plot(flown_d[m] / 1000, tr.alt_amsl_m[m], color="red", lw=3.5)
    f = rehearsal.figures
    ax.set_title(f"{title}: flown {rehearsal.flown_time_s:,.0f} s vs planned {rehearsal.planned_time_s:,.0f} s "
                 f"({rehearsal.time_error:+.1%}), min flown clearance {f.min_clearance_m:,.1f} m, "
                 f"{f.below} segments below S_d", fontsize=9)
    ax.set_xlabel("distance along the path (km)")
    ax.set_ylabel("altitude (m AMSL)")
    ax.grid(alpha=0.3)
    ax.legend(loc="best", fontsize=8)
    fig.tight_layout()
    import io

    from ..formats import atomic_write

    buf = io.BytesIO()
    fig.savefig(buf, format="png")
    plt.close(fig)
    atomic_write(path, buf.getvalue())
