"""Does the flown path respect the geofence? Pure geometry in the terrain's local metric frame.

The vehicle must stay inside every inclusion zone and out of every exclusion zone (ArduPilot AC_Fence with
AC_PolyFence_loader: a position outside any inclusion polygon or circle, or inside any exclusion one, is a
breach; PX4's Geofence likewise). Each flown leg is a horizontal segment; a loiter circle is its centre
widened by its radius (a capsule of zero length). Exact tests, no sampling:

* a segment leaves an inclusion polygon iff an end is outside or it crosses an edge; a capsule of radius r
  also when an edge comes closer than r;
* a segment enters an exclusion polygon iff an end is inside or it comes within r of an edge (r = 0: touches);
* inclusion circle (c, R): the farthest point of a segment from c is an end: max |end - c| + r > R;
* exclusion circle: the nearest point of the segment to c closer than R + r.

Rally points must lie within the fence too: ArduCopter refuses to arm otherwise ("PreArm: rallypoints outside
fence", AP_Arming_Copter / AP_Rally::is_valid with AC_Fence::check_destination_within_fence).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

#: how far inside a boundary counts as on it (metres): float round-off of the local projection
BOUNDARY_TOLERANCE_M = 1e-6


@dataclass(frozen=True)
class FenceHit:
    """One breach: segment ``index`` against ``zone`` ("inclusion polygon 1", ...) at fraction ``t`` of it."""

    index: int
    zone: str
    entering: bool          # True: enters an exclusion zone; False: leaves an inclusion zone
    t: float
    margin_m: float | None  # slack to the boundary, negative when breached (None where it is not one number)


def point_segment_distance(px, py, ax, ay, bx, by):
    """Distance from points (px, py) to segments a-b (numpy broadcasting), and the segment fraction."""
    dx, dy = bx - ax, by - ay
    den = dx * dx + dy * dy
    t = np.where(den > 0, ((px - ax) * dx + (py - ay) * dy) / np.where(den > 0, den, 1.0), 0.0)
    t = np.clip(t, 0.0, 1.0)
    return np.hypot(ax + t * dx - px, ay + t * dy - py), t


def segment_crossings(ax, ay, bx, by, cx, cy, dx, dy):
    """For one segment a-b against edges c-d (arrays): (crosses?, fraction along a-b of the crossing)."""
    rx, ry = bx - ax, by - ay
    sx, sy = dx - cx, dy - cy
    den = rx * sy - ry * sx
    qx, qy = cx - ax, cy - ay
    with np.errstate(divide="ignore", invalid="ignore"):
        t = (qx * sy - qy * sx) / den
        u = (qx * ry - qy * rx) / den
    hit = (den != 0) & (t >= 0) & (t <= 1) & (u >= 0) & (u <= 1)
    return hit, np.where(hit, t, np.inf)


def inside_polygon(px, py, vx, vy) -> np.ndarray:
    """Even-odd rule for points (px, py) against the polygon with vertices (vx, vy) (not closed)."""
    px, py = np.atleast_1d(px).astype(float), np.atleast_1d(py).astype(float)
    x0, y0 = np.asarray(vx, float), np.asarray(vy, float)
    x1, y1 = np.roll(x0, -1), np.roll(y0, -1)
    cond = (y0[None, :] > py[:, None]) != (y1[None, :] > py[:, None])
    with np.errstate(divide="ignore", invalid="ignore"):
        xcross = x0[None, :] + (py[:, None] - y0[None, :]) * (x1 - x0)[None, :] / (y1 - y0)[None, :]
    return (np.sum(cond & (px[:, None] < xcross), axis=1) % 2) == 1


def segments_polygon_distance(ax, ay, bx, by, vx, vy) -> tuple[np.ndarray, np.ndarray]:
    """For segments a-b (arrays of N): the least distance to the polygon's edges, and the fraction along each
    segment where it is reached (the first crossing when a segment crosses an edge: distance 0)."""
    x0, y0 = np.asarray(vx, float), np.asarray(vy, float)
    x1, y1 = np.roll(x0, -1), np.roll(y0, -1)
    A = [np.asarray(c, float)[:, None] for c in (ax, ay, bx, by)]
    E = [c[None, :] for c in (x0, y0, x1, y1)]
    hit, t_hit = segment_crossings(*A, *E)
    d_a, _ = point_segment_distance(A[0], A[1], *E)
    d_b, _ = point_segment_distance(A[2], A[3], *E)
    d_v, t_v = point_segment_distance(E[0], E[1], *A)
    cand = np.stack([d_a.min(axis=1), d_b.min(axis=1), d_v.min(axis=1)])
    t_cand = np.stack([np.zeros(len(A[0])), np.ones(len(A[0])), np.take_along_axis(
        t_v, np.argmin(d_v, axis=1)[:, None], axis=1)[:, 0]])
    k = np.argmin(cand, axis=0)
    dist = np.where(hit.any(axis=1), 0.0, cand[k, np.arange(len(k))])
    t = np.where(hit.any(axis=1), t_hit.min(axis=1), t_cand[k, np.arange(len(k))])
    return dist, t


def fence_hits(segments: np.ndarray, radii_m: np.ndarray, polygons, circles) -> list[FenceHit]:
    """Breaches of segments (N x 4: x0, y0, x1, y1 in metres) widened by ``radii_m`` against ``polygons``
    [(vx, vy, inclusion)] and ``circles`` [(cx, cy, radius_m, inclusion)], all in the same local frame; every
    segment against a zone at once (numpy)."""
    seg = np.asarray(segments, float).reshape(-1, 4)
    ax, ay, bx, by = seg.T
    r = np.asarray(radii_m, float)
    tol = BOUNDARY_TOLERANCE_M
    found: list[FenceHit] = []
    if not len(seg):
        return found
    for n, (vx, vy, inclusion) in enumerate(polygons, start=1):
        zone = f"{'inclusion' if inclusion else 'exclusion'} polygon {n}"
        ins = inside_polygon(np.concatenate([ax, bx]), np.concatenate([ay, by]), vx, vy)
        a_in, b_in = ins[:len(ax)], ins[len(ax):]
        dist, t = segments_polygon_distance(ax, ay, bx, by, vx, vy)
        if inclusion:
            out = ~(a_in & b_in)
            found += [FenceHit(int(k), zone, False, 0.0 if not a_in[k] else float(t[k]), None)
                      for k in np.flatnonzero(out)]
            near = ~out & (dist < r - tol)
            # touching the boundary with both ends inside: out only where some part of the leg is outside
            touch = np.flatnonzero(~out & (r == 0) & (dist == 0.0))
            near[touch] = [_crosses_out(ax[k], ay[k], bx[k], by[k], vx, vy) for k in touch]
            found += [FenceHit(int(k), zone, False, float(t[k]), float(dist[k] - r[k])) for k in np.flatnonzero(near)]
        else:
            inside = a_in | b_in
            found += [FenceHit(int(k), zone, True, 0.0 if a_in[k] else 1.0, None) for k in np.flatnonzero(inside)]
            near = ~inside & (dist < r + tol) & ((r > 0) | (dist == 0.0))
            found += [FenceHit(int(k), zone, True, float(t[k]), float(dist[k] - r[k])) for k in np.flatnonzero(near)]
    for n, (cx, cy, radius, inclusion) in enumerate(circles, start=1):
        zone = f"{'inclusion' if inclusion else 'exclusion'} circle {n}"
        if inclusion:
            da, db = np.hypot(ax - cx, ay - cy), np.hypot(bx - cx, by - cy)
            margin = radius - (np.maximum(da, db) + r)
            t = (db > da).astype(float)
        else:
            d, t = point_segment_distance(cx, cy, ax, ay, bx, by)
            margin = d - (radius + r)
        found += [FenceHit(int(k), zone, not inclusion, float(t[k]), float(margin[k]))
                  for k in np.flatnonzero(margin < -tol)]
    return sorted(found, key=lambda h: h.index)
def _crosses_out(ax, ay, bx, by, vx, vy) -> bool:
    """Both ends inside and touching the boundary: out only if some part of the segment is outside."""
    x0, y0 = np.asarray(vx, float), np.asarray(vy, float)
    hit, t = segment_crossings(ax, ay, bx, by, x0, y0, np.roll(x0, -1), np.roll(y0, -1))
    ts = np.unique(np.concatenate([[0.0, 1.0], t[hit]]))
    mids = (ts[:-1] + ts[1:]) / 2
    return bool((~inside_polygon(ax + mids * (bx - ax), ay + mids * (by - ay), vx, vy)).any())
