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


def segment_polygon_distance(ax, ay, bx, by, vx, vy) -> tuple[float, float]:
    """Least distance between segment a-b and the polygon's edges, and the fraction along a-b nearest them."""
    x0, y0 = np.asarray(vx, float), np.asarray(vy, float)
    x1, y1 = np.roll(x0, -1), np.roll(y0, -1)
    hit, t = segment_crossings(ax, ay, bx, by, x0, y0, x1, y1)
    if hit.any():
        return 0.0, float(t.min())
    d_a, _ = point_segment_distance(ax, ay, x0, y0, x1, y1)
    d_b, _ = point_segment_distance(bx, by, x0, y0, x1, y1)
    d_v, t_v = point_segment_distance(x0, y0, ax, ay, bx, by)
    cands = [(float(d_a.min()), 0.0), (float(d_b.min()), 1.0), (float(d_v.min()), float(t_v[np.argmin(d_v)]))]
    return min(cands)


def fence_hits(segments: np.ndarray, radii_m: np.ndarray, polygons, circles) -> list[FenceHit]:
    """Breaches of segments (N x 4: x0, y0, x1, y1 in metres) widened by ``radii_m`` against ``polygons``
    [(vx, vy, inclusion)] and ``circles`` [(cx, cy, radius_m, inclusion)], all in the same local frame."""
    hits: list[FenceHit] = []
    tol = BOUNDARY_TOLERANCE_M
    for k, (ax, ay, bx, by) in enumerate(np.asarray(segments, float)):
        r = float(radii_m[k])
        for n, (vx, vy, inclusion) in enumerate(polygons, start=1):
            zone = f"{'inclusion' if inclusion else 'exclusion'} polygon {n}"
            ends_in = inside_polygon([ax, bx], [ay, by], vx, vy)
            dist, t = segment_polygon_distance(ax, ay, bx, by, vx, vy)
            if inclusion:
                if not ends_in.all():
                    t_out = 0.0 if not ends_in[0] else t
                    hits.append(FenceHit(k, zone, False, t_out, None))
                elif dist < r - tol or (r == 0 and dist == 0.0 and _crosses_out(ax, ay, bx, by, vx, vy)):
                    hits.append(FenceHit(k, zone, False, t, dist - r))
            else:
                if ends_in.any():
                    hits.append(FenceHit(k, zone, True, 0.0 if ends_in[0] else 1.0, None))
                elif dist < r + tol and (r > 0 or dist == 0.0):
                    hits.append(FenceHit(k, zone, True, t, dist - r))
        for n, (cx, cy, radius, inclusion) in enumerate(circles, start=1):
            zone = f"{'inclusion' if inclusion else 'exclusion'} circle {n}"
            if inclusion:
                far = np.hypot([ax - cx, bx - cx], [ay - cy, by - cy])
                margin = radius - (float(far.max()) + r)
                if margin < -tol:
                    hits.append(FenceHit(k, zone, False, float(np.argmax(far)), margin))
            else:
                d, t = point_segment_distance(cx, cy, ax, ay, bx, by)
                margin = float(d) - (radius + r)
                if margin < -tol:
                    hits.append(FenceHit(k, zone, True, float(t), margin))
    return hits


def _crosses_out(ax, ay, bx, by, vx, vy) -> bool:
    """Both ends inside and touching the boundary: out only if some part of the segment is outside."""
    x0, y0 = np.asarray(vx, float), np.asarray(vy, float)
    hit, t = segment_crossings(ax, ay, bx, by, x0, y0, np.roll(x0, -1), np.roll(y0, -1))
    ts = np.unique(np.concatenate([[0.0, 1.0], t[hit]]))
    mids = (ts[:-1] + ts[1:]) / 2
    return bool((~inside_polygon(ax + mids * (bx - ax), ay + mids * (by - ay), vx, vy)).any())
