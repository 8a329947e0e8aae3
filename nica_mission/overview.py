"""The overview map of a batch: every route of one DTM over its hillshaded terrain.

Planned routes are drawn through their mission items (launch, waypoints, landing), refused ones as a dashed
straight line between their stations, and every station is marked with its name. The terrain is read
decimated (at most :data:`MAX_PIXELS` on the long side) over the routes' bounding box only: the map of a
batch on a mosaic costs no more memory than a picture needs. matplotlib is imported only here.
"""

from __future__ import annotations

import math
from types import SimpleNamespace

import numpy as np

MAX_PIXELS = 1400
MIN_ASPECT = 0.6
_OK_COLOR = "#1a1a1a"
_BAD_COLOR = "#d62728"


def _stations(routes) -> dict:
    """Station name -> (lat, lon): a network's stations, or a spec's launch and landing."""
    out = {}
    for r in routes:
        m = r.spec.mission
        out[r.origin or f"{r.name} launch"] = m.launch
        out[r.destination or f"{r.name} landing"] = m.landing
    return out


def save_overview(path, routes, outcomes, *, title: str = "") -> None:
    """Draw ``routes`` (all on one DTM) with their ``outcomes`` (same order) into an image file."""
    from pyproj import CRS, Transformer
    from rasterio.windows import from_bounds

    from .plots import _mpl, _scale_bar, map_axes, save_figure
    from .terrain import open_source

    _, plt = _mpl()
    from matplotlib.colors import LightSource, Normalize

    stations = _stations(routes)
    lats = [p[0] for p in stations.values()]
    lons = [p[1] for p in stations.values()]
    for o in outcomes:
        if o.mission is not None:
            lats += [it.lat_deg for it in o.mission.items]
            lons += [it.lon_deg for it in o.mission.items]
    with open_source(routes[0].spec.mission.dtm) as src:
        to_dtm = Transformer.from_crs("EPSG:4326", src.crs_wkt, always_xy=True)
        X, Y = to_dtm.transform(np.array(lons), np.array(lats))
        x0, x1, y0, y1 = float(np.min(X)), float(np.max(X)), float(np.min(Y)), float(np.max(Y))
        geographic = CRS.from_wkt(src.crs_wkt).is_geographic
        squash = math.cos(math.radians(float(np.mean(lats)))) if geographic else 1.0  # x units to y units
        pad = 0.1 * max((x1 - x0) * squash, y1 - y0, 1e-9)
        x0, x1, y0, y1 = x0 - pad / squash, x1 + pad / squash, y0 - pad, y1 + pad
        # at least MIN_ASPECT as high as wide on the ground (and as wide as high): room for names and legend
        w, h = (x1 - x0) * squash, y1 - y0
        if h < MIN_ASPECT * w:
            y0, y1 = y0 - (MIN_ASPECT * w - h) / 2, y1 + (MIN_ASPECT * w - h) / 2
        elif w < MIN_ASPECT * h:
            grow = (MIN_ASPECT * h - w) / 2 / squash
            x0, x1 = x0 - grow, x1 + grow
        view = (x0, x1, y0, y1)  # the map shows stations off the DTM too, on white
        win = from_bounds(x0, y0, x1, y1, src.transform)
        r0 = max(0, int(math.floor(win.row_off)))
        c0 = max(0, int(math.floor(win.col_off)))
        r1 = min(src.shape[0], int(math.ceil(win.row_off + win.height)))
        c1 = min(src.shape[1], int(math.ceil(win.col_off + win.width)))
        step = max(1, math.ceil(max(r1 - r0, c1 - c0) / MAX_PIXELS))
        shape = (max(2, (r1 - r0) // step), max(2, (c1 - c0) // step))
        h = src.read(r0, c0, r1 - r0, c1 - c0, out_shape=shape)
        t = src.transform
    left, top = t.c + t.a * c0, t.f + t.e * r0
    right, bottom = t.c + t.a * c1, t.f + t.e * r1
    mid_lat = float(np.mean(lats))
    metres_per_unit = 111_320.0 * math.cos(math.radians(mid_lat)) if geographic else 1.0
    cell_m = abs(t.a) * step * metres_per_unit

    finite = np.isfinite(h)
    fill = np.where(finite, h, np.nanmin(h) if finite.any() else 0.0)
    norm = Normalize(float(np.nanmin(fill)), float(np.nanmax(fill)))
    rgb = LightSource(azdeg=315, altdeg=40).shade(fill, cmap=plt.get_cmap("gist_earth"), norm=norm,
                                                  blend_mode="soft", vert_exag=2.0, dx=cell_m, dy=cell_m)
    aspect = abs(top - bottom) / max(1e-12, abs(right - left) * (math.cos(math.radians(mid_lat)) if geographic
                                                                 else 1.0))
    fig, ax = plt.subplots(figsize=(11, min(12.0, max(5.0, 9.5 * aspect + 1.0))), dpi=110)
    ax.imshow(rgb, extent=(left, right, bottom, top), origin="upper", interpolation="bilinear")
    sm = plt.cm.ScalarMappable(norm=norm, cmap="gist_earth")
    fig.colorbar(sm, ax=ax, fraction=0.035, pad=0.02, shrink=0.8).set_label("terrain, m AMSL")

    n_ok = sum(o.feasible for o in outcomes)
    drawn = set()
    for r, o in zip(routes, outcomes):
        if o.mission is not None:
            lat = [it.lat_deg for it in o.mission.items if it.x or it.y]
            lon = [it.lon_deg for it in o.mission.items if it.x or it.y]
            px, py = to_dtm.transform(np.array(lon), np.array(lat))
            ax.plot(px, py, color="white", lw=2.6, alpha=0.7, zorder=3, solid_capstyle="round")
            ax.plot(px, py, color=_OK_COLOR, lw=1.3, zorder=4, label=f"planned route ({n_ok})")
        else:
            m = r.spec.mission
            pair = frozenset((m.launch, m.landing))
            if pair in drawn:  # the way back lies on the way out: one dashed line shows both
                continue
            drawn.add(pair)
            px, py = to_dtm.transform(np.array([m.launch[1], m.landing[1]]), np.array([m.launch[0], m.landing[0]]))
            ax.plot(px, py, color=_BAD_COLOR, lw=1.4, ls=(0, (4, 3)), zorder=5,
                    label=f"refused route, straight line ({len(outcomes) - n_ok})")
    for name, (lat, lon) in stations.items():
        sx, sy = to_dtm.transform(lon, lat)
        ax.plot(sx, sy, "^", ms=9, mfc="#2ca02c", mec="black", zorder=6, label="station")
        east = sx > left + 0.7 * (right - left)  # names of the eastern stations go west of them, inside the map
        ax.annotate(name, (sx, sy), xytext=(-6 if east else 6, 4), textcoords="offset points", fontsize=8,
                    weight="bold", ha="right" if east else "left", zorder=7,
                    bbox=dict(boxstyle="round,pad=0.15", fc="white", ec="none", alpha=0.75))
    left, right, bottom, top = min(left, view[0]), max(right, view[1]), min(bottom, view[2]), max(top, view[3])
    map_axes(ax, left, right, bottom, top, geographic=geographic)
    _scale_bar(ax, SimpleNamespace(crs=SimpleNamespace(is_geographic=geographic)), left, right, bottom, top,
               "lower right")
    handles, labels = ax.get_legend_handles_labels()
    uniq = dict(zip(labels, handles))
    ax.legend(uniq.values(), uniq.keys(), loc="upper left", fontsize=8, framealpha=0.85)
    ax.set_title(title or f"{len(outcomes)} routes, {n_ok} planned")
    fig.tight_layout()
    save_figure(fig, path)
