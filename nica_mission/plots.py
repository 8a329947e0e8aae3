"""Figures people can check a mission with: map, altitude profile, 3-D view and (for a plan) convergence.

Everything is drawn from a :class:`~nica_mission.validate.ValidationReport`, i.e. from the path as the
autopilot flies it (terrain-frame legs follow the terrain, straight legs are straight), so the picture shows
what the validator checked. matplotlib runs on the Agg backend (no display needed) and is imported only here,
inside the functions.

* map: the DTM hillshaded (matplotlib's LightSource on the cell grid, heights in colour), the flown path,
  waypoints, launch, landing, violations, a scale bar;
* profile: along the horizontal distance flown, the DTM (bilinear) and the conservative terrain the leg
  check uses (highest corner of each crossed cell quad), the clearance band S_d above it, the flown altitude,
  the ceiling, the waypoints and every violation;
* 3-D: the DTM surface around the mission with the flown path;
* convergence: the optimizer's best and population-mean cost per iteration, and the constraint violation of
  the best (the optimizers keep cost and violation apart: iterations whose best still violates are shaded).
"""

from __future__ import annotations

import io
import math
import os

import numpy as np

_PATH_COLOR = "#1f4e9c"
_BAD_COLOR = "#d62728"


def _mpl():
    import matplotlib

    matplotlib.use("Agg", force=True)
    import matplotlib.pyplot as plt

    return matplotlib, plt


# ----- geometry shared by the panels ---------------------------------------------------------------------------
def _legs(report):
    """(a, b) point pairs of every flown leg, in flight order."""
    for path in report.paths:
        for a, b in zip(path[:-1], path[1:]):
            yield a, b


def sample_profile(report, terrain, *, step_m: float | None = None) -> dict:
    """The flown path sampled along its horizontal distance: terrain, conservative terrain and altitude.

    Returns arrays ``dist_m``, ``ground_m`` (bilinear), ``top_m`` (quad maximum), ``alt_m`` (flown AMSL),
    and the distances of the points (``point_dist_m``, ``points``) and leg starts.
    """
    step = step_m or max(5.0, 0.25 * terrain.cell_size_m)
    dist, ground, top, alt, pdist, pts = [], [], [], [], [], []
    offset = 0.0
    for a, b in _legs(report):
        xa, ya = terrain.local_from_latlon(a.lat_deg, a.lon_deg)
        xb, yb = terrain.local_from_latlon(b.lat_deg, b.lon_deg)
        horiz = float(math.hypot(float(xb) - float(xa), float(yb) - float(ya)))
        n = max(2, int(math.ceil(horiz / step)) + 1)
        s = np.linspace(0.0, 1.0, n)
        lat = a.lat_deg + (b.lat_deg - a.lat_deg) * s
        lon = a.lon_deg + (b.lon_deg - a.lon_deg) * s
        g = terrain.height_at_latlon(lat, lon)
        q = terrain.quad_max_at_pixel(*terrain.pixel_from_latlon(lat, lon))
        if b.frame == "terrain":
            z = g + a.alt_agl_m + (b.alt_agl_m - a.alt_agl_m) * s
        else:
            z = a.alt_amsl_m + (b.alt_amsl_m - a.alt_amsl_m) * s
        if not pdist:
            pdist.append(offset)
            pts.append(a)
        dist.append(offset + horiz * s)
        ground.append(g)
        top.append(np.where(np.isfinite(q), q, np.nan))
        alt.append(z)
        offset += horiz
        pdist.append(offset)
        pts.append(b)
    if not dist:
        return {"dist_m": np.zeros(0), "ground_m": np.zeros(0), "top_m": np.zeros(0), "alt_m": np.zeros(0),
                "point_dist_m": np.zeros(0), "points": []}
    return {"dist_m": np.concatenate(dist), "ground_m": np.concatenate(ground), "top_m": np.concatenate(top),
            "alt_m": np.concatenate(alt), "point_dist_m": np.array(pdist), "points": pts}


def _affine(t, col, row):
    """Pixel (col, row) -> DTM CRS through the affine transform (written out: affine's ``*`` is deprecated)."""
    return t.c + t.a * col + t.b * row, t.f + t.d * col + t.e * row


