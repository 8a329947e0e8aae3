"""Figures people can check a mission with: map, altitude profile, clearance strip, findings, convergence.

A mission's figure (:func:`mission_figure`) is drawn from a :class:`~nica_mission.flight.ValidationReport`:
the path as the autopilot flies it (``report.flown``, sampled by :func:`nica_mission.flight.legs.sample`), so
the picture shows what the validator checked, and its numbers are the report's (the ones ``plan``,
``validate`` and ``show`` print). :func:`figure_data` holds everything drawn, for tests and other renderers.

* map: the DTM hillshaded, the flown path (orange where it is below the clearance S_d over the conservative
  terrain, red where it is in the terrain), every positioned item with its seq number, launch, landing, the
  violations numbered V1, V2, ... as in the findings, a scale bar;
* profile: along the horizontal distance flown, the DTM (bilinear), the conservative terrain the check uses
  (highest corner of each crossed cell quad), the clearance band, the flown altitude coloured as on the map,
  the takeoff climbs and landing descents as the flight model flies them, the items by seq, the highest
  flown altitude, the ceiling (a limit, drawn dashed), the violations;
* clearance strip: the flown height above the conservative terrain against S_d and the terrain itself;
* findings: the figures of the report in words, every violation as ``validate`` prints it (or the first
  ones and how many more);
* convergence (``plan --plot``): the optimizer's best and population-mean cost per iteration; the best is
  the optimizer's model of the curve's mission time, and the findings give the converted mission's.

Why no 3-D view: matplotlib's mplot3d has no depth buffer (a line is drawn wholly over or under a surface,
so the path is wrongly occluded), and a 40 km route over 3 km of relief needs a vertical exaggeration of about
5 to show any relief, which misstates the clearance; the profile and the clearance strip show the same path at
true altitudes with the exact numbers.

A plan with no feasible trajectory has no mission to fly: :func:`curve_figure` draws the planner's best curve
as the planner judged it (its samples, the terrain it must clear, the binding constraints of
:func:`nica_mission.infeasible.binding_constraints`). matplotlib runs on the Agg backend (no display needed)
and is imported only inside the functions.
"""

from __future__ import annotations

import io
import math
import os
import textwrap

import numpy as np

_PATH_COLOR = "#1f4e9c"
_LOW_COLOR = "#ff8c00"
_BAD_COLOR = "#d62728"
#: violations the findings panel lists before "and N more"
MAX_LISTED = 8
#: QGroundControl's names of the altitude frames (QGroundControlQmlGlobal::altitudeModeShortDescription)
QGC_FRAME_NAMES = {"terrain": "Terrain Frame", "amsl": "AMSL", "relative": "Relative To Launch"}


def _mpl():
    import matplotlib

    matplotlib.use("Agg", force=True)
    import matplotlib.pyplot as plt

    return matplotlib, plt


def items_phrase(n_items: int, has_home_item: bool) -> str:
    """How many items a mission holds and how they are numbered, the same in every output."""
    if has_home_item:
        return f"{n_items} items (seq 0 home, seq 1-{n_items - 1} the mission)"
    return f"{n_items} items (seq 0-{n_items - 1})"


# ----- the data behind the figures -------------------------------------------------------------------------------
def sample_profile(report, terrain, *, step_m: float | None = None) -> dict:
    """The flown path sampled along its horizontal distance by the flight model
    (:func:`nica_mission.flight.legs.sample`): terrain, conservative terrain and flown altitude.

    Returns arrays ``dist_m``, ``ground_m`` (bilinear), ``top_m`` (quad maximum), ``alt_m`` (flown AMSL),
    ``clearance_m`` (flown minus conservative terrain), ``lat_deg``, ``lon_deg``; per flown point (every
    polyline's points in order) ``points`` and ``point_dist_m``; per polyline ``path_start_m`` and
    ``path_end_m``.
    """
    from .flight.legs import sample
    from .flight.model import legs_of

    pairs = [(a, b) for path in report.paths for a, b in zip(path[:-1], path[1:])]
    empty = np.zeros(0)
    if not pairs:
        return {"dist_m": empty, "ground_m": empty, "top_m": empty, "alt_m": empty, "clearance_m": empty,
                "leg": np.zeros(0, int),
                "lat_deg": empty, "lon_deg": empty, "point_dist_m": empty, "points": [], "path_start_m": [],
                "path_end_m": []}
    step = step_m or max(5.0, 0.25 * terrain.cell_size_m)
    s = sample(terrain, legs_of(pairs, report.flown.ground_grid_m, report.flown.follower),
               step_cells=step / terrain.cell_size_m)
    ends = np.concatenate(([0.0], np.cumsum(s.leg_length_m)))
    points, dists, starts, stops, k = [], [], [], [], 0
    for path in report.paths:
        starts.append(float(ends[k]))
        for j, p in enumerate(path):
            points.append(p)
            dists.append(float(ends[k + j]) if j else float(ends[k]))
        k += len(path) - 1
        stops.append(float(ends[k]))
    return {"dist_m": s.dist_m, "ground_m": s.ground_m, "top_m": s.top_m, "alt_m": s.alt_m,
            "clearance_m": s.alt_m - s.top_m, "lat_deg": s.lat_deg, "lon_deg": s.lon_deg, "leg": s.leg,
            "point_dist_m": np.array(dists), "points": points, "path_start_m": starts, "path_end_m": stops}


def flown_state(clearance_m: np.ndarray, limit_m: float) -> np.ndarray:
    """Per sample: 0 clear, 1 below the clearance limit, 2 in the terrain (below the conservative terrain)."""
    c = np.nan_to_num(np.asarray(clearance_m, float), nan=-np.inf)
    return np.where(c < 0, 2, np.where(c < limit_m - 1e-6, 1, 0))


def violation_groups(report) -> list[dict]:
    """The report's violations numbered V1, V2, ... in its order, grouped by position (one marker per place)."""
    groups: dict = {}
    for n, v in enumerate(report.violations, 1):
        if v.lat_deg is None:
            continue
        key = (round(v.lat_deg, 6), round(v.lon_deg, 6))
        g = groups.setdefault(key, {"numbers": [], "violations": [], "lat_deg": v.lat_deg, "lon_deg": v.lon_deg})
        g["numbers"].append(n)
        g["violations"].append(v)
    for g in groups.values():
        g["label"] = ",".join(f"V{n}" for n in g["numbers"])
    return list(groups.values())


def short_violation(v, limits) -> str:
    """A violation in a few words, with the number stdout gives (``Violation.describe``)."""
    if v.kind == "clearance" and v.margin is not None:
        c = limits.clearance_m + v.margin
        return (f"{-c:.0f} m into the terrain" if c < 0 else
                f"{c:.0f} m above the terrain (S_d {limits.clearance_m:g})")
    if v.margin is not None:
        return f"{v.kind} {-v.margin:.{2 if v.unit == 'deg' else 0}f} {v.unit} over"
    return v.kind


