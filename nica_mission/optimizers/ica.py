"""Imperialist Competitive Algorithm (Atashpaz-Gargari & Lucas, IEEE CEC 2007).

Countries are points; the best ``n_imperialists`` start empires, the rest are shared among them as colonies in
proportion to the imperialists' normalised power. Each generation:

1. **Assimilation.** Each colony moves toward its imperialist,
   ``x <- x + beta * U(0, 1)^dim * (x_imp - x)``: the per-dimension uniform factor gives both the step
   ``U(0, beta d)`` and the random deviation from the straight line that the 2007 paper draws as an angle
   ``theta ~ U(-gamma, gamma)`` (the vectorised form of the public reference code).
2. **Revolution.** ``round(rate * n_colonies)`` random colonies are re-drawn uniformly in the box; the rate
   decays by ``revolution_damping`` per generation (Table 2's 0.99).
3. **Exchange.** A colony that beats its imperialist takes its place.
4. **Total power.** ``TC_n = c(imp_n) + xi * mean(c(colonies_n))``.
5. **Imperialistic competition.** ``NTC = TC - max TC``; ``P = |NTC / sum NTC|``; ``D = P - U(0, 1)``; the
   weakest colony of the weakest empire moves to ``argmax D``. An empire left without colonies is
   eliminated and its imperialist becomes a colony of the winner.

Normalised powers subtract the maximum cost (``C_n = c_n - max c``), so they are shift-invariant and keep the
ranking for negative costs (mealpy 3.0.2's ``c - (max + min)`` does not). The population size is constant:
a colony changes empire by relabelling, never by copying. Degenerate cases: when all costs in a comparison
are equal, powers are uniform.

The bookkeeping lives in arrays over the fixed population ``X`` (countries never appear or vanish):
``empire[i]`` is country i's empire, ``imperialist[e]`` the country ruling empire e (-1 once eliminated).
NICA (nica.py) subclasses this and replaces only :meth:`ICA.assimilate`.
"""

from __future__ import annotations

import numpy as np

from .base import Optimizer, checks


def _normalised_power(cost: np.ndarray) -> np.ndarray:
    """``|C_n / sum C|`` with ``C_n = c_n - max c``; uniform when every cost is equal."""
    c = cost - np.max(cost)
    total = c.sum()
    if not np.isfinite(total) or total == 0.0:
        return np.full(cost.size, 1.0 / cost.size)
    return np.abs(c / total)