def _xy_dtm(terrain, lat, lon):
    """WGS84 -> the DTM's own CRS coordinates (degrees for the shipped, geographic DTMs)."""
    u, v = terrain.pixel_from_latlon(np.asarray(lat, float), np.asarray(lon, float))
    X, Y = _affine(terrain.transform, np.asarray(u) + 0.5, np.asarray(v) + 0.5)
    return np.asarray(X), np.asarray(Y)


def _crop(terrain, report, margin_frac=0.12, min_cells=6, min_aspect=0.75):
    """Row/column window of the DTM around the mission (with a margin), as slices; grown in its short
    direction so the map is at least ``min_aspect`` as wide as high (and as high as wide) on the ground."""
    lat, lon = _all_latlon(report)
    u, v = terrain.pixel_from_latlon(lat, lon)
    rows, cols = terrain.shape
    u0, u1, v0, v1 = float(np.nanmin(u)), float(np.nanmax(u)), float(np.nanmin(v)), float(np.nanmax(v))
    du = max(min_cells, margin_frac * (u1 - u0))
    dv = max(min_cells, margin_frac * (v1 - v0))
    u0, u1, v0, v1 = u0 - du, u1 + du, v0 - dv, v1 + dv
    mu, mv = _metres_per_pixel(terrain, float(np.nanmean(lat)))
    w, h = (u1 - u0) * mu, (v1 - v0) * mv
    if w < min_aspect * h:
        grow = (min_aspect * h - w) / mu / 2
        u0, u1 = u0 - grow, u1 + grow
    elif h < min_aspect * w:
        grow = (min_aspect * w - h) / mv / 2
        v0, v1 = v0 - grow, v1 + grow
    c0, c1 = int(max(0, math.floor(u0))), int(min(cols, math.ceil(u1) + 1))
    r0, r1 = int(max(0, math.floor(v0))), int(min(rows, math.ceil(v1) + 1))
    if c1 - c0 < 2 or r1 - r0 < 2:
        c0, c1, r0, r1 = 0, cols, 0, rows
    return slice(r0, r1), slice(c0, c1)


def _metres_per_pixel(terrain, lat_deg: float):
    t = terrain.transform
    if terrain.crs.is_geographic:
        return abs(t.a) * 111_320.0 * math.cos(math.radians(lat_deg)), abs(t.e) * 110_574.0
    return abs(t.a), abs(t.e)


def _all_latlon(report):
    pts = [p for path in report.paths for p in path] + list(report.touchdowns)
    lat = np.array([p.lat_deg for p in pts] + ([report.home[0]] if any(report.home[:2]) else []))
    lon = np.array([p.lon_deg for p in pts] + ([report.home[1]] if any(report.home[:2]) else []))
    return lat, lon


