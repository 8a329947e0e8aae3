"""Particle swarm optimisation with a linearly falling inertia weight (Shi & Eberhart, 1998).

Each generation, for the whole swarm at once (r1, r2 ~ U(0, 1) per particle and dimension)::

    w   = w_max - (w_max - w_min) * (t - 1) / (T - 1)                     t = 1..T, the generation
    v  <- w v + c1 r1 (p_best - x) + c2 r2 (l_best - x)
    v  <- clip(v, -v_max (upper - lower), +v_max (upper - lower))         velocity clamping
    x' <- clip(x + v, lower, upper)

``l_best`` is the best personal best among the particle's ``neighbours`` on either side of a ring (the lbest
topology of Kennedy & Mendes, "Population structure and particle swarm performance", CEC 2002; 0 or a ring
as large as the swarm: the global best). With ``greedy`` (the default) a particle moves to x' only when x'
ranks better than its personal best (by ``(cv, f)``) and otherwise stays where it is, keeping its velocity
(the position update of mealpy's LDW_PSO; x is then always p_best, so the cognitive term vanishes and c1
has no effect); without it, every move is taken (the textbook form). Velocities
start uniform in [-v_max, v_max] (upper - lower); a coordinate that hits the box is clipped to it and the
velocity component that pushed it out is zeroed.

Why greedy and a ring. At Table 2's low inertia (0.2 -> 0.1) the textbook swarm collapses on its first good
basin: at 10,000 evaluations it lost to mealpy's LDW_PSO by a gap 1.83x theirs (benchmarks/peers.py), F4
ending in its best corner in 8 of 20 runs and F3 in 5 of 20. Measured with ``python benchmarks/nica_study.py
--suite both --runs 20 --evaluations 10000`` (runs within 1e-3 of the true minimum over F1-F4 and the held-out
Rastrigin/Ackley/Griewank/Schwefel in 2 and 10 dimensions, out of 240): textbook 107; greedy 118 (F3 5 ->
18 of 20, F4 8 -> 5); greedy with a ring of 2 x 5 neighbours, as shipped, 129 (F3 19, F4 6, the 10-D medians
lower: Ackley 5.51 -> 0.69, Griewank 2.15 -> 0.29); ring of 2 x 10 129, 2 x 2 113; a wider velocity limit
(0.5) 116, re-drawing an escaped coordinate instead of clipping it 122 with the wider limit, the same as
clipping without it. The cost per generation is the textbook one (one random draw fewer, the ring's minimum
over 11 neighbours more).

Defaults from the paper's Table 2: swarm 100, c1 = c2 = 1, w from w_max = 0.2 down to w_min = 0.1. The
velocity limit ``v_max`` (a fraction of the box width per dimension; 0.2, a common choice), the ring and the
greedy move are not in the paper. T is the run's iteration limit, or when the run is limited by evaluations
only, the number of generations the budget allows.
"""

from __future__ import annotations

import numpy as np

from .base import Optimizer, best_index, checks, improves, merit