def figure_data(mission, terrain, report) -> dict:
    """Everything :func:`mission_figure` draws, from the report and the flight model: the profile samples
    (:func:`sample_profile`), their state (:func:`flown_state`), the item labels (seq, distance, altitude), the
    takeoff climbs and landing descents, the highest flown point, the violation groups with their positions on
    the profile, and the findings lines."""
    lim = report.limits
    prof = sample_profile(report, terrain)
    state = flown_state(prof["clearance_m"], lim.clearance_m)
    # A fixed wing's climb-out and glide meet the ground: S_d does not apply there (flight.checks), only
    # staying out of the terrain, which the report judges; they are drawn as flown, red only where it failed.
    pairs = [(a, b) for path in report.paths for a, b in zip(path[:-1], path[1:])]
    if pairs and prof["leg"].size:
        failed = {v.leg for v in report.violations if v.kind == "clearance" and ("climb-out" in v.message
                                                                              or "glide slope" in v.message)}
        state = state.copy()
        for k, (a, b) in enumerate(pairs):
            if not (a.role == "ground" or b.role == "touchdown"):
                continue
            idx = np.flatnonzero(prof["leg"] == k)
            if not idx.size:
                continue
            # judged where it is above the conservative terrain at its ground end (flight.checks)
            exempt = prof["top_m"][idx[0] if a.role == "ground" else idx[-1]]
            into = (prof["clearance_m"][idx] < 0) & (prof["alt_m"][idx] > exempt)
            state[idx] = np.where(into & ((a.seq, b.seq) in failed), 2, 0)
    labels, seen = [], set()
    for p, d in zip(prof["points"], prof["point_dist_m"]):
        if p.seq in seen:
            continue
        seen.add(p.seq)
        labels.append({"seq": p.seq, "dist_m": float(d), "alt_amsl_m": p.alt_amsl_m, "lat_deg": p.lat_deg,
                       "lon_deg": p.lon_deg, "role": p.role})
    climbs = [{"dist_m": prof["path_start_m"][i], "from_m": g.alt_amsl_m, "to_m": path[0].alt_amsl_m}
              for i, (g, path) in enumerate(zip(report.flown.takeoffs, report.paths))]
    descents = []
    for td in report.touchdowns:
        i = next((i for i, path in enumerate(report.paths) if path[-1].seq == td.seq), len(report.paths) - 1)
        if i >= 0:
            descents.append({"seq": td.seq, "dist_m": prof["path_end_m"][i], "from_m": report.paths[i][-1].alt_amsl_m,
                             "to_m": td.alt_amsl_m})
    highest = None
    if prof["alt_m"].size:
        k = int(np.nanargmax(prof["alt_m"]))
        highest = {"dist_m": float(prof["dist_m"][k]), "alt_amsl_m": float(report.max_amsl_m)}
    groups = violation_groups(report)
    if groups and prof["dist_m"].size:
        d, z = _place_on_profile([(g["lat_deg"], g["lon_deg"]) for g in groups], prof, terrain)
        for g, dd, zz in zip(groups, d, z):
            alt = g["violations"][0].alt_amsl_m
            g["dist_m"], g["alt_amsl_m"] = float(dd), float(alt if alt is not None and math.isfinite(alt) else zz)
            g["short"] = "; ".join(dict.fromkeys(short_violation(v, lim) for v in g["violations"]))
    return {"profile": prof, "state": state, "items": labels, "climbs": climbs, "descents": descents,
            "highest": highest, "violations": groups, "findings": findings(mission, report),
            "fence": getattr(mission, "fence", None)}


def findings(mission, report, *, planned_time_s: float | None = None, max_listed: int = MAX_LISTED) -> list[str]:
    """The figure's findings panel, line by line: the report's figures and its violations as ``validate``
    prints them (``Violation.describe``), the first ``max_listed`` and then "and N more"."""
    from .mavlink import FRAME_KIND, MAV_CMD_NAV_WAYPOINT, POSITIONED

    lim = report.limits
    items = mission.mission_items
    n_wp = sum(it.command == MAV_CMD_NAV_WAYPOINT for it in items)
    frames = sorted({FRAME_KIND[it.frame] for it in items if it.command in POSITIONED and it.frame in FRAME_KIND})
    lines = [f"{items_phrase(len(mission.items), mission.has_home_item)}, {n_wp} of them NAV_WAYPOINT",
             f"{report.autopilot}, {report.vehicle_type.replace('_', ' ')}; frame: "
             + ", ".join(f"{f} (QGC: {QGC_FRAME_NAMES[f]})" for f in frames)]
    t = report.flight_time_s
    lines.append(f"flown {report.length_m / 1000:.1f} km" + (f", flight time {_hms(t)} (flight model)" if t else ""))
    if planned_time_s is not None:
        lines.append(f"optimizer's best curve: {planned_time_s:,.0f} s (its own time model of the curve, before "
                     f"conversion to items)")
    mc = report.min_clearance_m
    lines.append(f"min clearance {mc:,.1f} m above the conservative terrain (S_d {lim.clearance_m:g} m)" if mc >= 0
                 else f"min clearance: {-mc:,.1f} m into the conservative terrain (S_d {lim.clearance_m:g} m)")
    ceiling = f" (ceiling {lim.ceiling_amsl_m:,.0f} m AMSL: a limit)" if lim.ceiling_amsl_m is not None else ""
    lines.append(f"max altitude {report.max_amsl_m:,.0f} m AMSL flown{ceiling}")
    turn = f" (limit {lim.max_turn_deg:g})" if lim.max_turn_deg is not None else ""
    lines.append(f"max turn {report.max_turn_deg:.1f} deg{turn}")
    if lim.max_agl_m is not None:
        lines.append(f"max AGL {report.max_agl_m:,.1f} m above the lowest terrain (band {lim.clearance_m:g}-"
                     f"{lim.max_agl_m:g} m: a limit)")
    if lim.max_flight_time_s is not None:
        lines.append(f"endurance {lim.max_flight_time_s:,.0f} s, reserve {lim.reserve_s:,.0f} s: a limit")
    if lim.via:
        lines.append(f"via points: {len(lim.via)}, checked passed in order and held")
    if report.ok:
        lines.append("validate: OK, no violation")
    else:
        lines.append(f"validate: {len(report.violations)} violation(s)")
        for n, v in enumerate(report.violations[:max_listed], 1):
            lines.append(f"V{n} {v.describe()}")
        if len(report.violations) > max_listed:
            lines.append(f"and {len(report.violations) - max_listed} more")
    lines += [f"note: {n}" for n in report.notes]
    return lines


def _hms(s: float) -> str:
    m, sec = divmod(int(round(s)), 60)
    h, m = divmod(m, 60)
    return f"{s:,.0f} s ({h}:{m:02d}:{sec:02d})"


def _place_on_profile(latlons, prof, terrain):
    """Distance along the flown path and altitude of each (lat, lon): the nearest profile sample."""
    x, y = terrain.local_from_latlon(prof["lat_deg"], prof["lon_deg"])
    x, y = np.asarray(x), np.asarray(y)
    out_d, out_z = [], []
    for lat, lon in latlons:
        vx, vy = terrain.local_from_latlon(lat, lon)
        i = int(np.argmin(np.hypot(x - float(vx), y - float(vy))))
        out_d.append(prof["dist_m"][i])
        out_z.append(prof["alt_m"][i])
    return np.array(out_d), np.array(out_z, float)