# ----- panels ---------------------------------------------------------------------------------------------------
def draw_map(ax, terrain, report, *, title: str | None = None, colorbar: bool = True):
    from matplotlib.colors import LightSource, Normalize

    _, plt = _mpl()
    rs, cs = _crop(terrain, report)
    h = terrain.heights_m[rs, cs]
    finite = np.isfinite(h)
    fill = np.where(finite, h, np.nanmin(h) if finite.any() else 0.0)
    lo, hi = float(np.nanmin(h)), float(np.nanmax(h))
    norm = Normalize(lo, hi)
    ls = LightSource(azdeg=315, altdeg=40)
    cell = terrain.cell_size_m
    rgb = ls.shade(fill, cmap=plt.get_cmap("gist_earth"), norm=norm, blend_mode="soft", vert_exag=2.0,
                   dx=cell, dy=cell)
    # Pixel edges in the DTM CRS: extent = (left, right, bottom, top).
    t = terrain.transform
    left, top = _affine(t, cs.start, rs.start)
    right, bottom = _affine(t, cs.stop, rs.stop)
    ax.imshow(rgb, extent=(left, right, bottom, top), origin="upper", interpolation="bilinear")
    if colorbar:
        sm = plt.cm.ScalarMappable(norm=norm, cmap="gist_earth")
        cb = ax.figure.colorbar(sm, ax=ax, fraction=0.035, pad=0.02)
        cb.set_label("terrain, m AMSL")
    for path in report.paths:
        X, Y = _xy_dtm(terrain, [p.lat_deg for p in path], [p.lon_deg for p in path])
        ax.plot(X, Y, color="white", lw=4.0, solid_capstyle="round", zorder=3)
        ax.plot(X, Y, color=_PATH_COLOR, lw=2.0, zorder=4, label="flown path")
        ax.plot(X[1:-1], Y[1:-1], "o", ms=3.2, mfc="white", mec=_PATH_COLOR, mew=1.0, zorder=5,
                label="waypoints")
    home = report.home
    if any(home[:2]):
        X, Y = _xy_dtm(terrain, [home[0]], [home[1]])
        ax.plot(X, Y, "^", ms=11, mfc="#2ca02c", mec="black", zorder=6, label="launch / home")
    for p in report.touchdowns:
        X, Y = _xy_dtm(terrain, [p.lat_deg], [p.lon_deg])
        ax.plot(X, Y, "s", ms=10, mfc="#ff7f0e", mec="black", zorder=6, label="landing")
    bad = [v for v in report.violations if v.lat_deg is not None]
    if bad:
        X, Y = _xy_dtm(terrain, [v.lat_deg for v in bad], [v.lon_deg for v in bad])
        ax.plot(X, Y, "X", ms=11, mfc=_BAD_COLOR, mec="white", zorder=7, label="violation")
        for x, y, v in zip(X, Y, bad):
            ax.annotate(f"{v.seq}", (x, y), xytext=(5, 5), textcoords="offset points", color=_BAD_COLOR,
                        fontsize=8, weight="bold", zorder=8)
    ax.set_xlim(left, right)
    ax.set_ylim(bottom, top)
    if terrain.crs.is_geographic:
        mid = 0.5 * (top + bottom)
        ax.set_aspect(1.0 / max(0.05, math.cos(math.radians(mid))))
        ax.set_xlabel("longitude, deg")
        ax.set_ylabel("latitude, deg")
    else:
        ax.set_aspect("equal")
        ax.set_xlabel("easting, m")
        ax.set_ylabel("northing, m")
    lat, lon = _all_latlon(report)
    corners = _free_corners(*_xy_dtm(terrain, lat, lon), left, right, bottom, top)
    _scale_bar(ax, terrain, left, right, bottom, top, corners[1])
    handles, labels = ax.get_legend_handles_labels()
    uniq = dict(zip(labels, handles))
    ax.legend(uniq.values(), uniq.keys(), loc=corners[0], fontsize=8, framealpha=0.85)
    ax.set_title(title or "map (hillshaded DTM)")


_CORNERS = {"lower right": (1, 0), "lower left": (0, 0), "upper right": (1, 1), "upper left": (0, 1)}


def _free_corners(X, Y, left, right, bottom, top) -> list[str]:
    """Map corners ordered by how few of the mission's points lie in the corner's quarter of the map."""
    fx = (np.asarray(X) - left) / (right - left)
    fy = (np.asarray(Y) - bottom) / (top - bottom)
    score = {}
    for name, (cx, cy) in _CORNERS.items():
        near_x = fx > 0.55 if cx else fx < 0.45
        near_y = fy > 0.6 if cy else fy < 0.4
        score[name] = int(np.sum(near_x & near_y))
    return sorted(_CORNERS, key=lambda n: (score[n], list(_CORNERS).index(n)))