class ICA(Optimizer):
    name = "ica"
    options = {
        "population": (100, checks["positive_int"]),
        "n_imperialists": (6, checks["positive_int"]),
        "beta": (2.0, checks["positive"]),
        "xi": (0.2, checks["non_negative"]),
        "revolution_rate": (0.3, checks["fraction"]),
        "revolution_damping": (0.99, checks["fraction"]),
    }

    # ----- set-up --------------------------------------------------------------------------------------
    def initialize(self) -> None:
        p = self.params
        n = p["population"]
        n_imp = min(p["n_imperialists"], max(1, n - 1))
        X = self.random_population(n)
        f = self.evaluate(X)
        order = np.argsort(f, kind="stable")
        self.X, self.f = X, f
        self.imperialist = order[:n_imp].copy()
        colonies = order[n_imp:]
        share = _normalised_power(f[self.imperialist])
        counts = np.round(share * colonies.size).astype(int)
        # Rounding can over- or under-shoot the colony count: the strongest empire absorbs the difference.
        counts[0] += colonies.size - counts.sum()
        while counts[0] < 0:
            j = int(np.argmax(counts))
            counts[j] -= 1
            counts[0] += 1
        self.empire = np.empty(n, dtype=np.intp)
        self.empire[self.imperialist] = np.arange(n_imp)
        self.empire[self.rng.permutation(colonies)] = np.repeat(np.arange(n_imp), counts)
        self.revolution_rate = p["revolution_rate"]
        self.velocity = np.zeros_like(X)

    # ----- one generation ------------------------------------------------------------------------------
    def step(self) -> None:
        # Membership changes only in compete(), at the end of the generation: one matrix serves the step.
        members = self._members = self.members()
        colonies = self.colony_indices()
        if colonies.size > self.evaluate.remaining:
            colonies = np.sort(self.rng.permutation(colonies)[:int(self.evaluate.remaining)])
        if colonies.size:
            self.X[colonies] = self.clip(self.assimilate(colonies))
            self.revolve(colonies)
            self.f[colonies] = self.evaluate(self.X[colonies])
        self.revolution_rate *= self.params["revolution_damping"]
        self.exchange(members)
        self.compete(members)

    def colony_indices(self) -> np.ndarray:
        is_colony = np.ones(self.X.shape[0], dtype=bool)
        is_colony[self.imperialist[self.imperialist >= 0]] = False
        return np.flatnonzero(is_colony)

    def members(self) -> np.ndarray:
        """Membership matrix: ``members[e, i]`` is True when country i belongs to empire e."""
        return self.empire[None, :] == np.arange(self.imperialist.size)[:, None]

    def assimilate(self, colonies: np.ndarray) -> np.ndarray:
        """New positions of ``colonies`` after moving toward their imperialists (step 1)."""
        target = self.X[self.imperialist[self.empire[colonies]]]
        x = self.X[colonies]
        return x + self.params["beta"] * self.rng.random(x.shape) * (target - x)

    def revolve(self, colonies: np.ndarray) -> None:
        k = int(round(self.revolution_rate * colonies.size))
        if k:
            chosen = colonies[self.rng.permutation(colonies.size)[:k]]
            self.X[chosen] = self.random_population(k)
            self.velocity[chosen] = 0.0

    def exchange(self, members: np.ndarray) -> None:
        """A colony better than its imperialist takes over the empire (step 3)."""
        alive = self.imperialist >= 0
        best = np.where(members, self.f, np.inf).argmin(axis=1)      # first of equals, as a stable sort
        better = alive & (self.f[best] < self.f[np.where(alive, self.imperialist, 0)])
        self.imperialist[better] = best[better]

    def total_cost(self, members: np.ndarray | None = None):
        """``TC_n = c(imp_n) + xi * mean(c(colonies_n))`` for every alive empire (step 4)."""
        members = self.members() if members is None else members
        alive = np.flatnonzero(self.imperialist >= 0)
        m = members[alive]
        imp_cost = self.f[self.imperialist[alive]]
        n_col = m.sum(axis=1) - 1
        with np.errstate(invalid="ignore", divide="ignore"):
            col_sum = np.where(m, self.f, 0.0).sum(axis=1) - imp_cost
            col_mean = np.where(n_col > 0, col_sum / np.maximum(n_col, 1), 0.0)
        tc = imp_cost + self.params["xi"] * np.where(np.isfinite(col_mean), col_mean, np.inf)
        return alive, tc, n_col

    def compete(self, members: np.ndarray | None = None) -> None:
        """Imperialistic competition and elimination of powerless empires (step 5)."""
        members = self.members() if members is None else members
        alive, tc, n_col = self.total_cost(members)
        if alive.size < 2:
            return
        finite = np.isfinite(tc)
        if finite.any():
            tc = np.where(finite, tc, tc[finite].max() + 1.0 + abs(tc[finite].max()))
        w = int(np.argmax(tc))
        weakest = alive[w]
        P = _normalised_power(tc)
        D = P - self.rng.random(alive.size)
        D[w] = -np.inf
        v = int(np.argmax(D))
        winner = alive[v]
        if n_col[w] > 0:
            col = members[weakest].copy()
            col[self.imperialist[weakest]] = False
            self.empire[np.flatnonzero(col)[int(np.argmax(self.f[col]))]] = winner
            n_col[w] -= 1
            n_col[v] += 1
        else:
            self.empire[self.imperialist[weakest]] = winner
            self.imperialist[weakest] = -1
            n_col[v] += 1
            n_col[w] = -1
        # Every other empire left without colonies is powerless too: its imperialist joins the winner.
        lonely = alive[(n_col == 0) & (alive != winner)]
        if lonely.size:
            self.empire[self.imperialist[lonely]] = winner
            self.imperialist[lonely] = -1

    def population_mean(self) -> float:
        mean = float(self.f.mean())
        return mean if np.isfinite(mean) else super().population_mean()
