"""The profile figure of a rehearsal: planned and flown altitude over the terrain, against distance flown.

The planned altitude is drawn as the frame makes the vehicle fly it (terrain frame: the DTM under the leg
plus the AGL interpolated along it; AMSL and relative frames: the straight line between the waypoints'
altitudes), against the distance along the planned path; the flown one against the distance along the flown
track. The terrain under the flown track is drawn both bilinear (the DTM) and conservative (the highest
corner of the DTM quad: what the clearance is measured against), with S_d above the conservative terrain,
and every en-route stretch below S_d in red.
"""

from __future__ import annotations

import numpy as np

from ..mission import MAV_CMD_NAV_LAND, MAV_CMD_NAV_TAKEOFF, MAV_CMD_NAV_WAYPOINT
from .planned import amsl_of

_LEG_STEP_M = 50.0


def planned_profile(items, terrain, home_alt_m: float):
    """(distance_m, alt_amsl_m) of the planned path from the takeoff to the touchdown, sampled every 50 m."""
    pts = [it for it in items if it.command in (MAV_CMD_NAV_TAKEOFF, MAV_CMD_NAV_WAYPOINT, MAV_CMD_NAV_LAND)]
    dist, alt = [0.0], [home_alt_m]
    total = 0.0
    for a, b in zip(pts[:-1], pts[1:]):
        xa, ya = (float(v) for v in terrain.local_from_latlon(a.lat_deg, a.lon_deg))
        xb, yb = (float(v) for v in terrain.local_from_latlon(b.lat_deg, b.lon_deg))
        length = float(np.hypot(xb - xa, yb - ya))
        n = max(1, int(np.ceil(length / _LEG_STEP_M)))
        t = np.linspace(0.0, 1.0, n + 1)
        lat = a.lat_deg + (b.lat_deg - a.lat_deg) * t
        lon = a.lon_deg + (b.lon_deg - a.lon_deg) * t
        za = amsl_of(a, terrain, home_alt_m)
        if b.command == MAV_CMD_NAV_LAND:   # level to the point above the landing, then down
            z = np.full_like(t, za)
        elif b.frame in (10, 11) and a.frame in (10, 11):
            ground = np.asarray(terrain.height_at_latlon(lat, lon), float)
            z = ground + a.z + (b.z - a.z) * t
        else:
            z = za + (amsl_of(b, terrain, home_alt_m) - za) * t
        if a.command == MAV_CMD_NAV_TAKEOFF and not alt[1:]:
            dist.append(total)
            alt.append(za)
        dist += list(total + length * t[1:])
        alt += list(z[1:])
        total += length
    land = pts[-1]
    dist.append(total)
    alt.append(float(terrain.height_at_latlon(land.lat_deg, land.lon_deg)))
    return np.array(dist), np.array(alt)


def draw_profile(path, rehearsal, terrain, items, *, title: str) -> None:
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
    plan_d, plan_z = planned_profile(items, terrain, float(rehearsal.track.alt_amsl_m[0]))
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