def spread(x, min_gap: float, lo: float, hi: float) -> np.ndarray:
    """Positions as near to ``x`` (sorted or not) as possible, at least ``min_gap`` apart, inside [lo, hi]:
    where label anchors go so that labels do not overlap (order kept)."""
    x = np.asarray(x, float)
    order = np.argsort(x, kind="stable")
    y = x[order].copy()
    n = y.size
    if n == 0:
        return y
    min_gap = min(min_gap, (hi - lo) / max(n - 1, 1))
    for _ in range(50):   # forward and backward passes until nothing moves
        y[0] = max(y[0], lo)
        for i in range(1, n):
            y[i] = max(y[i], y[i - 1] + min_gap)
        y[-1] = min(y[-1], hi)
        for i in range(n - 2, -1, -1):
            y[i] = min(y[i], y[i + 1] - min_gap)
        if y[0] >= lo - 1e-9:
            break
    out = np.empty(n)
    out[order] = y
    return out


def label_lanes(candidates, x_frac, width_pt: float, fontsize: float = 8.0):
    """Texts, lanes and x positions (axes fractions) for labels along the top of a panel ``width_pt`` wide,
    none overlapping another on its lane: the first of ``candidates`` (lists of texts, longest first) that fits
    on one lane, else on two alternating lanes; the last candidate on two lanes, squeezed, if none fits."""
    x = np.asarray(x_frac, float)
    order = np.argsort(x, kind="stable")
    for texts in candidates:
        width = max(len(t) for t in texts) * fontsize * 0.62 / width_pt + 0.01
        for n_lanes in (1, 2):
            lanes = np.empty(x.size, int)
            lanes[order] = np.arange(x.size) % n_lanes
            if max(np.sum(lanes == k) for k in range(n_lanes)) * width <= 1.0:
                pos = np.empty(x.size)
                for k in range(n_lanes):
                    m = lanes == k
                    if m.any():
                        pos[m] = spread(x[m], width, width / 2, 1.0 - width / 2)
                return list(texts), lanes, pos
    texts = list(candidates[-1])
    lanes = np.empty(x.size, int)
    lanes[order] = np.arange(x.size) % 2
    pos = np.empty(x.size)
    for k in range(2):
        m = lanes == k
        if m.any():
            pos[m] = spread(x[m], 1.0 / max(m.sum(), 1), 0.02, 0.98)
    return texts, lanes, pos


def thin_labels(xy, min_gap: float, keep=()) -> list[int]:
    """Indices of the points to label so that no two labels are closer than ``min_gap`` (in the units of
    ``xy``, e.g. axes fractions); the ``keep`` indices first, then the others in order."""
    xy = np.asarray(xy, float).reshape(-1, 2)
    chosen: list[int] = []
    for i in [*keep, *[i for i in range(len(xy)) if i not in set(keep)]]:
        if all(np.hypot(*(xy[i] - xy[j])) >= min_gap for j in chosen):
            chosen.append(i)
    return sorted(chosen)


# ----- map ------------------------------------------------------------------------------------------------------
def _affine(t, col, row):
    """Pixel (col, row) -> DTM CRS through the affine transform (written out: affine's ``*`` is deprecated)."""
    return t.c + t.a * col + t.b * row, t.f + t.d * col + t.e * row


def _xy_dtm(terrain, lat, lon):
    """WGS84 -> the DTM's own CRS coordinates (degrees for the shipped, geographic DTMs)."""
    u, v = terrain.pixel_from_latlon(np.asarray(lat, float), np.asarray(lon, float))
    X, Y = _affine(terrain.transform, np.asarray(u) + 0.5, np.asarray(v) + 0.5)
    return np.asarray(X), np.asarray(Y)


def _crop(terrain, lat, lon, margin_frac=0.12, min_cells=6, min_aspect=0.75):
    """Row/column window of the DTM around the positions (with a margin), as slices; grown in its short
    direction so the map is at least ``min_aspect`` as wide as high (and as high as wide) on the ground."""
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


def terrain_map(ax, terrain, lat, lon, *, colorbar: bool = True):
    """The hillshaded DTM around the positions (lat, lon arrays); returns the map's (left, right, bottom, top).

    The colour scale starts a fifth of the relief below the lowest cell, so the lowest terrain is mid-blue
    rather than near-black and the markers drawn on it stay visible."""
    from matplotlib.colors import LightSource, Normalize

    _, plt = _mpl()
    rs, cs = _crop(terrain, lat, lon)
    h = terrain.heights_m[rs, cs]
    finite = np.isfinite(h)
    fill = np.where(finite, h, np.nanmin(h) if finite.any() else 0.0)
    lo, hi = float(np.nanmin(h)), float(np.nanmax(h))
    norm = Normalize(lo - 0.2 * (hi - lo + 1.0), hi)
    ls = LightSource(azdeg=315, altdeg=40)
    cell = terrain.cell_size_m
    rgb = ls.shade(fill, cmap=plt.get_cmap("gist_earth"), norm=norm, blend_mode="soft", vert_exag=2.0,
                   dx=cell, dy=cell)
    t = terrain.transform
    left, top = _affine(t, cs.start, rs.start)
    right, bottom = _affine(t, cs.stop, rs.stop)
    ax.imshow(rgb, extent=(left, right, bottom, top), origin="upper", interpolation="bilinear")
    if colorbar:
        sm = plt.cm.ScalarMappable(norm=Normalize(lo, hi), cmap=_truncated_cmap(plt, norm, lo, hi))
        cb = ax.figure.colorbar(sm, ax=ax, fraction=0.04, pad=0.02, shrink=0.9)
        cb.set_label("terrain, m AMSL")
        cb.ax.tick_params(labelsize=8)
    map_axes(ax, left, right, bottom, top, geographic=terrain.crs.is_geographic)
    return left, right, bottom, top


def _truncated_cmap(plt, norm, lo, hi):
    from matplotlib.colors import ListedColormap

    base = plt.get_cmap("gist_earth")
    return ListedColormap(base(np.linspace(norm(lo), 1.0, 256)))


def _coloured_line(ax, x, y, state, *, lw=2.0, zorder=4, labels=True):
    """A line drawn blue where ``state`` is 0, orange where 1 (below S_d) and red where 2 (in the terrain)."""
    x, y = np.asarray(x, float), np.asarray(y, float)
    ax.plot(x, y, color=_PATH_COLOR, lw=lw, zorder=zorder, label="flown path" if labels else None)
    for level, color, width, name in ((1, _LOW_COLOR, lw + 1.0, "below the clearance S_d"),
                                      (2, _BAD_COLOR, lw + 1.8, "in the terrain")):
        mask = state >= level
        if not mask.any():
            continue
        # widen each stretch by a sample on either side so that a short one still shows
        grown = mask | np.r_[mask[1:], False] | np.r_[False, mask[:-1]]
        ax.plot(np.where(grown, x, np.nan), np.where(grown, y, np.nan), color=color, lw=width,
                zorder=zorder + 0.1 * level, solid_capstyle="round", label=name if labels else None)


