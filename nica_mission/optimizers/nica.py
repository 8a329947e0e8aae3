"""Newtonian Imperialist Competitive Algorithm (the seed paper, section 3).

NICA keeps ICA's empires, revolution, exchange and competition (ica.py) and replaces assimilation with a
gravitational move. Within each empire every colony i is pulled by its imperialist and by the other colonies
of the same empire.

Powers, eqs. (10)-(14), over the members of the empire (imperialist and colonies), minimisation::

    strong = min_j fit_j                      (13)
    weak   = max_j fit_j                      (14)
    c_i = (fit_i - weak) / (strong - weak)    (11)   best member 1, worst 0
    C_i = c_i / sum_j c_j                     (12)   gravitational = inertial power (10)

Force, acceleration and move, eqs. (3)-(8)::

    E_ij = zeta(t) * C_i * C_j / (D_ij + eps) * (x_j - x_i)     (3)   D_ij = ||x_i - x_j||_2   (4)
    E_i  = sum_{j != i} rand_j * E_ij                            (5)   rand_j ~ U[0, 1]
    a_i  = E_i / C_i                                             (6)
    v_i <- rand_i * v_i + a_i                                    (7)   rand_i ~ U[0, 1]
    x_i <- x_i + v_i                                             (8)

with the pull fading over the run, eq. (9): ``zeta(t) = zeta0 * (t0 / t) ** alpha``, ``alpha < 1``, t0 = 1 and
t the generation (1, 2, ...).

Guards for the cases the formulas leave open:

* ``C_i = 0`` (the empire's weakest member): eq. (6) divides by C_i, but C_i also multiplies every E_ij, so
  ``a_i = zeta * sum_j rand_j C_j (x_j - x_i) / (D_ij + eps)`` is computed directly; it is finite for every i.
* ``strong == weak`` (all members equally fit): every c_i = 1, i.e. equal powers.
* ``D_ij = 0``: eps (1e-12 of the box) keeps the quotient finite, and then ``x_j - x_i = 0`` anyway.
* A move that leaves the box is clipped to it and the velocity component that pushed it out is zeroed.

Units. The paper's zeta0 = 10 (Table 2) is stated for its [-10, 10] benchmark box. The force is therefore
computed in the search box mapped onto [-10, 10]^dim, so zeta0 keeps the paper's meaning on any problem (on
the benchmark functions the mapping is the identity).
"""

from __future__ import annotations

import numpy as np

from .base import checks
from .ica import ICA

_PAPER_HALF_WIDTH = 10.0
_EPS = 1e-12


def _alpha_below_one(v):
    return None if checks["positive"](v) is None and v < 1.0 else "a number in (0, 1)"


class NICA(ICA):
    name = "nica"
    options = {
        "population": (100, checks["positive_int"]),
        "n_imperialists": (6, checks["positive_int"]),
        "xi": (0.2, checks["non_negative"]),
        "zeta0": (10.0, checks["positive"]),
        "alpha": (0.9, _alpha_below_one),
        "revolution_rate": (0.3, checks["fraction"]),
        "revolution_damping": (0.99, checks["fraction"]),
    }

    def zeta(self) -> float:
        """Eq. (9) with t0 = 1."""
        return self.params["zeta0"] * (1.0 / max(self.iteration, 1)) ** self.params["alpha"]

    def powers(self) -> np.ndarray:
        """C_i of eqs. (11)-(12) for every country, computed within its own empire."""
        n_emp = self.imperialist.size
        f = np.where(np.isfinite(self.f), self.f, np.nan)
        member = self.empire[None, :] == np.arange(n_emp)[:, None]           # (n_emp, n)
        strong = np.where(member & ~np.isnan(f), f, np.inf).min(axis=1)[self.empire]     # eq. (13)
        weak = np.where(member & ~np.isnan(f), f, -np.inf).max(axis=1)[self.empire]      # eq. (14)
        with np.errstate(invalid="ignore", divide="ignore"):
            c = (f - weak) / (strong - weak)                                  # eq. (11)
        c = np.where(np.isfinite(strong) & (strong == weak), 1.0, c)          # all members equally fit
        c = np.where(np.isfinite(c), c, 0.0)                                  # an infinitely bad member has no pull
        total = np.bincount(self.empire, weights=c, minlength=n_emp)[self.empire]
        return np.where(total > 0, c / np.where(total > 0, total, 1.0), 0.0)  # eq. (12)

    def assimilate(self, colonies: np.ndarray) -> np.ndarray:
        """Gravitational move of eqs. (3)-(8) for ``colonies`` (replaces ICA's assimilation)."""
        half = (self.upper - self.lower) / 2.0
        half = np.where(half > 0, half, 1.0)[:, None]
        centre = ((self.upper + self.lower) / 2.0)[:, None]
        S = np.ascontiguousarray((self.X.T - centre) * (_PAPER_HALF_WIDTH / half))   # (dim, n), paper units
        C = self.powers()
        xi = S[:, colonies]                                                # (dim, m)
        diff = S[:, None, :] - xi[:, :, None]                              # (dim, m, n): x_j - x_i
        D = np.sqrt(np.einsum("dmn,dmn->mn", diff, diff))                 # eq. (4)
        # Eqs. (3), (5), (6): a_i = zeta sum_j rand_j C_j (x_j - x_i) / (D_ij + eps), j in i's empire.
        # j = i needs no mask: its x_j - x_i is exactly 0.
        W = self.rng.random(D.shape)
        W *= C
        W /= D + _EPS
        W *= self.empire[colonies][:, None] == self.empire[None, :]
        accel = self.zeta() * np.einsum("mn,dmn->md", W, diff)
        v = self.rng.random((colonies.size, 1)) * self.velocity[colonies] + accel   # eq. (7)
        new = xi.T + v                                                     # eq. (8)
        out = (new < -_PAPER_HALF_WIDTH) | (new > _PAPER_HALF_WIDTH)
        self.velocity[colonies] = np.where(out, 0.0, v)
        return centre.T + new * (half.T / _PAPER_HALF_WIDTH)