def _scale_bar(ax, terrain, left, right, bottom, top, corner: str = "lower right") -> None:
    """A bar of a round number of km in the given corner of the map."""
    cx, cy = _CORNERS[corner]
    lat_mid = 0.5 * (top + bottom)
    if terrain.crs.is_geographic:
        m_per_unit = 111_320.0 * math.cos(math.radians(lat_mid))
    else:
        m_per_unit = 1.0
    width_m = 0.25 * (right - left) * m_per_unit
    nice = [0.1, 0.2, 0.5, 1, 2, 5, 10, 20, 50, 100, 200]
    km = max([n for n in nice if n * 1000 <= width_m] or [nice[0]])
    length = km * 1000 / m_per_unit
    X0 = right - 0.05 * (right - left) if cx else left + 0.05 * (right - left) + length
    Y0 = bottom + 0.06 * (top - bottom) if not cy else top - 0.09 * (top - bottom)
    ax.plot([X0 - length, X0], [Y0, Y0], color="black", lw=3, solid_capstyle="butt", zorder=9)
    ax.plot([X0 - length, X0], [Y0, Y0], color="white", lw=1, solid_capstyle="butt", zorder=9)
    ax.text(X0 - length / 2, Y0 + 0.015 * (top - bottom), f"{km:g} km", ha="center", va="bottom", fontsize=8,
            zorder=9, bbox=dict(boxstyle="round,pad=0.15", fc="white", ec="none", alpha=0.7))


def draw_profile(ax, terrain, report, *, prof: dict | None = None):
    prof = prof or sample_profile(report, terrain)
    d = prof["dist_m"] / 1000.0
    if d.size == 0:
        ax.text(0.5, 0.5, "no flown legs", ha="center", va="center", transform=ax.transAxes)
        return
    lim = report.limits
    g, q, z = prof["ground_m"], prof["top_m"], prof["alt_m"]
    floor = float(np.nanmin(g)) - 0.08 * (float(np.nanmax(z)) - float(np.nanmin(g)) + 1.0)
    ax.fill_between(d, floor, g, color="#b5a27a", alpha=0.9, lw=0, label="terrain (DTM, bilinear)")
    ax.plot(d, q, color="#5b4a2a", lw=0.8, label="conservative terrain (cell-quad max)")
    if lim.clearance_m > 0:
        ax.fill_between(d, q, q + lim.clearance_m, color="#ff9f1c", alpha=0.28, lw=0,
                        label=f"clearance band S_d = {lim.clearance_m:g} m")
    ax.plot(d, z, color=_PATH_COLOR, lw=2.0, label="flown altitude")
    pd = prof["point_dist_m"] / 1000.0
    pz = np.array([p.alt_amsl_m for p in prof["points"]])
    ax.plot(pd, pz, "o", ms=3.0, mfc="white", mec=_PATH_COLOR, zorder=5, label="waypoints")
    # Vertical takeoff and landing: drawn at the path's ends.
    first = prof["points"][0]
    g0 = float(terrain.height_at_latlon(first.lat_deg, first.lon_deg))
    ax.plot([pd[0], pd[0]], [g0, pz[0]], color=_PATH_COLOR, lw=2.0, ls=(0, (2, 1)))
    ax.plot(pd[0], g0, "^", ms=10, mfc="#2ca02c", mec="black", zorder=6, label="launch")
    for td in report.touchdowns:
        k = max(i for i, p in enumerate(prof["points"]) if p.seq == td.seq) if any(
            p.seq == td.seq for p in prof["points"]) else len(pd) - 1
        ax.plot([pd[k], pd[k]], [pz[k], td.alt_amsl_m], color=_PATH_COLOR, lw=2.0, ls=(0, (2, 1)))
        ax.plot(pd[k], td.alt_amsl_m, "s", ms=9, mfc="#ff7f0e", mec="black", zorder=6, label="landing")
    bad = [v for v in report.violations if v.lat_deg is not None]
    if bad:
        vd, vz = _place_violations(bad, prof, terrain)
        ax.plot(vd / 1000.0, vz, "X", ms=11, mfc=_BAD_COLOR, mec="white", zorder=7, label="violation")
        last_x, stack = None, 0
        span = d[-1] - d[0] or 1.0
        for x, y, v in sorted(zip(vd / 1000.0, vz, bad), key=lambda t: t[0]):
            # Labels of neighbouring violations are stacked downwards instead of printed over each other.
            stack = stack + 1 if last_x is not None and x - last_x < 0.06 * span else 0
            last_x = x
            right = x > d[0] + 0.8 * span   # keep labels near the end inside the axes
            ax.annotate(f"seq {v.seq}: {v.kind} {v.margin:+.0f} {v.unit}" if v.margin is not None else
                        f"seq {v.seq}: {v.kind}", (x, y), xytext=(-6 if right else 6, -12 - 11 * stack),
                        textcoords="offset points", ha="right" if right else "left", color=_BAD_COLOR,
                        fontsize=8, weight="bold")
    top = max(float(np.nanmax(z)), float(np.nanmax(q + lim.clearance_m)))
    ceiling = lim.ceiling_amsl_m
    if ceiling is not None and ceiling < top + 0.3 * (top - floor):
        top = max(top, ceiling)
    top += 0.12 * (top - floor)  # room for the legend above the path
    if ceiling is not None and ceiling <= top:
        ax.axhline(ceiling, color=_BAD_COLOR, ls="--", lw=1.0, label=f"ceiling {ceiling:g} m")
    elif ceiling is not None:
        ax.text(0.995, 0.985, f"ceiling {ceiling:g} m AMSL: above the plot", transform=ax.transAxes,
                ha="right", va="top", fontsize=8, color=_BAD_COLOR)
    ax.set_ylim(floor, top)
    pad = 0.012 * (d[-1] - d[0] or 1.0)
    ax.set_xlim(d[0] - pad, d[-1] + pad)
    ax.set_xlabel("horizontal distance flown, km")
    ax.set_ylabel("altitude, m AMSL")
    status = "OK" if report.ok else f"{len(report.violations)} violation(s)"
    ax.set_title(f"altitude profile: min clearance {report.min_clearance_m:.0f} m "
                 f"(S_d {lim.clearance_m:g} m), {status}")
    handles, labels = ax.get_legend_handles_labels()
    uniq = dict(zip(labels, handles))
    ax.legend(uniq.values(), uniq.keys(), loc="upper left", fontsize=7.5, ncol=3, framealpha=0.85)
    ax.grid(alpha=0.25)