def draw_map(ax, terrain, report, *, data: dict, title: str | None = None, colorbar: bool = True):
    """The map panel; ``data`` is :func:`figure_data`'s."""
    lat, lon = _all_latlon(report)
    left, right, bottom, top = terrain_map(ax, terrain, lat, lon, colorbar=colorbar)
    prof = data["profile"]
    if prof["dist_m"].size:
        X, Y = _xy_dtm(terrain, prof["lat_deg"], prof["lon_deg"])
        ax.plot(X, Y, color="white", lw=4.2, solid_capstyle="round", zorder=3)
        _coloured_line(ax, X, Y, data["state"])
    draw_zones(ax, terrain, report.limits.airspace, data.get("fence"))
    _item_markers(ax, terrain, data["items"], (left, right, bottom, top))
    home = report.home
    if any(home[:2]):
        X, Y = _xy_dtm(terrain, [home[0]], [home[1]])
        ax.plot(X, Y, "^", ms=13, mfc="#2ca02c", mec="white", mew=1.6, zorder=8, label="launch / home")
    for p in report.touchdowns:
        X, Y = _xy_dtm(terrain, [p.lat_deg], [p.lon_deg])
        ax.plot(X, Y, "s", ms=11, mfc="#ff7f0e", mec="white", mew=1.6, zorder=8, label="landing")
    if report.limits.via:
        vlat, vlon, _ = zip(*report.limits.via)
        X, Y = _xy_dtm(terrain, vlat, vlon)
        ax.plot(X, Y, "D", ms=9, mfc="none", mec="#7b2cbf", mew=1.8, zorder=8, ls="none",
                label="via points (in order)")
    _violation_markers_map(ax, terrain, data["violations"], (left, right, bottom, top))
    corners = _free_corners(*_xy_dtm(terrain, lat, lon), left, right, bottom, top)
    _scale_bar(ax, terrain, left, right, bottom, top, corners[0])
    _map_legend(ax)
    ax.set_title(title or "map: flown path over the hillshaded DTM", fontsize=11)


_ZONE_COLOR, _AREA_COLOR = "#c2185b", "#1b5e20"


def draw_zones(ax, terrain, airspace=None, fence=None) -> None:
    """Outlines of the no-fly zones (solid; a volume dotted, labelled with its floor and ceiling), the
    operating area (green) and, dashed, their buffer (nica_mission.airspace); without a spec's airspace the
    mission's own geofence. Drawn under the path, over the terrain."""
    from .airspace import Airspace, LocalAirspace, Zone

    if airspace is None and fence is not None and not fence.empty:
        airspace = Airspace(tuple(Zone(f"fence polygon {i}", vertices=p.vertices)
                                  for i, p in enumerate(fence.polygons, 1) if not p.inclusion)
                            + tuple(Zone(f"fence circle {i}", center=c.center, radius_m=c.radius_m)
                                    for i, c in enumerate(fence.circles, 1) if not c.inclusion),
                            tuple(Zone(f"fence inclusion {i}", vertices=p.vertices)
                                  for i, p in enumerate(fence.polygons, 1) if p.inclusion))
    if airspace is None or airspace.empty:
        return
    local = LocalAirspace.build(airspace, terrain)
    ang = np.linspace(0.0, 2 * np.pi, 181)
    outlines = []
    for lz in local.zones:
        if lz.zone.is_circle:
            x, y = lz.cx + lz.zone.radius_m * np.cos(ang), lz.cy + lz.zone.radius_m * np.sin(ang)
        else:
            x, y = np.r_[lz.vx, lz.vx[:1]], np.r_[lz.vy, lz.vy[:1]]
        outlines.append((lz, x, y))
        lat, lon = terrain.latlon_from_local(x, y)
        X, Y = _xy_dtm(terrain, lat, lon)
        color = _AREA_COLOR if lz.inclusion else _ZONE_COLOR
        label = ("operating area" if lz.inclusion else "no-fly volume (floor/ceiling)" if lz.zone.is_volume
                 else "no-fly zone")
        ax.plot(X, Y, color=color, lw=1.6, ls=":" if lz.zone.is_volume else "-", zorder=2.6, label=label)
        if not lz.inclusion:
            ax.fill(X, Y, color=color, alpha=0.12 if not lz.zone.is_volume else 0.06, lw=0, zorder=2.5)
            band = ""
            if lz.zone.is_volume:
                lo = "GND" if lz.zone.floor_amsl_m is None else f"{lz.zone.floor_amsl_m:,.0f}"
                hi = "" if lz.zone.ceiling_amsl_m is None else f"{lz.zone.ceiling_amsl_m:,.0f}"
                band = f"\n{lo}-{hi} m AMSL"
            ax.annotate(lz.zone.name + band, (float(np.mean(X[:-1])), float(np.mean(Y[:-1]))), ha="center",
                        va="center", fontsize=7, color=color, zorder=2.7,
                        bbox=dict(boxstyle="round,pad=0.15", fc="white", ec="none", alpha=0.6))
    buf = airspace.buffer_m
    if buf > 0:
        # the buffered boundary: the level set of the distance to each zone, on a local grid around it
        for lz, x, y in outlines:
            pad = 2 * buf + 0.05 * max(np.ptp(x), np.ptp(y))
            gx, gy = np.meshgrid(np.linspace(x.min() - pad, x.max() + pad, 160),
                                 np.linspace(y.min() - pad, y.max() + pad, 160))
            lat, lon = terrain.latlon_from_local(gx, gy)
            X, Y = _xy_dtm(terrain, lat, lon)
            level = -buf if lz.inclusion else buf
            ax.contour(X.reshape(gx.shape), Y.reshape(gx.shape), lz.signed_distance_m(gx, gy), levels=[level],
                       colors=[_AREA_COLOR if lz.inclusion else _ZONE_COLOR], linewidths=0.9,
                       linestyles="--", zorder=2.6)
        ax.plot([], [], color=_ZONE_COLOR, lw=0.9, ls="--", label=f"buffer {buf:g} m")


def _map_legend(ax):
    """Below the map, outside it: a legend inside would hide part of the route on some map."""
    handles, labels = ax.get_legend_handles_labels()
    uniq = dict(zip(labels, handles))
    ax.legend(uniq.values(), uniq.keys(), loc="upper center", bbox_to_anchor=(0.5, -0.1), ncol=3, fontsize=8,
              frameon=False)


def _item_markers(ax, terrain, items, extent):
    if not items:
        return
    left, right, bottom, top = extent
    X, Y = _xy_dtm(terrain, [i["lat_deg"] for i in items], [i["lon_deg"] for i in items])
    ax.plot(X, Y, "o", ms=4.5, mfc="white", mec=_PATH_COLOR, mew=1.2, zorder=6, ls="none",
            label="items (seq numbers)")
    frac = np.column_stack([(X - left) / (right - left), (Y - bottom) / (top - bottom)])
    for i in thin_labels(frac, 0.045, keep=(0, len(items) - 1)):
        ax.annotate(str(items[i]["seq"]), (X[i], Y[i]), xytext=(4, 3), textcoords="offset points", fontsize=7,
                    color="black", zorder=7, bbox=dict(boxstyle="round,pad=0.1", fc="white", ec="none",
                                                       alpha=0.75))


