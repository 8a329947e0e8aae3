"""Bezier trajectories, eq. (15), evaluated for a whole population at once.

A curve of degree n through control points P_0..P_n (P_0 = launch, P_n = landing, both at takeoff altitude)::

    x(d) = sum_{i=0}^{n} B_i^n d^i (1 - d)^(n - i) P_i,   B_i^n = n! / (i! (n - i)!),   d in [0, 1]   (15)

With the sample parameters d_0..d_{S-1} fixed, the Bernstein basis is a constant (S, n+1) matrix ``B`` and a
population of curves is one matrix product: ``points = B @ P`` with P of shape (pop, n+1, 3).

Geometry on sampled polylines (pure functions, any leading batch shape):

* :func:`segment_lengths`, :func:`arc_length`;
* :func:`turn_angles_deg`: the angle theta_{i,i+1} between consecutive segments (eq. 16's turn measure), in
  3-D, 0 for a straight continuation;
* :func:`climb_angles_deg`: each segment's angle above the horizontal.
"""

from __future__ import annotations

from dataclasses import dataclass
from math import comb

import numpy as np


def bernstein_matrix(degree: int, d: np.ndarray) -> np.ndarray:
    """Bernstein basis of eq. (15) at parameters ``d``: shape (len(d), degree + 1)."""
    d = np.asarray(d, dtype=np.float64)[:, None]
    i = np.arange(degree + 1)[None, :]
    coeff = np.array([comb(degree, k) for k in range(degree + 1)], dtype=np.float64)[None, :]
    return coeff * d ** i * (1.0 - d) ** (degree - i)


def bezier_points(control_points: np.ndarray, n_samples: int) -> np.ndarray:
    """Sample curves at ``n_samples`` evenly spaced parameters; control points (..., n+1, 3) -> (..., S, 3)."""
    cp = np.asarray(control_points, dtype=np.float64)
    B = bernstein_matrix(cp.shape[-2] - 1, np.linspace(0.0, 1.0, n_samples))
    return B @ cp  # broadcasts over the population: one BLAS call per curve


def piecewise_points(control_points: np.ndarray, pieces: int, n_per_piece: int) -> tuple[np.ndarray, np.ndarray]:
    """A chain of ``pieces`` Bezier curves of one degree sharing their end points (a mission through via
    points): the control polygon (..., pieces * n + 1, 3) holds piece j's points at ``j * n .. (j + 1) * n``.
    Returns the samples (``n_per_piece`` per piece, the shared ends once) and the sample index of every join
    (the via points, where each piece passes exactly through its end point)."""
    cp = np.asarray(control_points, dtype=np.float64)
    n = (cp.shape[-2] - 1) // pieces
    B = bernstein_matrix(n, np.linspace(0.0, 1.0, n_per_piece))
    parts = [B @ cp[..., j * n:(j + 1) * n + 1, :] for j in range(pieces)]
    pts = np.concatenate([parts[0]] + [p[..., 1:, :] for p in parts[1:]], axis=-2)
    joins = np.arange(1, pieces) * (n_per_piece - 1)
    return pts, joins


def segment_lengths(points: np.ndarray, *, horizontal: bool = False) -> np.ndarray:
    seg = np.diff(points, axis=-2)
    sq = seg[..., 0] ** 2 + seg[..., 1] ** 2
    if not horizontal:
        sq = sq + seg[..., 2] ** 2
    return np.sqrt(sq)


def arc_length(points: np.ndarray) -> np.ndarray:
    return segment_lengths(points).sum(axis=-1)


def turn_angles_deg(points: np.ndarray) -> np.ndarray:
    """Angle between consecutive segments at each interior point, degrees; shape (..., S - 2)."""
    seg = np.diff(points, axis=-2)
    a, b = seg[..., :-1, :], seg[..., 1:, :]
    dot = a[..., 0] * b[..., 0] + a[..., 1] * b[..., 1] + a[..., 2] * b[..., 2]
    sq = seg[..., 0] ** 2 + seg[..., 1] ** 2 + seg[..., 2] ** 2
    norm = np.sqrt(sq[..., :-1] * sq[..., 1:])
    with np.errstate(invalid="ignore", divide="ignore"):
        cos = np.where(norm > 0, dot / np.where(norm > 0, norm, 1.0), 1.0)
    return np.degrees(np.arccos(np.clip(cos, -1.0, 1.0)))


def climb_angles_deg(points: np.ndarray) -> np.ndarray:
    """Angle of each segment above the horizontal (negative when descending), degrees; shape (..., S - 1)."""
    seg = np.diff(points, axis=-2)
    return np.degrees(np.arctan2(seg[..., 2], np.hypot(seg[..., 0], seg[..., 1])))


def segment_times_s(points: np.ndarray, cruise_speed_mps: float, climb_rate_mps: float,
                    descent_rate_mps: float) -> np.ndarray:
    """Time to fly each segment: horizontal motion at cruise speed, vertical limited by the climb/descent rate.

    The slower of the two governs (a multirotor slows its horizontal motion to stay within its vertical rate
    limits); shape (..., S - 1).
    """
    seg = np.diff(points, axis=-2)
    horizontal = np.hypot(seg[..., 0], seg[..., 1]) / cruise_speed_mps
    dz = seg[..., 2]
    vertical = np.where(dz > 0, dz / climb_rate_mps, -dz / descent_rate_mps)
    return np.maximum(horizontal, vertical)


@dataclass(frozen=True)
class Trajectory:
    """One planned curve in the local frame: control points and a sampled polyline (metres, z AMSL)."""

    control_points: np.ndarray  # (pieces * n + 1, 3): one polygon, piece j at j * n .. (j + 1) * n
    points: np.ndarray          # (S, 3)
    pieces: int = 1             # Bezier pieces, joined at the via points

    @classmethod
    def from_control_points(cls, control_points: np.ndarray, n_samples: int = 2001, pieces: int = 1
                            ) -> "Trajectory":
        cp = np.asarray(control_points, dtype=np.float64)
        if pieces == 1:
            return cls(cp, bezier_points(cp, n_samples))
        return cls(cp, piecewise_points(cp, pieces, n_samples)[0], pieces)

    def dense(self, n_per_piece: int) -> tuple[np.ndarray, np.ndarray]:
        """Samples of the curve, ``n_per_piece`` per piece, and the indices of the joins (via points)."""
        if self.pieces == 1:
            return bezier_points(self.control_points, n_per_piece), np.zeros(0, dtype=np.int64)
        return piecewise_points(self.control_points, self.pieces, n_per_piece)

    @property
    def length_m(self) -> float:
        return float(arc_length(self.points))
