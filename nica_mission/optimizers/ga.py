"""Real-coded genetic algorithm: tournament selection, blend crossover, Gaussian mutation, elitism.

Each generation, for the whole population at once:

1. **Elitism.** The ``elite`` best individuals pass to the next generation unchanged (and are not
   re-evaluated).
2. **Selection.** Each parent is the best of ``tournament`` individuals drawn uniformly with replacement.
3. **Crossover.** With probability ``crossover`` a pair of parents (p, q) is recombined gene by gene,
   ``child_1 = p + b_1 (q - p)``, ``child_2 = q + b_2 (p - q)``, ``b ~ U(-blend, 1 + blend)`` (blend crossover,
   BLX-alpha); otherwise the children are copies of the parents.
4. **Mutation.** Each gene mutates with probability ``mutation``: ``x <- x + N(0, (mutation_scale *
   (upper - lower))^2)``; the result is clipped to the box.

The ``population - elite`` children are evaluated and, with the elites, form the next population, so the
population size is constant. Under a budget too small for a whole brood, the best non-elite survivors of the
previous generation fill the places of the children not made.

Defaults from the paper's Table 2: population 100, crossover 0.7, mutation rate 0.2 (per gene, as in Haupt &
Haupt's real-valued GA). The tournament size (2), the elite count (2), ``blend`` (0.25) and
``mutation_scale`` (0.1) are not in the paper; they are common choices.
"""

from __future__ import annotations

import numpy as np

from .base import Optimizer, checks, merit, ranking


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
    }

    def __init__(self, **options):
        super().__init__(**options)
        if self.params["elite"] >= self.params["population"]:
            raise ValueError(f"elite: expected fewer than population {self.params['population']}, "
                             f"got {self.params['elite']!r}")

    def initialize(self) -> None:
        self.X = self.random_population(self.params["population"])
        self.f, self.cv = self.evaluate(self.X)

    def step(self) -> None:
        p = self.params
        n, dim = self.X.shape
        order = ranking(self.f, self.cv)
        elite = order[:p["elite"]]
        k = int(min(n - elite.size, self.evaluate.remaining))
        pairs = (k + 1) // 2
        # Tournament selection of 2 * pairs parents.
        entrants = self.rng.integers(0, n, size=(2 * pairs, p["tournament"]))
        winners = entrants[np.arange(2 * pairs), merit(self.f, self.cv)[entrants].argmin(axis=1)]
        parents = self.X.take(winners, axis=0).reshape(2, pairs, dim)     # parents[0] = p, parents[1] = q
        # Blend crossover on a share of the pairs: (child_1, child_2) = (p + b_1 (q - p), q + b_2 (p - q)).
        cross = self.rng.random((pairs, 1)) < p["crossover"]
        beta = self.rng.uniform(-p["blend"], 1.0 + p["blend"], size=(2, pairs, dim))
        children = np.where(cross, parents + beta * (parents[::-1] - parents), parents).reshape(2 * pairs, dim)[:k]
        # Gaussian mutation of a share of the genes.
        mutate = self.rng.random(children.shape) < p["mutation"]
        noise = self.rng.standard_normal(children.shape) * (p["mutation_scale"] * self._width)
        children = np.where(mutate, children + noise, children)
        self.clip(children, out=children)
        fc, cvc = self.evaluate(children)
        survivors = order[elite.size:elite.size + (n - elite.size - k)]
        keep = np.concatenate([elite, survivors])
        self.X = np.concatenate([self.X.take(keep, axis=0), children])
        self.f = np.concatenate([self.f[keep], fc])
        self.cv = np.concatenate([self.cv[keep], cvc])