def _violation_markers_map(ax, terrain, groups, extent):
    if not groups:
        return
    left, right, bottom, top = extent
    X, Y = _xy_dtm(terrain, [g["lat_deg"] for g in groups], [g["lon_deg"] for g in groups])
    ax.plot(X, Y, "X", ms=12, mfc=_BAD_COLOR, mec="white", mew=1.2, zorder=9, ls="none", label="violation")
    # Labels beside their markers, spread apart vertically so that none overlaps another.
    fx = (X - left) / (right - left)
    ly = spread((Y - bottom) / (top - bottom) + 0.09, 0.07, 0.04, 0.96)
    for x, y, f, yy, g in zip(X, Y, fx, ly, groups):
        right_side = f < 0.8
        ax.annotate(g["label"], (x, y), xytext=(min(f + 0.04, 0.97) if right_side else f - 0.04, yy),
                    textcoords="axes fraction", ha="left" if right_side else "right", va="center", fontsize=8,
                    color=_BAD_COLOR, weight="bold", zorder=10,
                    bbox=dict(boxstyle="round,pad=0.2", fc="white", ec=_BAD_COLOR, alpha=0.9),
                    arrowprops=dict(arrowstyle="-", color=_BAD_COLOR, lw=0.8))


def map_axes(ax, left, right, bottom, top, *, geographic: bool) -> None:
    """Limits, true-to-ground aspect and axis labels of a map in the DTM's CRS."""
    ax.set_xlim(left, right)
    ax.set_ylim(bottom, top)
    if geographic:
        mid = 0.5 * (top + bottom)
        ax.set_aspect(1.0 / max(0.05, math.cos(math.radians(mid))))
        ax.set_xlabel("longitude, deg")
        ax.set_ylabel("latitude, deg")
    else:
        ax.set_aspect("equal")
        ax.set_xlabel("easting, m")
        ax.set_ylabel("northing, m")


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


# ----- profile and clearance strip ----------------------------------------------------------------------------
def draw_profile(ax, terrain, report, *, data: dict):
    prof = data["profile"]
    d = prof["dist_m"] / 1000.0
    if d.size == 0:
        ax.text(0.5, 0.5, "no flown legs", ha="center", va="center", transform=ax.transAxes)
        return
    lim = report.limits
    g, q, z = prof["ground_m"], prof["top_m"], prof["alt_m"]
    climbs, descents = data["climbs"], data["descents"]
    lows = [float(np.nanmin(g))] + [c["from_m"] for c in climbs] + [c["to_m"] for c in descents]
    low = min(v for v in lows if math.isfinite(v))
    high = max(float(np.nanmax(z)), float(np.nanmax(q)) + lim.clearance_m)
    ceiling = lim.ceiling_amsl_m
    show_ceiling = ceiling is not None and ceiling < high + 0.5 * (high - low)
    if show_ceiling:
        high = max(high, ceiling)
    floor = low - 0.06 * (high - low + 1.0)
    ax.fill_between(d, floor, g, color="#b5a27a", alpha=0.9, lw=0, label="terrain (DTM, bilinear)")
    ax.plot(d, q, color="#5b4a2a", lw=0.8, label="conservative terrain (cell-quad max)")
    if lim.clearance_m > 0:
        ax.fill_between(d, q, q + lim.clearance_m, color="#ff9f1c", alpha=0.25, lw=0,
                        label=f"clearance band S_d = {lim.clearance_m:g} m")
    if lim.max_agl_m is not None:
        lowest = terrain.quad_min_at_pixel(*terrain.pixel_from_latlon(prof["lat_deg"], prof["lon_deg"]))
        ax.plot(d, np.where(np.isfinite(lowest), lowest + lim.max_agl_m, np.nan), color="#7b2cbf", lw=1.0,
                ls=(0, (4, 2)), label=f"band top: lowest terrain (cell-quad min) + max AGL {lim.max_agl_m:g} m")
    _coloured_line(ax, d, z, data["state"])
    for c in climbs:
        x = c["dist_m"] / 1000.0
        if c["to_m"] - c["from_m"] > 0.01:   # (a fixed wing's climb-out is a flown leg, drawn above)
            ax.plot([x, x], [c["from_m"], c["to_m"]], color=_PATH_COLOR, lw=2.0, ls=(0, (2, 1)),
                    label="takeoff climb / landing descent (vertical, as modelled)")
        ax.plot(x, c["from_m"], "^", ms=12, mfc="#2ca02c", mec="white", mew=1.5, zorder=8, label="launch")
    for c in descents:
        x = c["dist_m"] / 1000.0
        if c["from_m"] - c["to_m"] > 0.01:
            ax.plot([x, x], [c["from_m"], c["to_m"]], color=_PATH_COLOR, lw=2.0, ls=(0, (2, 1)))
        ax.plot(x, c["to_m"], "s", ms=10, mfc="#ff7f0e", mec="white", mew=1.5, zorder=8, label="landing")
    items = data["items"]
    if items:
        xs = np.array([i["dist_m"] for i in items]) / 1000.0
        zs = np.array([i["alt_amsl_m"] for i in items])
        ax.plot(xs, zs, "o", ms=4.0, mfc="white", mec=_PATH_COLOR, mew=1.1, zorder=6, ls="none",
                label="items (seq numbers)")
        span = (d[-1] - d[0]) or 1.0
        frac = np.column_stack([(xs - d[0]) / span, np.zeros_like(xs)])
        for i in thin_labels(frac, 0.022, keep=(0, len(items) - 1)):
            ax.annotate(str(items[i]["seq"]), (xs[i], zs[i]), xytext=(0, 5), textcoords="offset points",
                        ha="center", va="bottom", fontsize=7, zorder=7)
    hi_pt = data["highest"]
    if hi_pt:
        ax.annotate(f"highest flown {hi_pt['alt_amsl_m']:,.0f} m", (hi_pt["dist_m"] / 1000.0, hi_pt["alt_amsl_m"]),
                    xytext=(14, 7), textcoords="offset points", ha="left", fontsize=8, color=_PATH_COLOR,
                    arrowprops=dict(arrowstyle="-", color=_PATH_COLOR, lw=0.8))
    top = high + 0.16 * (high - floor)   # room for the violation labels and the highest-point label
    if show_ceiling:
        ax.axhline(ceiling, color=_BAD_COLOR, ls="--", lw=1.0, label=f"ceiling {ceiling:,.0f} m AMSL (limit)")
    elif ceiling is not None:
        ax.text(0.995, 0.985, f"ceiling {ceiling:,.0f} m AMSL (limit): above the plot", transform=ax.transAxes,
                ha="right", va="top", fontsize=8, color=_BAD_COLOR)
    groups = data["violations"]
    if groups:
        vx = np.array([gr["dist_m"] for gr in groups]) / 1000.0
        vz = np.array([gr["alt_amsl_m"] for gr in groups])
        ax.plot(vx, vz, "X", ms=12, mfc=_BAD_COLOR, mec="white", mew=1.2, zorder=9, ls="none", label="violation")
        span = (d[-1] - d[0]) or 1.0
        full = [f"{gr['label']} seq {gr['violations'][0].seq}: {gr['short']}" for gr in groups]
        texts, lanes, lx = label_lanes([full, [gr["label"] for gr in groups]], (vx - d[0]) / span,
                                       ax.figure.get_figwidth() * 0.72 * 72.0)
        for x, y, fx, lane, text in zip(vx, vz, lx, lanes, texts):
            ax.annotate(text, (x, y), xytext=(fx, 0.955 - 0.075 * lane), textcoords="axes fraction", ha="center",
                        va="top", fontsize=8, color=_BAD_COLOR, weight="bold", zorder=10,
                        bbox=dict(boxstyle="round,pad=0.2", fc="white", ec=_BAD_COLOR, alpha=0.9),
                        arrowprops=dict(arrowstyle="-", color=_BAD_COLOR, lw=0.8))
    if report.vehicle_type == "fixed_wing":
        # centred: the launch and landing markers sit at the ends
        ax.text(0.5, 0.02, "fixed wing: climb-out towards the first waypoint and glide slope from the last one, "
                "as ArduPlane flies them; they meet the ground, so they are judged against the terrain, not S_d",
                transform=ax.transAxes,
                fontsize=7.5, style="italic", ha="center", va="bottom", bbox=dict(fc="white", ec="none", alpha=0.7))
    ax.set_ylim(floor, top)
    pad = 0.012 * ((d[-1] - d[0]) or 1.0)
    ax.set_xlim(d[0] - pad, d[-1] + pad)
    ax.set_ylabel("altitude, m AMSL")
    ax.tick_params(labelbottom=False)
    status = "OK" if report.ok else f"{len(report.violations)} violation(s)"
    ax.set_title(f"altitude profile as flown: min clearance {report.min_clearance_m:,.0f} m "
                 f"(S_d {lim.clearance_m:g} m), {status}", fontsize=11)
    handles, labels = ax.get_legend_handles_labels()
    uniq = dict(zip(labels, handles))
    ax.legend(uniq.values(), uniq.keys(), loc="upper left", bbox_to_anchor=(1.005, 1.0), fontsize=8,
              borderaxespad=0.0)
    ax.grid(alpha=0.25)