def _place_violations(bad, prof, terrain):
    """Distance along the path and altitude for each violation: the nearest profile sample."""
    # Profile samples back to lat/lon would need the legs again: the points' positions are enough to find
    # the leg, then the position along it by projection in the local frame.
    pts = prof["points"]
    pd = prof["point_dist_m"]
    x, y = terrain.local_from_latlon(np.array([p.lat_deg for p in pts]), np.array([p.lon_deg for p in pts]))
    x, y = np.asarray(x), np.asarray(y)
    out_d, out_z = [], []
    for v in bad:
        vx, vy = terrain.local_from_latlon(v.lat_deg, v.lon_deg)
        vx, vy = float(vx), float(vy)
        best = (math.inf, 0.0)
        for k in range(len(pts) - 1):
            ax_, ay_, bx, by = x[k], y[k], x[k + 1], y[k + 1]
            L2 = (bx - ax_) ** 2 + (by - ay_) ** 2
            t = 0.0 if L2 == 0 else min(1.0, max(0.0, ((vx - ax_) * (bx - ax_) + (vy - ay_) * (by - ay_)) / L2))
            dd = math.hypot(ax_ + t * (bx - ax_) - vx, ay_ + t * (by - ay_) - vy)
            if dd < best[0] - 1e-6:
                best = (dd, pd[k] + t * (pd[k + 1] - pd[k]))
        out_d.append(best[1])
        i = int(np.clip(np.searchsorted(prof["dist_m"], best[1]), 0, prof["dist_m"].size - 1))
        out_z.append(v.alt_amsl_m if v.alt_amsl_m is not None else prof["alt_m"][i])
    return np.array(out_d), np.array(out_z, float)


