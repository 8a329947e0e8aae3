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

Every comparison and power uses the countries' merit (base.merit: the cost, or Deb's scalar for infeasible
countries), so a feasible country always outranks an infeasible one. Normalised powers subtract the maximum cost (``C_n = c_n - max c``), so they are shift-invariant and keep the
ranking for negative costs (mealpy 3.0.2's ``c - (max + min)`` does not). The population size is constant:
a colony changes empire by relabelling, never by copying. Degenerate cases: when all costs in a comparison
are equal, powers are uniform.

The bookkeeping lives in arrays over the fixed population ``X`` (countries never appear or vanish):
``empire[i]`` is country i's empire, ``imperialist[e]`` the country ruling empire e and ``n_colonies[e]`` its
colony count. An eliminated empire is dropped from these arrays and the others, in their order, renumbered.
NICA (nica.py) subclasses this and replaces only :meth:`ICA.assimilate`.
"""

from __future__ import annotations

import math

import numpy as np

from .base import Optimizer, checks, merit


def _normalised_power(cost: np.ndarray) -> np.ndarray:
    """``|C_n / sum C|`` with ``C_n = c_n - max c``; uniform when every cost is equal."""
    c = cost - cost.max()
    total = c.sum()
    if not math.isfinite(total) or total == 0.0:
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
        X = self.initial_population(n)
        self.f, self.cv = self.evaluate(X)
        self.m = f = merit(self.f, self.cv)
        order = np.argsort(f, kind="stable")
        self.X = X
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
        self.n_colonies = counts.astype(np.intp)
        self._empire_ids = np.arange(n_imp)
        self._colonies = None
        self.revolution_rate = p["revolution_rate"]

    # ----- one generation ------------------------------------------------------------------------------
    def step(self) -> None:
        # Membership changes only in compete(), at the end of the generation: one matrix serves the step.
        members = self._members = self.members()
        colonies = self.colony_indices()
        if colonies.size > self.evaluate.remaining:
            colonies = np.sort(self.rng.permutation(colonies)[:int(self.evaluate.remaining)])
        if colonies.size:
            moved = self.clip(self.assimilate(colonies))
            revolved = self.revolve(colonies, moved)
            self.settle(colonies, moved, revolved)
            self.m = merit(self.f, self.cv)
        self.revolution_rate *= self.params["revolution_damping"]
        self.exchange(members)
        self.compete(members)

    def colony_indices(self) -> np.ndarray:
        """Every country that is not an imperialist, ascending; recomputed only when an imperialist changes."""
        if self._colonies is None:
            is_colony = np.ones(self.X.shape[0], dtype=bool)
            is_colony[self.imperialist] = False
            self._colonies = np.flatnonzero(is_colony)
        return self._colonies

    def members(self) -> np.ndarray:
        """Membership matrix: ``members[e, i]`` is True when country i belongs to empire e."""
        return self.empire == self._empire_ids[:, None]

    def assimilate(self, colonies: np.ndarray) -> np.ndarray:
        """New positions of ``colonies`` after moving toward their imperialists (step 1)."""
        target = self.X.take(self.imperialist[self.empire[colonies]], axis=0)
        x = self.X.take(colonies, axis=0)
        return x + self.params["beta"] * self.rng.random(x.shape) * (target - x)

    def settle(self, colonies: np.ndarray, moved: np.ndarray, revolved: np.ndarray) -> None:
        """Evaluate the new positions ``moved`` of ``colonies`` and put the colonies there (``revolved``: the
        ones revolution re-drew; NICA's greedy end-game keeps a colony where it was unless its move improved)."""
        self.X[colonies] = moved
        self.f[colonies], self.cv[colonies] = self.evaluate(moved)

    def revolve(self, colonies: np.ndarray, moved: np.ndarray) -> np.ndarray:
        """Re-draw ``round(rate * m)`` random rows of ``moved`` (the new positions of ``colonies``) uniformly
        in the box (step 2); returns the re-drawn countries."""
        k = int(round(self.revolution_rate * colonies.size))
        if not k:
            return colonies[:0]
        chosen = self.rng.permutation(colonies.size)[:k]
        moved[chosen] = self.random_population(k)
        return colonies[chosen]

    def exchange(self, members: np.ndarray) -> None:
        """A colony better than its imperialist takes over the empire (step 3)."""
        cost = np.where(members, self.m, np.inf)                     # (n_emp, n), inf outside the empire
        best = cost.argmin(axis=1)                                    # first of equals, as a stable sort
        # The best *member's* cost: when every member costs inf, argmin points outside the empire.
        better = cost[self._empire_ids, best] < self.m[self.imperialist]
        if better.any():
            self.imperialist[better] = best[better]
            self._colonies = None

    def total_cost(self, members: np.ndarray | None = None) -> np.ndarray:
        """``TC_n = c(imp_n) + xi * mean(c(colonies_n))`` for every empire (step 4)."""
        members = self.members() if members is None else members
        imp_cost = self.m[self.imperialist]
        n_col = self.n_colonies
        with np.errstate(invalid="ignore", divide="ignore"):
            col_mean = (np.where(members, self.m, 0.0).sum(axis=1) - imp_cost) / n_col
            usual = math.isfinite(col_mean.sum())
        if not usual:                            # no colonies, or an infinitely bad country (rare)
            col_mean = np.where(n_col > 0, col_mean, 0.0)
            col_mean = np.where(np.isfinite(col_mean), col_mean, np.inf)
        return imp_cost + self.params["xi"] * col_mean

    def compete(self, members: np.ndarray | None = None) -> None:
        """Imperialistic competition and elimination of powerless empires (step 5)."""
        members = self.members() if members is None else members
        if self.imperialist.size < 2:
            return
        tc = self.total_cost(members)
        if not math.isfinite(tc.sum()):
            finite = np.isfinite(tc)
            if finite.any():
                tc = np.where(finite, tc, tc[finite].max() + 1.0 + abs(tc[finite].max()))
        weakest = int(tc.argmax())
        D = _normalised_power(tc) - self.rng.random(tc.size)
        D[weakest] = -np.inf
        winner = int(D.argmax())
        n_col = self.n_colonies
        if n_col[weakest] > 0:
            col = members[weakest].nonzero()[0]
            col = col[col != self.imperialist[weakest]]
            self.empire[col[int(self.m[col].argmax())]] = winner       # its weakest colony (first of equals)
            n_col[weakest] -= 1
            n_col[winner] += 1
        # An empire without colonies (the weakest, or any other) is powerless: its imperialist joins the winner
        # (which may have none yet itself when the weakest had none to give).
        if not n_col.all():
            lonely = np.flatnonzero(n_col == 0)
            self.eliminate(lonely[lonely != winner], winner)

    def eliminate(self, empires: np.ndarray, winner: int) -> None:
        """Empires ``empires`` end, their imperialists become colonies of ``winner``; the other empires keep
        their order and are renumbered 0, 1, ..."""
        self.empire[self.imperialist[empires]] = winner
        self.n_colonies[winner] += empires.size
        keep = np.ones(self.imperialist.size, dtype=bool)
        keep[empires] = False
        self.empire = (np.cumsum(keep) - 1)[self.empire]
        self.imperialist = self.imperialist[keep]
        self.n_colonies = self.n_colonies[keep]
        self._empire_ids = self._empire_ids[:self.imperialist.size]
        self._colonies = None