def _clearance_strip(ax, d, clearance, limit_m: float, label: str) -> None:
    """Height above the terrain against S_d and 0: orange below S_d, red below the terrain."""
    ax.plot(d, clearance, color=_PATH_COLOR, lw=1.5, label=label)
    ax.fill_between(d, np.minimum(clearance, limit_m), limit_m, where=clearance < limit_m, color=_LOW_COLOR,
                    alpha=0.4, lw=0, interpolate=True)
    ax.fill_between(d, np.minimum(clearance, 0.0), 0.0, where=clearance < 0, color=_BAD_COLOR, alpha=0.6, lw=0,
                    interpolate=True)
    ax.axhline(limit_m, color=_LOW_COLOR, ls="--", lw=1.0, label=f"S_d {limit_m:g} m")
    ax.axhline(0.0, color="#5b4a2a", lw=1.0, label="terrain (0 m)")


def draw_clearance(ax, report, *, data: dict):
    """The flown height above the conservative terrain along the path, against S_d and 0 (the terrain)."""
    prof = data["profile"]
    d = prof["dist_m"] / 1000.0
    lim = report.limits
    c = prof["clearance_m"]
    ax.set_xlabel("horizontal distance flown, km")
    ax.set_ylabel("clearance, m")
    if d.size == 0:
        return
    _clearance_strip(ax, d, c, lim.clearance_m, "height above the conservative terrain")
    lo = min(0.0, float(np.nanmin(c)))
    hi = max(float(np.nanmax(c)), lim.clearance_m)
    ax.set_ylim(lo - 0.1 * (hi - lo + 1.0), hi + 0.1 * (hi - lo + 1.0))
    for gr in data["violations"]:
        ax.axvline(gr["dist_m"] / 1000.0, color=_BAD_COLOR, lw=0.8, alpha=0.7)
    k = int(np.nanargmin(c))
    near_end = d[k] > d[0] + 0.85 * ((d[-1] - d[0]) or 1.0)
    ax.annotate(f"min {report.min_clearance_m:,.0f} m", (d[k], c[k]), xytext=(-8 if near_end else 8, 0),
                textcoords="offset points", ha="right" if near_end else "left", va="center", fontsize=8,
                color=_BAD_COLOR if report.min_clearance_m < lim.clearance_m else _PATH_COLOR,
                bbox=dict(boxstyle="round,pad=0.15", fc="white", ec="none", alpha=0.8))
    ax.legend(loc="upper left", bbox_to_anchor=(1.005, 1.0), fontsize=8, borderaxespad=0.0)
    ax.grid(alpha=0.25)