class PSO(Optimizer):
    name = "pso"
    options = {
        "population": (100, checks["positive_int"]),
        "w_max": (0.2, checks["non_negative"]),
        "w_min": (0.1, checks["non_negative"]),
        "c1": (1.0, checks["non_negative"]),
        "c2": (1.0, checks["non_negative"]),
        "v_max": (0.2, checks["positive"]),
        "neighbours": (5, lambda v: None if isinstance(v, int) and not isinstance(v, bool) and v >= 0
                       else "a whole number >= 0"),
        "greedy": (True, lambda v: None if isinstance(v, bool) else "true or false"),
    }

    def __init__(self, **options):
        super().__init__(**options)
        if self.params["w_min"] > self.params["w_max"]:
            raise ValueError(f"w_min: expected at most w_max {self.params['w_max']!r}, got {self.params['w_min']!r}")

    def initialize(self) -> None:
        n = self.params["population"]
        self.X = self.initial_population(n)
        self.f, self.cv = self.evaluate(self.X)
        if self.params["greedy"]:                                  # x is p_best throughout (one array)
            self.P, self.pf, self.pcv = self.X, self.f, self.cv
        else:
            self.P, self.pf, self.pcv = self.X.copy(), self.f.copy(), self.cv.copy()
        self.v_limit = self.params["v_max"] * self._width      # one number when the box is the same on every axis
        self.V = self.rng.uniform(-1.0, 1.0, self.X.shape) * self.v_limit
        self._c = np.array([self.params["c1"], self.params["c2"]])[:, None, None]
        k = self.params["neighbours"]
        self._ring = (np.arange(n)[:, None] + np.arange(-k, k + 1)[None, :]) % n     # (n, 2k + 1) neighbours
        self._row_start = np.arange(n) * (2 * k + 1)

    def inertia(self) -> float:
        p, T = self.params, self.planned_iterations
        frac = 0.0 if T <= 1 else min(1.0, (self.iteration - 1) / (T - 1))
        return p["w_max"] - (p["w_max"] - p["w_min"]) * frac

    def guides(self) -> np.ndarray:
        """The social guide of every particle: the best personal best among its ``neighbours`` on either side of
        a ring (Kennedy & Mendes 2002's lbest), or the swarm's best when the ring covers the swarm."""
        n, k = self.P.shape[0], self.params["neighbours"]
        if not k or 2 * k + 1 >= n:
            return self.P[best_index(self.pf, self.pcv)]
        m = merit(self.pf, self.pcv)
        best = m.take(self._ring).argmin(axis=1)                  # (n,): position in each particle's ring
        return self.P.take(self._ring.ravel().take(best + self._row_start), axis=0)

    def step(self) -> None:
        n = self.X.shape[0]
        if n > self.evaluate.remaining:
            return self._partial_step(int(self.evaluate.remaining))
        V, P = self.V, self.P
        g = self.guides()
        V *= self.inertia()
        if self.params["greedy"]:
            # x is p_best (a move is kept only when it improves), so the cognitive term is 0: one draw for c2 r2.
            r = self.rng.random(P.shape)
            r *= self.params["c2"]
            V += r * (g - P)
            X = P
        else:
            X = self.X
            r = self.rng.random((2,) + X.shape)
            r *= self._c                                           # c1 r1, c2 r2
            V += r[0] * (P - X)
            V += r[1] * (g - X)
        np.minimum(np.maximum(V, -self.v_limit, out=V), self.v_limit, out=V)
        X = X + V if X is P else np.add(X, V, out=X)
        out = (X < self._lo) | (X > self._hi)
        self.clip(X, out=X)
        V[out] = 0.0
        f, cv = self.evaluate(X)
        better = improves(f, cv, self.pf, self.pcv)
        np.copyto(P, X, where=better[:, None])                    # P[better] = X[better], in place
        np.copyto(self.pf, f, where=better)
        np.copyto(self.pcv, cv, where=better)
        if self.params["greedy"]:                                  # the swarm stands on its personal bests
            self.X, self.f, self.cv = P, self.pf, self.pcv
        else:
            self.f, self.cv = f, cv

    def _partial_step(self, k: int) -> None:
        """Under a budget that cannot cover the whole swarm, k random particles move; the rest wait."""
        p = self.params
        movers = np.sort(self.rng.choice(self.X.shape[0], k, replace=False))
        X, V, P = self.X[movers], self.V[movers], self.P[movers]
        g = self.guides()
        g = g[movers] if g.ndim == 2 else g
        r = self.rng.random((2,) + X.shape)
        V = self.inertia() * V + p["c1"] * r[0] * (P - X) + p["c2"] * r[1] * (g - X)
        V = np.clip(V, -self.v_limit, self.v_limit)
        X = X + V
        out = (X < self.lower) | (X > self.upper)
        X = self.clip(X)
        V[out] = 0.0
        f, cv = self.evaluate(X)
        better = improves(f, cv, self.pf[movers], self.pcv[movers])
        idx = movers[better]
        self.P[idx], self.pf[idx], self.pcv[idx] = X[better], f[better], cv[better]
        self.V[movers] = V
        if not p["greedy"]:                                        # greedy: X is P, already updated
            self.X[movers], self.f[movers], self.cv[movers] = X, f, cv
