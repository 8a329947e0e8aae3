"""The fence geometry (nica_mission/flight/geofence.py) against an independent oracle: matplotlib's
point-in-polygon on legs sampled every few centimetres, on random star-shaped polygons and circles."""

from __future__ import annotations

import numpy as np
from matplotlib.path import Path

from nica_mission.flight.geofence import fence_hits, point_segment_distance


def _star(rng, n):
    ang = np.sort(rng.uniform(0, 2 * np.pi, n))
    rad = rng.uniform(200, 1000, n)
    return rad * np.cos(ang), rad * np.sin(ang)


def _boundary_distance(px, py, vx, vy):
    x0, y0 = np.asarray(vx), np.asarray(vy)
    d, _ = point_segment_distance(px[:, None], py[:, None], x0[None], y0[None], np.roll(x0, -1)[None],
                                  np.roll(y0, -1)[None])
    return d.min(axis=1)


def test_polygon_breaches_match_dense_sampling():
    rng = np.random.default_rng(11)
    checked = 0
    for _ in range(30):
        vx, vy = _star(rng, int(rng.integers(3, 12)))
        path = Path(np.column_stack([vx, vy]))
        segs = rng.uniform(-1200, 1200, (20, 4))
        s = np.linspace(0, 1, 4001)   # <= 0.85 m apart on legs of <= 3.4 km
        for inclusion in (True, False):
            hits = {h.index for h in fence_hits(segs, np.zeros(len(segs)), [(vx, vy, inclusion)], [])}
            for k, (ax, ay, bx, by) in enumerate(segs):
                px, py = ax + s * (bx - ax), ay + s * (by - ay)
                inside = path.contains_points(np.column_stack([px, py]))
                # a leg crossing the boundary has a sample within half a spacing of it: farther legs cannot cross
                near = _boundary_distance(px, py, vx, vy).min() < 1.0
                sampled = (~inside).any() if inclusion else inside.any()
                if not near:
                    assert (k in hits) == sampled, (inclusion, k)
                    checked += 1
                elif sampled:
                    assert k in hits, (inclusion, k)
    assert checked > 400


def test_circles_and_widened_segments_exact():
    # inclusion circle radius 100 at the origin; a loiter of radius 20 at 85 m leaves it by 5 m
    hits = fence_hits(np.array([[85.0, 0, 85.0, 0]]), np.array([20.0]), [], [(0.0, 0.0, 100.0, True)])
    assert len(hits) == 1 and abs(hits[0].margin_m + 5.0) < 1e-9 and not hits[0].entering
    # exclusion circle radius 50 at (0, 60): the segment along the x axis passes 10 m clear
    assert not fence_hits(np.array([[-100.0, 0, 100.0, 0]]), np.zeros(1), [], [(0.0, 60.0, 50.0, False)])
    hits = fence_hits(np.array([[-100.0, 0, 100.0, 0]]), np.zeros(1), [], [(0.0, 40.0, 50.0, False)])
    assert len(hits) == 1 and hits[0].entering and abs(hits[0].margin_m + 10.0) < 1e-9 and abs(hits[0].t - 0.5) < 1e-9
    # a capsule of radius 30 brushing an exclusion square 20 m away enters it by 10 m
    sq = (np.array([0.0, 100, 100, 0]), np.array([0.0, 0, 100, 100]))
    hits = fence_hits(np.array([[-20.0, -50, -20.0, 150]]), np.array([30.0]), [(*sq, False)], [])
    assert len(hits) == 1 and abs(hits[0].margin_m + 10.0) < 1e-9
