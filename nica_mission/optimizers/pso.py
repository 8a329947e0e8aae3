"""Particle swarm optimisation with a linearly falling inertia weight (Shi & Eberhart, 1998).

Each generation, for the whole swarm at once (r1, r2 ~ U(0, 1) per particle and dimension)::

    w   = w_max - (w_max - w_min) * (t - 1) / (T - 1)                     t = 1..T, the generation
    v  <- w v + c1 r1 (p_best - x) + c2 r2 (g_best - x)
    v  <- clip(v, -v_max (upper - lower), +v_max (upper - lower))         velocity clamping
    x  <- clip(x + v, lower, upper)                                        the move is always taken

Velocities start uniform in [-v_max, v_max] (upper - lower). The moves are the standard non-greedy ones: a particle always goes where its velocity takes it; only its
personal best ``p_best`` and the swarm's ``g_best`` keep the best points seen. A coordinate that hits the box
is clipped to it and the velocity component that pushed it out is zeroed.

Defaults from the paper's Table 2: swarm 100, c1 = c2 = 1, w from w_max = 0.2 down to w_min = 0.1. The
velocity limit ``v_max`` (a fraction of the box width per dimension) is not in the paper; 0.2 is a common
choice. T is the run's iteration limit, or when the run is limited by evaluations only, the number of
generations the budget allows.
"""

from __future__ import annotations

import math

import numpy as np

from .base import Optimizer, best_index, checks, improves


class PSO(Optimizer):
    name = "pso"
    options = {
        "population": (100, checks["positive_int"]),
        "w_max": (0.2, checks["non_negative"]),
        "w_min": (0.1, checks["non_negative"]),
        "c1": (1.0, checks["non_negative"]),
        "c2": (1.0, checks["non_negative"]),
        "v_max": (0.2, checks["positive"]),
    }

    def __init__(self, **options):
        super().__init__(**options)
        if self.params["w_min"] > self.params["w_max"]:
            raise ValueError(f"w_min: expected at most w_max {self.params['w_max']!r}, got {self.params['w_min']!r}")

    def run(self, problem, rng, *, max_iterations, max_evaluations, callback=None):
        n = self.params["population"]
        planned = [] if max_iterations is None else [max_iterations]
        if max_evaluations is not None:
            planned.append(max(1, math.ceil((max_evaluations - n) / n)))
        self.planned_iterations = min(planned) if planned else 1
        return super().run(problem, rng, max_iterations=max_iterations, max_evaluations=max_evaluations,
                           callback=callback)

    def initialize(self) -> None:
        n = self.params["population"]
        self.X = self.random_population(n)
        self.f, self.cv = self.evaluate(self.X)
        self.P, self.pf, self.pcv = self.X.copy(), self.f.copy(), self.cv.copy()
        self.v_limit = self.params["v_max"] * self._width      # one number when the box is the same on every axis
        self.V = self.rng.uniform(-1.0, 1.0, self.X.shape) * self.v_limit
        self._c = np.array([self.params["c1"], self.params["c2"]])[:, None, None]

    def inertia(self) -> float:
        p, T = self.params, self.planned_iterations
        frac = 0.0 if T <= 1 else min(1.0, (self.iteration - 1) / (T - 1))
        return p["w_max"] - (p["w_max"] - p["w_min"]) * frac

    def step(self) -> None:
        n = self.X.shape[0]
        if n > self.evaluate.remaining:
            return self._partial_step(int(self.evaluate.remaining))
        X, V, P = self.X, self.V, self.P
        g = P[best_index(self.pf, self.pcv)]
        r = self.rng.random((2,) + X.shape)
        r *= self._c                                               # c1 r1, c2 r2
        V *= self.inertia()
        V += r[0] * (P - X)
        V += r[1] * (g - X)
        np.minimum(np.maximum(V, -self.v_limit, out=V), self.v_limit, out=V)
        X += V
        out = (X < self._lo) | (X > self._hi)
        self.clip(X, out=X)
        V[out] = 0.0
        self.f, self.cv = f, cv = self.evaluate(X)
        better = improves(f, cv, self.pf, self.pcv)
        np.copyto(P, X, where=better[:, None])                    # P[better] = X[better], in place
        np.copyto(self.pf, f, where=better)
        np.copyto(self.pcv, cv, where=better)

    def _partial_step(self, k: int) -> None:
        """Under a budget that cannot cover the whole swarm, k random particles move; the rest wait."""
        p = self.params
        movers = np.sort(self.rng.choice(self.X.shape[0], k, replace=False))
        X, V, P = self.X[movers], self.V[movers], self.P[movers]
        g = self.P[best_index(self.pf, self.pcv)]
        r = self.rng.random((2,) + X.shape)
        V = self.inertia() * V + p["c1"] * r[0] * (P - X) + p["c2"] * r[1] * (g - X)
        V = np.clip(V, -self.v_limit, self.v_limit)
        X = X + V
        out = (X < self.lower) | (X > self.upper)
        X = self.clip(X)
        V[out] = 0.0
        f, cv = self.evaluate(X)
        better = improves(f, cv, self.pf[movers], self.pcv[movers])
        self.X[movers], self.V[movers], self.f[movers], self.cv[movers] = X, V, f, cv
        idx = movers[better]
        self.P[idx], self.pf[idx], self.pcv[idx] = X[better], f[better], cv[better]