def draw_findings(ax, lines, *, width_chars: int = 62, height_pt: float = 400.0, title: str = "findings"):
    """Lines of text in a panel of its own (``height_pt`` high), wrapped; violation lines in red. Lines are
    spaced in points, at a size that fits them all (down to 6 pt; below that the last ones are left out and
    counted)."""
    ax.axis("off")
    ax.set_title(title, fontsize=11, loc="left")
    size = 8.5
    while True:
        width = int(width_chars * 8.5 / size)
        out = []
        for line in lines:
            bad = line.startswith(("V", "B", "and ", "validate: ")) and "OK" not in line
            out += [(part, bad) for part in textwrap.wrap(line, width, subsequent_indent="    ")]
        if len(out) * size * 1.3 <= height_pt or size <= 6.0:
            break
        size -= 0.5
    fit = int(height_pt // (size * 1.3))
    if len(out) > fit:
        out = out[:max(fit - 1, 0)] + [(f"... and {len(out) - fit + 1} more lines", True)]
    for k, (text, bad) in enumerate(out):
        ax.annotate(text, (0.0, 1.0), xycoords="axes fraction", xytext=(0.0, -k * size * 1.3),
                    textcoords="offset points", va="top", ha="left", fontsize=size, family="DejaVu Sans Mono",
                    color=_BAD_COLOR if bad else "black")


# ----- convergence -----------------------------------------------------------------------------------------------
def draw_convergence(ax, history_best, history_mean=None, history_maxcv=None, *, algorithm: str = "",
                     mission_time_s: float | None = None, agl_weight_s_per_m: float = 0.0):
    """Best cost per iteration on a linear scale once feasible (infeasible iterations shaded) and, under it,
    best and population mean on a log scale, where the penalised infeasible costs show. The best is the
    optimizer's model of the curve's mission time; ``mission_time_s`` (the converted mission's, from the
    flight model) is drawn beside it when given. With ``planner.agl_weight_s_per_m`` the best is the cost the
    optimizer minimises, the time plus that weight times the curve's mean AGL."""
    from matplotlib.patches import Patch

    best = np.asarray(history_best, float)
    maxcv = np.zeros(best.size) if history_maxcv is None else np.asarray(history_maxcv, float)
    it = np.arange(best.size)
    fig = ax.figure
    spec = ax.get_subplotspec()
    ax.remove()
    # the optimizers keep cost and constraint violation apart (scipy's maxcv): feasible = no violation
    feasible = maxcv <= 0
    name = f" ({algorithm})" if algorithm else ""
    if not feasible.any():   # no feasible curve: the log panel of cost and violation alone
        low = fig.add_subplot(spec)
        _log_panel(low, it, best, history_mean, maxcv)
        low.set_title(f"convergence{name}: no feasible curve (iterations 0-{best.size - 1})\n(the best curve "
                      f"still violates its constraints by {maxcv[-1]:,.1f})", fontsize=10)
        return None, low
    inner = spec.subgridspec(2, 1, height_ratios=[1.6, 1.0], hspace=0.05)
    top = fig.add_subplot(inner[0])
    low = fig.add_subplot(inner[1], sharex=top)
    if feasible.any():
        k = int(np.flatnonzero(feasible)[0])
        what = (f"optimizer's time model + {agl_weight_s_per_m:g} s per m of mean AGL" if agl_weight_s_per_m
                else "optimizer's time model")
        top.plot(it[feasible], best[feasible], color=_PATH_COLOR, lw=2.0, drawstyle="steps-post",
                 label=f"best curve ({what})")
        handles = []
        if k > 0:
            top.axvspan(0, k, color=_BAD_COLOR, alpha=0.12, lw=0)
            handles.append(Patch(color=_BAD_COLOR, alpha=0.12, label=f"no feasible curve yet (iterations 0-{k - 1})"))
        if mission_time_s is not None:
            top.axhline(mission_time_s, color="#2ca02c", ls="--", lw=1.2,
                        label=f"mission as converted: {mission_time_s:,.0f} s (flight model)")
        gain = best[k] - best[-1]
        after = f", then -{gain:,.0f} s" if gain >= 0.5 else ", no gain after"
        top.set_title(f"convergence{name}: best curve {best[-1]:,.0f} s{' of cost' if agl_weight_s_per_m else ''}"
                      f"\n(feasible from iteration {k}{after})", fontsize=10)
        values = best[feasible].tolist() + ([mission_time_s] if mission_time_s is not None else [])
        lo_v, hi_v = min(values), max(values)
        span = max(hi_v - lo_v, 0.01 * abs(lo_v), 1.0)
        top.set_ylim(lo_v - 0.15 * span, hi_v + 0.15 * span)
        top.ticklabel_format(axis="y", style="plain", useOffset=False)
        h, lab = top.get_legend_handles_labels()
        top.legend(h + handles, lab + [p.get_label() for p in handles], fontsize=7.5, loc="upper right")
    else:
        top.text(0.5, 0.5, "no feasible curve found", transform=top.transAxes, ha="center", color=_BAD_COLOR)
        top.set_title(f"convergence{name}: no feasible curve", fontsize=10)
    top.set_ylabel("mission time, s")
    top.grid(alpha=0.25)
    top.tick_params(labelbottom=False)
    _log_panel(low, it, best, history_mean, maxcv)
    return top, low


def _log_panel(low, it, best, history_mean, maxcv):
    if history_mean is not None:
        mean = np.asarray(history_mean, float)
        low.plot(it, np.where(np.isfinite(mean), mean, np.nan), color="#888888", lw=1.2, label="population mean")
    low.plot(it, best, color=_PATH_COLOR, lw=1.5, label="best")
    if (maxcv > 0).any():
        low.plot(it, np.where(maxcv > 0, maxcv, np.nan), color=_BAD_COLOR, lw=1.2, ls=":",
                 label="constraint violation of the best")
    low.set_yscale("log")
    low.set_xlabel("iteration")
    low.set_ylabel("time s, violation (log)")
    low.legend(fontsize=7, loc="center right")
    low.grid(alpha=0.25, which="both")


# ----- whole figures --------------------------------------------------------------------------------------------
def map_shape(terrain, lat, lon) -> float:
    """Height over width, on the ground, of the map :func:`terrain_map` draws around the positions."""
    rs, cs = _crop(terrain, np.asarray(lat, float), np.asarray(lon, float))
    mu, mv = _metres_per_pixel(terrain, float(np.nanmean(lat)))
    return ((rs.stop - rs.start) * mv) / max((cs.stop - cs.start) * mu, 1e-9)


def _layout(plt, has_history: bool, title: str, aspect: float = 1.0):
    """Top row: map, (convergence), findings; below, the profile over the clearance strip (shared distance).
    A wide map (``aspect`` = height / width) gets a wider column and a lower row."""
    map_w = float(np.clip(1.1 / max(aspect, 1e-3), 1.25, 2.6))
    top = [("map", map_w)] + ([("conv", 1.0)] if has_history else []) + [("text", 1.0)]
    # the top row as high as the map at its column's width needs, plus its labels and legend (inches)
    frac = float(np.clip((aspect * 5.0 * map_w * 0.85 + 1.4) / 11.5, 0.38, 0.56))
    row_h = frac / (1.0 - frac)
    fig = plt.figure(figsize=(5.0 * sum(w for _, w in top) + 1.5, 11.5), dpi=100, layout="constrained")
    fig.get_layout_engine().set(h_pad=0.06, w_pad=0.06, hspace=0.04, wspace=0.03)
    outer = fig.add_gridspec(2, 1, height_ratios=[row_h, 1.0])
    row = outer[0].subgridspec(1, len(top), width_ratios=[w for _, w in top])
    low = outer[1].subgridspec(2, 1, height_ratios=[2.7, 1.0])
    # wrapped to the page (about 0.55 em per character of DejaVu Sans at 13 pt)
    fig.suptitle(textwrap.fill(title, int(fig.get_figwidth() * 72 / (13 * 0.55))), fontsize=13)
    axes = {kind: fig.add_subplot(row[0, k]) for k, (kind, _) in enumerate(top)}
    prof = fig.add_subplot(low[0])
    axes["profile"] = prof
    axes["clearance"] = fig.add_subplot(low[1], sharex=prof)
    widths = dict(top)
    axes["text_chars"] = int(fig.get_figwidth() * widths["text"] / sum(widths.values()) * 72 / (8.5 * 0.62))
    axes["text_height_pt"] = frac * fig.get_figheight() * 72.0 - 40.0   # less the title and the padding
    return fig, axes


def mission_figure(mission, terrain, report, *, history=None, algorithm: str = "",
                   planned_time_s: float | None = None, agl_weight_s_per_m: float = 0.0):
    """The mission's figure: map, (convergence), findings above; profile and clearance strip below.

    ``history`` is ``(history_best, history_mean[, history_maxcv])`` of the optimizer (the plan result's
    ``optimize``);
    ``planned_time_s`` the optimizer's time of its best curve (defaults to the history's last best).
    """
    _, plt = _mpl()
    name = mission.name or "mission"
    status = "passes validate" if report.ok else f"{len(report.violations)} violation(s)"
    title = (f"{name}: {items_phrase(len(mission.items), mission.has_home_item)}, {report.length_m / 1000:.1f} km "
             f"flown, {report.autopilot}, {report.vehicle_type.replace('_', ' ')}: {status}  "
             f"(DTM {os.path.basename(terrain.path)})")
    fig, axes = _layout(plt, history is not None, title, map_shape(terrain, *_all_latlon(report)))
    data = figure_data(mission, terrain, report)
    if history is not None and planned_time_s is None and len(history[0]):
        feasible_end = len(history) < 3 or history[2][-1] <= 0
        planned_time_s = float(history[0][-1]) if feasible_end else None
    draw_map(axes["map"], terrain, report, data=data)
    if history is not None:
        draw_convergence(axes["conv"], *history, algorithm=algorithm, mission_time_s=report.flight_time_s,
                         agl_weight_s_per_m=agl_weight_s_per_m)
    draw_findings(axes["text"], findings(mission, report, planned_time_s=planned_time_s),
                  width_chars=axes["text_chars"], height_pt=axes["text_height_pt"])
    draw_profile(axes["profile"], terrain, report, data=data)
    draw_clearance(axes["clearance"], report, data=data)
    return fig


def curve_data(result, binding) -> dict:
    """What :func:`curve_figure` draws: the planner's best curve as it judged it (its samples, the terrain
    they must clear by S_d, the per-sample clearance deficit) and the binding constraints' positions."""
    problem = result.problem
    d = problem.details(np.asarray(result.optimize.x, float)[None, :], per_sample=True)
    s = d.samples
    pts = s.points[0]
    dist = np.concatenate(([0.0], np.cumsum(np.hypot(*np.diff(pts[:, :2], axis=0).T))))
    lat, lon = problem.terrain.latlon_from_local(pts[:, 0], pts[:, 1])
    ground = problem.terrain.height(pts[:, 0], pts[:, 1], exact=False)
    need = s.terrain_top_m[0]
    deficit = s.clearance_deficit_m[0]
    state = np.where(pts[:, 2] < need, 2, np.where(deficit > 0, 1, 0))
    return {"dist_m": dist, "lat_deg": np.asarray(lat), "lon_deg": np.asarray(lon), "alt_m": pts[:, 2],
            "ground_m": np.asarray(ground), "terrain_top_m": need, "deficit_m": deficit, "state": state,
            "binding": list(binding)}


def curve_figure(result, binding, *, algorithm: str = ""):
    """A plan with no feasible trajectory: the planner's best curve, where it breaks which constraint (the
    ``binding`` list of :func:`nica_mission.infeasible.binding_constraints`, as ``plan`` prints it) and the
    convergence. Drawn from the planner's own evaluation: there is no mission to fly."""
    _, plt = _mpl()
    spec, terrain = result.spec, result.terrain
    c = spec.constraints
    data = curve_data(result, binding)
    title = (f"{spec.mission.name}: no feasible trajectory ({algorithm or spec.planner.algorithm}, "
             f"seed {spec.planner.seed}): the best curve breaks "
             + ", ".join(dict.fromkeys(b.constraint for b in binding)) + f"  (DTM {os.path.basename(terrain.path)})")
    launch, landing = spec.mission.launch, spec.mission.landing
    lat = np.r_[data["lat_deg"], launch[0], landing[0]]
    lon = np.r_[data["lon_deg"], launch[1], landing[1]]
    fig, axes = _layout(plt, True, title, map_shape(terrain, lat, lon))
    ax = axes["map"]
    left, right, bottom, top = terrain_map(ax, terrain, lat, lon)
    draw_zones(ax, terrain, None if spec.airspace.empty else spec.airspace)
    X, Y = _xy_dtm(terrain, data["lat_deg"], data["lon_deg"])
    ax.plot(X, Y, color="white", lw=4.2, zorder=3)
    _coloured_line(ax, X, Y, data["state"], labels=False)
    ax.plot([], [], color=_PATH_COLOR, lw=2, label="best curve (planner)")
    for (la, lo_), marker, color, label in ((launch, "^", "#2ca02c", "launch"), (landing, "s", "#ff7f0e", "landing")):
        x, y = _xy_dtm(terrain, [la], [lo_])
        ax.plot(x, y, marker, ms=12, mfc=color, mec="white", mew=1.5, zorder=8, label=label)
    groups = [{"lat_deg": b.lat_deg, "lon_deg": b.lon_deg, "label": f"B{i}"} for i, b in enumerate(binding, 1)]
    _violation_markers_map(ax, terrain, groups, (left, right, bottom, top))
    corners = _free_corners(X, Y, left, right, bottom, top)
    _scale_bar(ax, terrain, left, right, bottom, top, corners[0])
    _map_legend(ax)
    ax.set_title("map: the planner's best curve over the hillshaded DTM", fontsize=11)
    opt = result.optimize
    draw_convergence(axes["conv"], opt["history_best"], opt["history_mean"], opt.get("history_maxcv"),
                     algorithm=algorithm)
    lines = [f"no feasible trajectory: nothing written",
             f"the planner's best curve after {int(opt.nit)} iterations, {int(opt.nfev):,} evaluations "
             f"(seed {spec.planner.seed}); binding constraints, most binding first:"]
    lines += [f"B{i} {b.describe()}" for i, b in enumerate(binding, 1)]
    lines += ["what helps: more --iterations or --population, another --seed or --algorithm, a lower "
              "--clearance, or launch/landing elsewhere"]
    draw_findings(axes["text"], lines, width_chars=axes["text_chars"], height_pt=axes["text_height_pt"],
                  title="why it is infeasible")
    # profile of the curve as the planner judged it
    ax = axes["profile"]
    d = data["dist_m"] / 1000.0
    need = data["terrain_top_m"]
    floor = float(np.nanmin(data["ground_m"])) - 100.0
    ax.fill_between(d, floor, data["ground_m"], color="#b5a27a", alpha=0.9, lw=0, label="terrain (DTM, bilinear)")
    ax.plot(d, need, color="#5b4a2a", lw=0.8, label="terrain the planner makes it clear (envelope)")
    ax.fill_between(d, need, need + c.clearance_m, color="#ff9f1c", alpha=0.25, lw=0,
                    label=f"clearance band S_d = {c.clearance_m:g} m")
    _coloured_line(ax, d, data["alt_m"], data["state"], labels=False)
    ax.plot([], [], color=_PATH_COLOR, lw=2, label="best curve")
    ax.axhline(c.ceiling_amsl_m, color=_BAD_COLOR, ls="--", lw=1.0, label=f"ceiling {c.ceiling_amsl_m:,.0f} m AMSL "
                                                                          "(limit)")
    if binding:
        bx = np.array([b.dist_m for b in binding]) / 1000.0
        bz = np.array([b.alt_amsl_m for b in binding])
        ax.plot(bx, bz, "X", ms=12, mfc=_BAD_COLOR, mec="white", mew=1.2, zorder=9, ls="none",
                label="worst sample of a constraint")
        span = (d[-1] - d[0]) or 1.0
        lx = spread((bx - d[0]) / span, 0.2, 0.1, 0.9)
        for i, (x, y, fx, b) in enumerate(zip(bx, bz, lx, binding), 1):
            ax.annotate(f"B{i} {b.short()}",
                        (x, y), xytext=(fx, 0.955), textcoords="axes fraction", ha="center", va="top",
                        fontsize=8, color=_BAD_COLOR, weight="bold",
                        bbox=dict(boxstyle="round,pad=0.2", fc="white", ec=_BAD_COLOR, alpha=0.9),
                        arrowprops=dict(arrowstyle="-", color=_BAD_COLOR, lw=0.8))
    high = max(float(np.nanmax(data["alt_m"])), float(np.nanmax(need + c.clearance_m)))
    if c.ceiling_amsl_m < high + 0.5 * (high - floor):
        high = max(high, c.ceiling_amsl_m)
    ax.set_ylim(floor, high + 0.2 * (high - floor))
    ax.set_xlim(d[0], d[-1])
    ax.set_ylabel("altitude, m AMSL")
    ax.tick_params(labelbottom=False)
    ax.set_title("altitude profile of the best curve (planner's samples; not a flown mission)", fontsize=11)
    ax.legend(loc="upper left", bbox_to_anchor=(1.005, 1.0), fontsize=8, borderaxespad=0.0)
    ax.grid(alpha=0.25)
    ax = axes["clearance"]
    margin = data["alt_m"] - need
    _clearance_strip(ax, d, margin, c.clearance_m, "height above that terrain")
    ax.set_xlabel("horizontal distance along the curve, km")
    ax.set_ylabel("clearance, m")
    ax.legend(loc="upper left", bbox_to_anchor=(1.005, 1.0), fontsize=8, borderaxespad=0.0)
    ax.grid(alpha=0.25)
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