def draw_3d(ax, terrain, report, *, max_grid: int = 90):
    _, plt = _mpl()
    rs, cs = _crop(terrain, report)
    step = max(1, int(math.ceil(max(rs.stop - rs.start, cs.stop - cs.start) / max_grid)))
    rows = np.arange(rs.start, rs.stop, step)
    cols = np.arange(cs.start, cs.stop, step)
    C, R = np.meshgrid(cols, rows)
    X, Y = _affine(terrain.transform, C + 0.5, R + 0.5)
    from pyproj import Transformer

    to_local = Transformer.from_crs(terrain.crs, terrain.local_crs, always_xy=True)
    gx, gy = to_local.transform(X, Y)
    Z = terrain.heights_m[R, C]
    x0, y0 = float(np.nanmean(gx)), float(np.nanmean(gy))
    ax.plot_surface((gx - x0) / 1000.0, (gy - y0) / 1000.0, Z, cmap="gist_earth", linewidth=0, antialiased=True,
                    alpha=0.85, rstride=1, cstride=1, zorder=1)
    for path in report.paths:
        px, py = terrain.local_from_latlon(np.array([p.lat_deg for p in path]), np.array([p.lon_deg for p in path]))
        prof_pts = _dense_path(path, terrain)
        ax.plot((prof_pts[0] - x0) / 1000.0, (prof_pts[1] - y0) / 1000.0, prof_pts[2], color=_BAD_COLOR
                if not report.ok else "#e8175d", lw=2.2, zorder=10)
        ax.scatter((np.asarray(px) - x0) / 1000.0, (np.asarray(py) - y0) / 1000.0,
                   [p.alt_amsl_m for p in path], s=6, color="black", depthshade=False, zorder=11)
    zr = float(np.nanmax(Z) - np.nanmin(Z)) or 1.0
    xr = float(np.ptp(gx)) / 1000.0 or 1.0
    yr = float(np.ptp(gy)) / 1000.0 or 1.0
    ax.set_box_aspect((xr, yr, 0.35 * max(xr, yr)))
    ax.set_xlabel("east, km", fontsize=8, labelpad=-2)
    ax.set_ylabel("north, km", fontsize=8, labelpad=-2)
    ax.set_zlabel("m AMSL", fontsize=8, labelpad=2)
    ax.tick_params(labelsize=7, pad=0)
    ax.view_init(elev=32, azim=-120)
    ax.set_title(f"3-D view (vertical x{0.35 * max(xr, yr) * 1000.0 / zr:.1f})")


def _dense_path(path, terrain):
    xs, ys, zs = [], [], []
    for a, b in zip(path[:-1], path[1:]):
        n = 24
        s = np.linspace(0.0, 1.0, n)
        lat = a.lat_deg + (b.lat_deg - a.lat_deg) * s
        lon = a.lon_deg + (b.lon_deg - a.lon_deg) * s
        if b.frame == "terrain":
            z = terrain.height_at_latlon(lat, lon) + a.alt_agl_m + (b.alt_agl_m - a.alt_agl_m) * s
        else:
            z = a.alt_amsl_m + (b.alt_amsl_m - a.alt_amsl_m) * s
        x, y = terrain.local_from_latlon(lat, lon)
        xs.append(np.asarray(x))
        ys.append(np.asarray(y))
        zs.append(np.asarray(z))
    if not xs:
        p = path[0]
        x, y = terrain.local_from_latlon(p.lat_deg, p.lon_deg)
        return np.atleast_1d(x), np.atleast_1d(y), np.atleast_1d(p.alt_amsl_m)
    return np.concatenate(xs), np.concatenate(ys), np.concatenate(zs)


