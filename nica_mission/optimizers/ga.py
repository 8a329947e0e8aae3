"""Real-coded genetic algorithm: tournament selection, blend crossover, Gaussian mutation, (mu + lambda) survival.

Each generation, for the whole population at once:

1. **Selection.** Each parent is the best of ``tournament`` individuals drawn uniformly with replacement.
2. **Crossover.** With probability ``crossover`` a pair of parents (p, q) is recombined gene by gene,
   ``child_1 = p + b_1 (q - p)``, ``child_2 = q + b_2 (p - q)``, ``b ~ U(-blend, 1 + blend)`` (blend crossover,
   BLX-alpha); otherwise the children are copies of the parents.
3. **Mutation.** Each gene mutates with probability ``mutation``: ``x <- x + N(0, (mutation_scale *
   (upper - lower))^2)``; the result is clipped to the box.
4. **Survival** (``survivors = "plus"``, the default): the ``population`` children are evaluated and the best
   ``population`` of parents and children together form the next generation ((mu + lambda) truncation, as in
   evolution strategies; ranked by ``(cv, f)``). ``survivors = "generational"``: the ``elite`` best parents
   pass unchanged and ``population - elite`` children replace the rest.

Under a budget too small for a whole brood, fewer children are made (and, generational, the best non-elite
survivors of the previous generation fill the places of the children not made).

Why (mu + lambda). The generational GA with 2 elites (this module's earlier default) lost to mealpy's BaseGA
at equal evaluations (benchmarks/peers.py: our gap above the true minima 4.48x theirs): with tournament 2 the
selection pressure is low and a good child is lost one generation later unless it is one of the 2 elites, so
on F3 no run of 20 left the wide trap at -16.13 (mean -17.58). mealpy keeps a child only when it beats a
parent. Measured at 10,000 evaluations, 20 runs (``python benchmarks/nica_study.py --suite both --evaluations
10000 --config ga:ga --config plus:ga:survivors='plus',elite=0 ...``): runs within 1e-3 of the true minimum
over F1-F4 and the held-out Rastrigin/Ackley/Griewank/Schwefel in 2 and 10 dimensions, 110 of 240
generational, 145 of 240 with (mu + lambda) (F3 0 -> 16 of 20; the 10-D medians fall, e.g. Ackley 3.81 ->
0.21, Schwefel 1050 -> 366); a tournament of 4 instead gave 136; random-reset mutation instead of Gaussian 23
of 40 against 30 on F1-F4 (10 runs, generational).

Defaults from the paper's Table 2: population 100, crossover 0.7, mutation rate 0.2 (per gene, as in Haupt &
Haupt's real-valued GA). The tournament size (2), the elite count (2, generational only), ``blend`` (0.25),
``mutation_scale`` (0.1) and the survival are not in the paper; they are common choices.
"""

from __future__ import annotations

import numpy as np

from .base import Optimizer, best_of, checks, gaussian_mutation, merit, ranking, tournament


def _non_negative_int(v):
    return None if isinstance(v, (int, np.integer)) and not isinstance(v, bool) and v >= 0 else "a whole number >= 0"


class GA(Optimizer):
    name = "ga"
    options = {
        "population": (100, checks["positive_int"]),
        "crossover": (0.7, checks["fraction"]),
        "mutation": (0.2, checks["fraction"]),
        "tournament": (2, checks["positive_int"]),
        "elite": (2, _non_negative_int),
        "blend": (0.25, checks["non_negative"]),
        "mutation_scale": (0.1, checks["positive"]),
        "survivors": ("plus", lambda v: None if v in ("plus", "generational") else "'plus' or 'generational'"),
    }

    def __init__(self, **options):
        super().__init__(**options)
        if self.params["elite"] >= self.params["population"]:
            raise ValueError(f"elite: expected fewer than population {self.params['population']}, "
                             f"got {self.params['elite']!r}")

    def initialize(self) -> None:
        self.X = self.initial_population(self.params["population"])
        self.f, self.cv = self.evaluate(self.X)

    def step(self) -> None:
        p = self.params
        n, dim = self.X.shape
        plus = p["survivors"] == "plus"
        if plus:
            k = int(min(n, self.evaluate.remaining))
        else:
            order = ranking(self.f, self.cv)
            elite = order[:p["elite"]]
            k = int(min(n - elite.size, self.evaluate.remaining))
        pairs = (k + 1) // 2
        winners = tournament(self.rng, merit(self.f, self.cv), 2 * pairs, p["tournament"])
        parents = self.X.take(winners, axis=0).reshape(2, pairs, dim)     # parents[0] = p, parents[1] = q
        # Blend crossover on a share of the pairs: (child_1, child_2) = (p + b_1 (q - p), q + b_2 (p - q)).
        cross = self.rng.random((pairs, 1)) < p["crossover"]
        beta = self.rng.uniform(-p["blend"], 1.0 + p["blend"], size=(2, pairs, dim))
        children = np.where(cross, parents + beta * (parents[::-1] - parents), parents).reshape(2 * pairs, dim)[:k]
        children = gaussian_mutation(self.rng, children, p["mutation"], p["mutation_scale"] * self._width)
        self.clip(children, out=children)
        fc, cvc = self.evaluate(children)
        if plus:
            self.X, self.f, self.cv = best_of(np.concatenate([self.X, children]), np.concatenate([self.f, fc]),
                                              np.concatenate([self.cv, cvc]), n)
            return
        survivors = order[elite.size:elite.size + (n - elite.size - k)]
        keep = np.concatenate([elite, survivors])
        self.X = np.concatenate([self.X.take(keep, axis=0), children])
        self.f = np.concatenate([self.f[keep], fc])
        self.cv = np.concatenate([self.cv[keep], cvc])