def draw_convergence(ax, history_best, history_mean=None, history_maxcv=None, *, algorithm: str = ""):
    """Best cost per iteration on a linear scale once feasible (infeasible iterations shaded) and, under it,
    best and population mean on a log scale with the best's constraint violation (``history_maxcv``)."""
    best = np.asarray(history_best, float)
    maxcv = np.zeros(best.size) if history_maxcv is None else np.asarray(history_maxcv, float)
    it = np.arange(best.size)
    fig = ax.figure
    spec = ax.get_subplotspec()
    ax.remove()
    inner = spec.subgridspec(2, 1, height_ratios=[1.6, 1.0], hspace=0.08)
    top = fig.add_subplot(inner[0])
    low = fig.add_subplot(inner[1], sharex=top)
    feasible = maxcv <= 0
    name = f" ({algorithm})" if algorithm else ""
    if feasible.any():
        k = int(np.flatnonzero(feasible)[0])
        top.plot(it[feasible], best[feasible], color=_PATH_COLOR, lw=2.0, drawstyle="steps-post",
                 label="best (feasible)")
        if k > 0:
            top.axvspan(0, k, color=_BAD_COLOR, alpha=0.08, lw=0)
            top.text(k / 2, 0.5, "no feasible\ncurve yet", transform=top.get_xaxis_transform(), ha="center",
                     va="center", fontsize=7.5, color=_BAD_COLOR)
        gain = best[k] - best[-1]
        after = f", then -{gain:,.0f} s" if gain >= 0.5 else ", no gain after"
        top.set_title(f"convergence{name}: best {best[-1]:,.0f} s\n(feasible from iteration {k}{after})",
                      fontsize=10)
        span = max(best[feasible].max() - best[-1], 0.01 * abs(best[-1]), 1.0)
        top.set_ylim(best[-1] - 0.15 * span, best[feasible].max() + 0.15 * span)
        top.ticklabel_format(axis="y", style="plain", useOffset=False)
    else:
        top.text(0.5, 0.5, "no feasible curve found", transform=top.transAxes, ha="center", color=_BAD_COLOR)
        top.set_title(f"convergence{name}: no feasible curve", fontsize=10)
    top.set_ylabel("mission time, s")
    top.grid(alpha=0.25)
    top.legend(fontsize=7.5, loc="upper right")
    top.tick_params(labelbottom=False)
    if history_mean is not None:
        low.plot(it, np.asarray(history_mean, float), color="#888888", lw=1.2, label="population mean")
    low.plot(it, best, color=_PATH_COLOR, lw=1.5, label="best")
    if (maxcv > 0).any():
        low.plot(it, np.where(maxcv > 0, maxcv, np.nan), color=_BAD_COLOR, lw=1.2, ls=":",
                 label="violation of the best")
    low.set_yscale("log")
    low.set_xlabel("iteration")
    low.set_ylabel("time s, violation (log)")
    low.legend(fontsize=7, loc="center right")
    low.grid(alpha=0.25, which="both")
    return top, low


# ----- whole figures --------------------------------------------------------------------------------------------
def mission_figure(mission, terrain, report, *, history=None, algorithm: str = "", three_d: bool = True):
    """The mission's figure: map and 3-D view above, profile (and convergence when ``history``) below.

    ``history`` is ``(history_best, history_mean[, history_maxcv])`` of the optimizer (the plan result's
    ``optimize``).
    """
    _, plt = _mpl()
    from matplotlib.gridspec import GridSpec

    top = [("map", 1.25)] + ([("3d", 1.0)] if three_d else []) + ([("conv", 1.0)] if history is not None else [])
    fig = plt.figure(figsize=(6.0 + 4.2 * len(top), 10.5), dpi=100)
    gs = GridSpec(2, len(top), figure=fig, height_ratios=[1.2, 1.0], width_ratios=[w for _, w in top],
                  hspace=0.25, wspace=0.18, left=0.055, right=0.975, top=0.91, bottom=0.06)
    name = mission.name or "mission"
    status = "passes validation" if report.ok else f"{len(report.violations)} violation(s)"
    fig.suptitle(f"{name}: {len(mission.mission_items)} items, {report.length_m / 1000:.1f} km flown, "
                 f"{report.autopilot}, {report.vehicle_type.replace('_', ' ')}: {status}  "
                 f"(DTM {os.path.basename(terrain.path)})", fontsize=13)
    for k, (kind, _) in enumerate(top):
        if kind == "map":
            draw_map(fig.add_subplot(gs[0, k]), terrain, report)
        elif kind == "3d":
            draw_3d(fig.add_subplot(gs[0, k], projection="3d"), terrain, report)
        else:
            draw_convergence(fig.add_subplot(gs[0, k]), *history, algorithm=algorithm)
    draw_profile(fig.add_subplot(gs[1, :]), terrain, report)
    return fig


def save_figure(fig, path) -> None:
    """Render to memory, then write atomically (a failed render leaves no partial image)."""
    from .formats import atomic_write

    _, plt = _mpl()
    fmt = str(path).rsplit(".", 1)[-1].lower() if "." in str(path) else "png"
    buf = io.BytesIO()
    try:
        fig.savefig(buf, format=fmt)
    finally:
        plt.close(fig)
    atomic_write(path, buf.getvalue())


def save_mission_figure(path, mission, terrain, report, **kwargs) -> None:
    save_figure(mission_figure(mission, terrain, report, **kwargs), path)
