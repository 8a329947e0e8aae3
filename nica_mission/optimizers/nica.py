"""Newtonian Imperialist Competitive Algorithm (the seed paper, section 3), as the paper reads and repaired.

NICA keeps ICA's empires, revolution, exchange and competition (ica.py) and replaces assimilation with a
gravitational move. Within each empire every colony i is pulled by its imperialist and by the other colonies
of the same empire. Two variants share everything but the move:

* ``variant = "repaired"`` (the default): the paper's masses and forces with the three measured defects of
  its reading repaired (section "The repaired move" below);
* ``variant = "paper"``: eqs. (3)-(9) as printed, with Table 2's zeta0 = 10, so Table 3 stays reproducible
  (``nica-mission benchmark functions --option nica.variant=paper``).

The paper's reading (``variant = "paper"``)
-------------------------------------------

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

Interpretive choices (each tried against the alternatives; numbers: 20 runs, population 100, 100
generations, hits = runs ending within 1e-3 of the true minimum of F1/F2/F4):

* Eq. (3) (force ``/(D + eps)`` times the displacement, i.e. a pull of distance-independent size), not eq.
  (1)'s ``1/D^2``: the ``1/D^2`` and ``1/D`` magnitudes fling close pairs apart and do worse everywhere
  (F1 mean -0.03 to -0.11 instead of -0.2, 0-1 hits on F2).
* Powers normalised within the empire (the text: "the force applied on each colony by its imperialist and all
  other local colonies"); normalising over the whole population makes the pull weaker and worse (F2 0-7/20).
* Only colonies move; the imperialist feeling the forces as well changes nothing measurable (F4 0-1/20).
* rand_j per (i, j) pair, rand_i per colony; velocity kept between generations, reset on revolution.
* alpha, not given in Table 2 (its two "zeta" rows are xi = 0.2 and zeta(t0) = 10): 0.3, from a sweep over
  0.1-0.99 on F1-F4. alpha = 0.3 is the best or near best on every function and reproduces the paper's own
  NICA row closely (F2 -0.3351 vs -0.336, F3 -19.29 vs -19.51, F4 -18.05 vs -18.13 average best-so-far);
  alpha near 1 lets the pull fade too early (F2 2/20 hits, F3 -16.3).
* The rest of ICA (revolution at ICA's rate and damping) is kept, as the paper says.

What the reading cannot do. With these equations and ICA's revolution, NICA does not end within 1e-3 of F1's
or F4's minimum in 19 of 20 runs at the paper's budget (0-1/20 for every alpha, zeta0 in 0.5-20, either
distance law, either power normalisation; 0/10 on F4 even after 1000 generations, when F1 reaches 10/10).
Two causes, measured: (1) the pull on a colony is the power-weighted sum of unit vectors toward *all* members
of its empire, so colonies gather at the empire's weighted geometric median rather than at the imperialist
(on F4, with the imperialist in a corner basin, not one colony of 96 comes within 0.5 of it in the whole run;
the median distance stays about 13); (2) revolution re-draws 11-30 % of the colonies each generation, and the
fading pull (a step of about zeta(t) / 2 per generation) cannot bring them back before they are re-drawn
again. Without revolution the move itself converges (a 3-D convex bowl to 1e-6; F1 14/20 and F2 20/20 at
alpha 0.9), but then F4's corner minima are never found (mean -14.9). The paper's own Table 3 agrees: its
NICA median best-so-far on F4 is -18.23, 0.32 above the minimum, so most of its runs missed by more than 1e-3.

Scale in many dimensions. The pull has a fixed Euclidean size, so its share per coordinate falls like
1/sqrt(dim): on the 18-dimensional default mission zeta0 = 10 is timid (mean best 3788 s over 10 runs,
against ICA's 2664 s); zeta0 = 100 gives 2764 s, 300 gives 2804 s, 1000 gives 3161 s. The paper variant keeps
Table 2's 10; a mission can set ``zeta0`` in its [planner] section.

The repaired move (``variant = "repaired"``, the default)
-------------------------------------------------------
The powers C_i of eqs. (10)-(14), the pull of each colony toward stronger members of its own empire, the
random weights rand_j of eq. (5), the cancellation of C_i in eqs. (3) and (6) and all of ICA around the move
stay. Four things in the move change, each borrowed from how the gravitational search algorithm (GSA:
Rashedi, Nezamabadi-pour & Saryazdi, "GSA: A Gravitational Search Algorithm", Information Sciences 179, 2009)
and ICA itself solved the same problem; two more (items 5 and 6) are about what a colony keeps and where
revolution re-draws it::

    a_i = G U(0, 1)^dim * sum_{j in Kbest(e_i), j != i} rand_j C'_j (x_j - x_i)      C' = C renormalised on Kbest
    x_i <- x_i + a_i + inertia * rand_i * v_i                                       (inertia = 0 by default)

1. **A pull proportional to the distance** (the paper's ``/(D_ij + eps)`` dropped). With it the step has a
   fixed size zeta(t), whatever the distance: 1/sqrt(dim) of it per coordinate, and too slow to bring a
   re-drawn colony back before revolution draws it again (causes (2) and "scale" above). Proportional to
   ``x_j - x_i``, the step is a share of the distance (scale-free: the same in any box and any dimension) and
   a re-drawn colony comes back in a few generations, so revolution pays again: without it the repaired NICA
   hits 32 of 40 on F1-F4 instead of 35 (10 runs, inertia 0.5; ``benchmarks/nica_study.py``) and 31 of 80
   on the held-out functions instead of 54 (10 runs, 200 generations). The per-coordinate U(0, 1) is ICA's
   deviation from the straight line (and GSA's per-dimension rand): 51 against 46 of 80 held-out hits
   without it (inertia 0, 200 generations).
2. **GSA's Kbest**: only the Kbest strongest members of an empire attract; Kbest falls linearly from every
   member at the first generation to the imperialist alone at ``kbest_end`` (0.5) of the planned run, and no
   later than the revolution's time constant 1 / (1 - revolution_damping), 100 generations. Early,
   colonies are pulled toward the empire's good members (the paper's idea, exploration); late, the weighted
   median of cause (1) is gone and colonies close on the imperialist. On F4, at generation 100, 56 % of the
   colonies lie within 0.5 of their imperialist (median distance 0.25) against 0 % (median 11.4) for the
   paper's move (5 runs). F1-F4 hits of 40 (10 runs, pull 1 with G = 2 and eq. (7) as printed): every member
   attracting all run long 7, Kbest reaching the imperialist at the end of the run 19, at half of it 30. The
   cap: once revolution has faded (0.99^t), a swarm still pulled toward many members contracts on their
   weighted median with nothing left to explore; on the random routes at 2000 generations (2 runs) Kbest
   ending at half the run gave the worst median of four on 7 of 8 routes (a long fixed-wing one 1884 s,
   against ICA 1800 s, GA 1761 s), ending at generation 106 the best on 7 of 8 (that route 1779 s); the cap ends it at 100.
3. **No velocity memory** (``inertia = 0``; eq. (7) keeps ``rand_i v_i`` scaled by ``inertia``). With a pull
   proportional to the distance the memory makes colonies overshoot and orbit: F1-F4 hits 30 of 40 with eq.
   (7) as printed, 35 with half of it, 40 without (10 runs, kbest_end 0.5); on F3 0, 5 and 10 of 10.
4. **A constant G** (``alpha = 0``) of 4: with one attractor the mean step is then G E[U] E[rand_j] = 1 times
   the distance, as ICA's beta E[U] = 2 x 0.5. Fading G (eq. (9), alpha 0.3 from zeta0 3) lost (31 against 35
   of 40). G = 2, 3, 4 trade precision against exploration: on F1-F4 and the held-out functions at 20 runs
   (a development version) 146 (G = 2, kbest_end 0.3, inertia 0.5), 151 (G = 3) and 149 (G = 4) of 240
   hits, ICA 148; on held-out random routes (``benchmarks/planner_routes.py``:
   2 random launch/landing pairs per shipped DTM, 5 runs) they tie within 0.2 % except one long fixed-wing
   route, 1814 s (G = 3) against 1782 s (G = 4), ICA 1798 s; G = 4 had the lowest median on 6 of the 8 routes.
5. **No move raises a colony's constraint violation** (``greedy = "violation"``): Deb's first rule (a
   feasible point beats an infeasible one, a smaller violation a larger one) applied to the move itself, so a
   feasible colony stays feasible and an infeasible one does not drift further out; revolution still re-draws
   regardless. Why: on a mission the clearance is active along the fastest route and, over a DTM's quads,
   rugged: of 21 evenly spaced points on the straight line between two feasible White Mountains routes (1440
   and 1442 s), 17 break S_d, by 0.2-9.2 m, so most moves of a feasible colony land infeasible and its
   pull is wasted. On an unconstrained problem no move raises a violation, so the benchmark functions run
   bit-identically (151 of 240, as below). Measured (20 runs, the spec's budget) on the held-out random
   pairs where the algorithms differ (``python benchmarks/planner_routes.py --runs 20 --config nica:nica
   --config "off:nica:greedy='off'"``): the no-fly pairs 3665.8 and 2311.0 s against 3666.5 and 2314.4 with
   every move taken, the inspection pairs 1742.2 and 1775.8 against 1743.2 and 1780.8, the band pair 534.4
   against 533.8; over the shipped specs at seeds (1, 0-9) the median stands 0.34 % below the best peer's on
   average against 0.23 %. Deb's full greedy rule (``"on"``: a move is taken only if it improves) does as
   well on the missions (0.36 %) but costs the functions (144 of 240: colonies stop exploring).
6. **Revolution from a memory once the imperialist alone attracts** (``revolution = "late-memory"``): from
   the generation Kbest reaches the imperialist (item 2), a revolving colony is re-drawn as a member of a
   memory, the best ``population`` points ever evaluated (Deb's rule; the (mu + lambda) pool of the GA and of
   memory-keeping GSA variants), picked by a binary tournament and moved by the GA's Gaussian mutation (each
   coordinate with probability ``mutation`` = 0.2, at least one, by N(0, (``mutation_scale`` = 0.1 of the
   box)^2)); before that, uniformly in the box, as ICA. Why: with one attractor the colonies contract on it
   whatever they find (with G = 4 the mean squared offset per coordinate shrinks by E[(1 - G U r)^2] = 1 - G/2
   + G^2/9 = 0.78 a generation), and a uniform re-draw of 18 or more coordinates lands far from anything
   good, so the second half of a mission run was nearly wasted: on north_tehran_nofly (seeds (7, 0-3)) NICA's
   best gained 0.9-4.3 s after generation 125 of 200, the GA's 4.7-7.1 s. The memory keeps the good points
   of every empire, including the fallen ones, and their mutations keep exploring near them. Measured (20
   runs, population 100, 100 generations; ``benchmarks/nica_study.py --suite both --config nica:nica
   --config "uniform:nica:revolution='uniform'" --config "memory:nica:revolution='memory'"``): 160 of 240 hits
   against 151 with the uniform revolution (F3 19 of 20 and no run in its trap; the 10-D median gaps fall:
   Rastrigin 2.0 -> 1.0, Ackley 0.05 -> 0.009, Griewank 0.16 -> 0.12, Schwefel 535 -> 475). Why only in the
   second half: from the first generation (``"memory"``) the functions do as well (158) but on a held-out
   no-fly pair (``benchmarks/planner_routes.py --specs missions/north_tehran_nofly.toml --runs 20``, pair #0)
   12 of 20 runs end feasible late against 2 of 20 from the start (uniform 15, ICA 12, GA 3): while no
   route around the zones is known, refining the least-violating ones stops the search for one, the early
   uniform re-draws are what find it. On the 14 held-out pairs (10 runs) the late memory came first on 6,
   from the start 4, uniform 4. Not adopted, measured the same way: the GA's full variation (blend crossover
   of two members, then the mutation) 165 hits but 615 s on the band mission against 611 and one
   north_tehran run of 10 at 4485 s; a memory by crowding (a new point replaces the nearest member it beats,
   to keep distinct routes) no better anywhere; a memory only once it holds a feasible point: the no-fly pair
   15 of 20, the band pair 8 of 20 against 11; mutation_scale 0.05 or 0.2, mutation 0.1: within the runs'
   spread. What it does not change: White Mountains' faster line over the high ground ("What was measured"
   below) is found in 0-2 of 10 runs by every variant here, also with 8, 10 or 12 empires (2, 2, 1 of 10).
   Over seeds (0, 0-29): the shipped NICA 3 of 30, ICA 12; what raises NICA's share costs the functions and
   still leaves it below half, where the median would change family: Kbest starting at 0.3 of the empire 9
   (151 of 240 hits), the imperialist alone from the start 10, each colony attracted only by its 5 nearest
   members (niche GSA's neighbourhood, Yazdani et al. 2014) 8.

As shipped (``python benchmarks/nica_study.py --suite both --config nica:nica --config ica:ica --config
ga:ga --config pso:pso --config "paper:nica:variant='paper'"``, 20 runs, population 100, 100 generations):
hits within 1e-3 of the true minimum over the 12 functions, of 240: repaired NICA 160, ICA 148, GA 145,
PSO 130, the paper's NICA 21. On F1-F4 (Table 3's budget) the repaired NICA hits 20, 20, 19 and 20 of 20
(F3 average best -19.9999: no run in the trap at -16.13, one 2.6e-3 above the minimum; the paper's reading
0, 19, 0, 0); median gaps on the 10-D functions: Rastrigin 1.0 (ICA 17.4, GA 5.8), Ackley 0.009 (ICA 0.005),
Griewank 0.12 (ICA 0.14), Schwefel 475 (GA 366, ICA 711).

Study options (off by default: the defaults above are bit-identical with and without them; each measured,
none adopted; measured before item 6, with the uniform revolution). They answer why NICA's median on the
shipped White Mountains mission stays above the GA's and ICA's (README, "Where NICA stands"), and were
chosen from the gravitational search and ICA literature (``revolution_share`` and ``revolution_scale`` act on
the uniform revolution only):

* ``greedy``: ``"on"``, a colony moves only where its move improves on it (by Deb's rule; revolution
  re-draws regardless), the greedy one-to-one selection of differential evolution and of memory-keeping GSA
  variants such as PSOGSA; ``"late"``, only once Kbest is the imperialist alone (the end-game); ``"off"``,
  every move taken (the shipped default before item 5).
* ``revolution_share`` < 1: a revolving colony re-draws only that share of its coordinates (at least one),
  as mealpy's OriginalICA revolves a share of the variables; ``revolution_scale`` > 0 makes the re-draw a
  Gaussian step of that share of the box (the GA's mutation) instead of uniform.
* ``kbest_start``: the share of an empire attracting at the first generation (1: GSA's every agent);
  ``kbest_min``: the attractors left at the end (GSA's reference code ends at 2 % of the agents, not 1).
* ``mass = "rank"``: masses from the rank within the empire instead of eq. (11)'s linear scale (one very
  infeasible member makes every feasible member's c_i about 1).

What was measured. White Mountains has two route families: a detour south of the high ground (the six free
control points' mean y about 0.43 of the box, 15.48 km) and the line over it (mean y 0.52, 15.22 km, about
15 s faster). Following the best route of seeds 0-3 every few generations: the GA finds the southern family
first and then crosses to the northern one in 3 of 4 runs (between generations 60 and 100; the fourth is
north from generation 20), ICA is north early in 2 and crosses late in 1, NICA crosses in 1 (generations
60-100) and stays south in 3; at three times the budget (60,100 evaluations, 4 seeds) NICA still ends north
in 1 of 4 (median 1454.3 s), the GA in 4 of 4 (1438.7 s). Medians over seeds 0-5 at the spec's budget of 20,100
evaluations (in brackets the runs ending below 1445 s, i.e. north): shipped NICA 1455.4 (1), GA 1439.7 (6),
ICA 1451.7 (1); greedy on 1454.9 (0), late 1454.8 (1); a uniform re-draw of 0.3 of the coordinates 1455.8
(0), with greedy late 1455.5 (0); Gaussian revolution (share 0.2, sigma 0.1 of the box, the GA's mutation)
1455.9 (1), with greedy 1454.5 (1); the same with a revolution that does not fade (revolution_damping 1)
1455.5 (1), with greedy 1455.2 (2); every colony mutated every generation, greedy 1457.8 (1); kbest_end 0.25
1456.2 (1); the imperialist alone from the start (kbest_end 0) 1457.7 (1); kbest_start 0.1, 0.3, 0.5: 1456.5
(1), 1449.7 (2), 1455.5 (1); kbest_min 2 and 3: 1455.7 and 1455.2 (1 each); G = 2, 3, 5, 6: 1460.4, 1459.5,
1455.9, 1455.1; rank masses 1458.0 (0) (the medians: ``python benchmarks/planner_routes.py --shipped --specs
missions/white_mountains.toml --runs 6 --config "gon:nica:greedy='on'" ...``, the same seeds and budget). Every change moves which seeds end north, none how many (0-2 of 6,
as the shipped 1): by generation 80 one empire is left (ICA's competition), and colonies contracting on one
imperialist rarely cross to the other family, where the GA's 100 survivors of (mu + lambda) hold points of
both and its crossover combines them. On F1-F4
and the held-out functions (20 runs, 100 generations, hits of 240) none improves: shipped 151, greedy on 144,
late 149, kbest_start 0.3 144, 0.5 146. So no default changed; closing the gap would take an elitist pool
of distinct routes, which is the GA, not the paper's gravitational assimilation inside ICA's empires.

Structural changes tried since, none adopted (the experiments: branch ``nica3``, commit e9bc9e5; seeds (1,
0-9) on the seven shipped specs at their budgets, "gap" the mean over the specs of NICA's median against the
best peer's, negative when NICA is faster; the shipped default without item 5 stood at -0.23 %):

* several empires kept to the end (the competition stops at 2 or 3 empires; or no competition before half
  or 0.8 of the run, empires as islands): White Mountains north of the high ground in 0-1 of 10 runs, as
  before. More empires from the start (12, 16, 20, 30 instead of 6) do find it more often (3-4 of 10 at
  seeds (0, 0-9)) but cost the functions: 12 empires 143 of 240 and F3 average -19.595 (the target is
  -19.6), 20 empires (with a sampled pull and greedy colonies) 123 and F3 0 of 20; at 200 generations 12
  empires 178 against 184.
* a sampled pull (each colony pulled toward one member drawn by mass: the Monte-Carlo reading of eq. (5),
  which keeps the mean force and has no weighted median): +1.57 % (the band mission 697 s against 616) and
  F3 10 of 20 (average -18.99); with greedy colonies -0.23 %.
* only stronger members attract ("a global movement of all nations towards the countries with more
  power", the paper's section 3): F3 11 of 20, average -18.64.
* ICA's clock on the share of the run (revolution damping, competition and the Kbest cap paced so that a
  200-generation mission goes through a 100-generation run's phases, identical at Table 3's budget): -0.15 %.
* a local polish (a (1 + 20)-ES with 1,000 of the 20,100 evaluations on the best point; north_tehran, 6
  seeds): at most 1.3 s gained. NICA's spread on that mission (3849-3875 s) lies between local optima, not
  in unconverged runs: its best runs beat the GA's (3849.3 against 3851.4 s), its worst lose.
* early progress: on north_tehran NICA's best at generation 50 is 4343-4857 s against the GA's 3866-3918
  (4 seeds), because Kbest first pulls toward every member; NICA catches up once the imperialist alone
  attracts. Starting Kbest at a fifth of the empire removes the lag (+0.36 %: the band mission 649 s against
  616, where the slow start is what explores).

Nothing here was tuned on the shipped missions: F1-F4, the held-out functions (Rastrigin, Ackley, Griewank,
Schwefel in 2 and 10 dimensions, optimizers/functions.py) and the random routes chose every value; the
shipped missions' figures are in the README, measured afterwards.
"""

from __future__ import annotations

import math

import numpy as np

from .base import best_of, checks, gaussian_mutation, improves, merit, tournament
from .ica import ICA

_PAPER_HALF_WIDTH = 10.0
_EPS = 1e-12


def _alpha_below_one(v):
    return None if checks["positive"](v) is None and v < 1.0 else "a number in (0, 1)"


def _variant(v):
    return None if v in VARIANTS else f"one of {', '.join(map(repr, VARIANTS))}"


def _or_default(check):
    return lambda v: None if v is None else check(v)


VARIANTS = ("repaired", "paper")
#: where a revolving colony is re-drawn (revolve): from the memory all run long, uniformly in the box until the
#: imperialist alone attracts and from the memory after, or uniformly all run long (ICA's revolution)
REVOLUTION = ("memory", "late-memory", "uniform")
#: which moves a colony takes (settle): every one, none that raises its constraint violation, only improving
#: ones (Deb's rule), or only improving ones once the imperialist alone attracts
GREEDY = ("violation", "off", "on", "late")
#: option -> value per variant where the variants differ (an option left at None takes its variant's)
_VARIANT_DEFAULTS = {
    "paper": {"zeta0": 10.0, "alpha": 0.3, "inertia": 1.0, "revolution": "uniform"},
    "repaired": {"zeta0": 4.0, "alpha": 0.0, "inertia": 0.0, "revolution": "late-memory"},
}


class NICA(ICA):
    name = "nica"
    options = {
        "population": (100, checks["positive_int"]),
        "n_imperialists": (6, checks["positive_int"]),
        "variant": ("repaired", _variant),
        "xi": (0.2, checks["non_negative"]),
        "zeta0": (None, _or_default(checks["positive"])),
        "alpha": (None, _or_default(lambda v: None if checks["non_negative"](v) is None and v < 1.0
                                     else "a number in [0, 1)")),
        "inertia": (None, _or_default(checks["non_negative"])),
        "kbest_end": (0.5, checks["fraction"]),
        "kbest_start": (1.0, checks["fraction"]),
        "kbest_min": (1, checks["positive_int"]),
        "revolution_share": (1.0, checks["fraction"]),
        "revolution_scale": (0.0, checks["non_negative"]),
        "mass": ("fitness", lambda v: None if v in ("fitness", "rank") else "'fitness' or 'rank'"),
        "greedy": ("violation", lambda v: None if v in GREEDY else f"one of {', '.join(map(repr, GREEDY))}"),
        "revolution_rate": (0.3, checks["fraction"]),
        "revolution_damping": (0.99, checks["fraction"]),
        "revolution": (None, _or_default(lambda v: None if v in REVOLUTION
                                         else f"one of {', '.join(map(repr, REVOLUTION))}")),
        "mutation": (0.2, checks["fraction"]),
        "mutation_scale": (0.1, checks["positive"]),
    }

    def __init__(self, **options):
        super().__init__(**options)
        for key, value in _VARIANT_DEFAULTS[self.params["variant"]].items():
            if self.params[key] is None:
                self.params[key] = value
        if self.params["variant"] == "paper" and self.params["revolution"] != "uniform":
            raise ValueError(f"revolution: the paper's variant keeps ICA's uniform revolution, got "
                             f"{self.params['revolution']!r}")
        if self.params["variant"] == "paper" and _alpha_below_one(self.params["alpha"]) is not None:
            raise ValueError(f"alpha: expected a number in (0, 1) for the paper's eq. (9), got "
                             f"{self.params['alpha']!r}")

    def evaluations_per_step(self) -> int:
        return max(1, self.params["population"] - self.params["n_imperialists"])

    def initialize(self) -> None:
        super().initialize()
        self.velocity = np.zeros_like(self.X)
        # The map of the box onto the paper's [-10, 10]^dim, as (dim, 1) columns: S = (x - centre) * to_paper.
        half = (self.upper - self.lower) / 2.0
        half = np.where(half > 0, half, 1.0)[:, None]
        self._centre = ((self.upper + self.lower) / 2.0)[:, None]
        self._to_paper = _PAPER_HALF_WIDTH / half
        self._from_paper = half.T / _PAPER_HALF_WIDTH
        self.memory = best_of(self.X, self.f, self.cv, self.X.shape[0])

    def remember(self, X: np.ndarray, f: np.ndarray, cv: np.ndarray) -> None:
        """Keep the best ``population`` countries ever evaluated (the memory revolution draws from; nothing to
        keep for the uniform revolution)."""
        if self.params["revolution"] == "uniform":
            return
        MX, Mf, Mcv = self.memory
        self.memory = best_of(np.concatenate([MX, X]), np.concatenate([Mf, f]), np.concatenate([Mcv, cv]), Mf.size)

    def from_memory(self) -> bool:
        r = self.params["revolution"]
        return r == "memory" or (r == "late-memory" and self.iteration - 1 >= self.kbest_generations())

    def revolve(self, colonies: np.ndarray, moved: np.ndarray) -> np.ndarray:
        """ICA's revolution, re-drawn from the memory where :meth:`from_memory`; a re-drawn colony starts at
        rest."""
        share = self.params["revolution_share"]
        if not self.from_memory() and (share >= 1.0 or self.params["variant"] == "paper"):
            chosen = super().revolve(colonies, moved)
            self.velocity[chosen] = 0.0
            return chosen
        k = int(round(self.revolution_rate * colonies.size))
        if not k:
            return colonies[:0]
        rows = self.rng.permutation(colonies.size)[:k]
        if self.from_memory():
            MX, Mf, Mcv = self.memory
            parents = MX.take(tournament(self.rng, merit(Mf, Mcv), k, 2), axis=0)
            moved[rows] = self.clip(gaussian_mutation(self.rng, parents, self.params["mutation"],
                                                      self.params["mutation_scale"] * self._width,
                                                      at_least_one=True))
        elif self.params["revolution_scale"] > 0:                  # the colony's own coordinates, mutated
            moved[rows] = self.clip(gaussian_mutation(self.rng, moved[rows], share,
                                                      self.params["revolution_scale"] * self._width,
                                                      at_least_one=True))
        else:                                                       # a share of them re-drawn uniformly
            redraw = self.rng.random((k, self.dim)) < share
            redraw[np.arange(k), self.rng.integers(0, self.dim, k)] = True     # at least one coordinate
            moved[rows] = np.where(redraw, self.random_population(k), moved[rows])
        chosen = colonies[rows]
        self.velocity[chosen] = 0.0
        return chosen

    def greedy_now(self) -> bool:
        g = self.params["greedy"]
        return g in ("on", "violation") or (g == "late" and self.iteration - 1 >= self.kbest_generations())

    def settle(self, colonies: np.ndarray, moved: np.ndarray, revolved: np.ndarray) -> None:
        """Put the colonies where they moved, except (``greedy``) moves they do not take: with ``"violation"``
        (the default) a move that raises the colony's constraint violation; with ``"on"`` (or ``"late"``, once
        the imperialist alone attracts) a move that does not improve it by Deb's rule. A re-drawn colony
        always moves."""
        if self.params["variant"] == "paper" or not self.greedy_now():
            super().settle(colonies, moved, revolved)
            self.remember(moved, self.f[colonies], self.cv[colonies])
            return
        f, cv = self.evaluate(moved)
        self.remember(moved, f, cv)
        if self.params["greedy"] == "violation":
            keep = cv <= self.cv[colonies]
        else:
            keep = improves(f, cv, self.f[colonies], self.cv[colonies])
        if keep.all():                                          # every unconstrained problem: nothing stays
            self.X[colonies], self.f[colonies], self.cv[colonies] = moved, f, cv
            return
        keep[np.searchsorted(colonies, revolved)] = True        # revolution re-draws regardless
        idx = colonies[keep]
        self.X[idx], self.f[idx], self.cv[idx] = moved[keep], f[keep], cv[keep]
        self.velocity[colonies[~keep]] = 0.0

    def zeta(self) -> float:
        """Eq. (9) with t0 = 1."""
        return self.params["zeta0"] * (1.0 / max(self.iteration, 1)) ** self.params["alpha"]

    def powers(self) -> np.ndarray:
        """C_i of eqs. (11)-(12) for every country, computed within its own empire."""
        f, empire = self.m, self.empire
        member = getattr(self, "_members", None)                             # (n_emp, n), from step()
        if member is None:
            member = self.members()
        if not math.isfinite(f.sum()):
            member = member & np.isfinite(f)         # an infinitely bad country sets no scale
        strong = np.where(member, f, np.inf).min(axis=1)                     # eq. (13), per empire
        weak = np.where(member, f, -np.inf).max(axis=1)                      # eq. (14)
        span = strong - weak
        with np.errstate(invalid="ignore", divide="ignore"):
            c = (f - weak[empire]) / span[empire]                            # eq. (11)
            usual = math.isfinite(c.sum())
        if not usual:                                # the rare cases, in this order:
            c = np.where((span == 0.0)[empire], 1.0, c)                      # all members equally fit
            c = np.where(np.isfinite(c), c, 0.0)                             # an infinitely bad member has no pull
        total = np.bincount(empire, weights=c, minlength=self.imperialist.size)
        if total.min() > 0:
            return c / total[empire]                                         # eq. (12)
        total = total[empire]
        return np.where(total > 0, c / np.where(total > 0, total, 1.0), 0.0)

    def assimilate(self, colonies: np.ndarray) -> np.ndarray:
        if self.params["variant"] == "paper":
            return self.assimilate_paper(colonies)
        return self.assimilate_repaired(colonies)

    def kbest_generations(self) -> float:
        """The generation from which only the imperialist attracts: ``kbest_end`` of the planned run, but no later
        than the revolution's time constant 1 / (1 - revolution_damping) (100 generations at Table 2's 0.99)."""
        damping = self.params["revolution_damping"]
        fade = math.inf if damping >= 1.0 else 1.0 / (1.0 - damping)
        return max(min(self.params["kbest_end"] * (self.planned_iterations - 1), fade), 1.0)

    def kbest(self, ranks: bool = False) -> np.ndarray:
        """``strong[i]``: country i is one of the Kbest strongest members of its empire (GSA's shrinking set of
        attracting agents): every member at the first generation, falling linearly to the imperialist alone at
        :meth:`kbest_generations`, and the imperialist alone after that."""
        frac = self.params["kbest_start"] * (1.0 - min(1.0, (self.iteration - 1) / self.kbest_generations()))
        empire = self.empire
        order = np.lexsort((self.m, empire))                                 # by empire, then best first
        sizes = np.bincount(empire, minlength=self.imperialist.size)
        start = np.cumsum(sizes) - sizes
        rank = np.empty(empire.size, dtype=np.intp)
        rank[order] = np.arange(order.size) - np.repeat(start, sizes)
        k = np.maximum(self.params["kbest_min"], np.ceil(frac * sizes).astype(np.intp))
        if ranks:
            return rank < k[empire], rank, sizes
        return rank < k[empire]

    def assimilate_repaired(self, colonies: np.ndarray) -> np.ndarray:
        """The repaired gravitational move (module docstring): a_i = G sum_{j in Kbest} rand_j C_j (x_j - x_i)
        with C renormalised over Kbest, per-coordinate U(0, 1) on a_i, velocity memory ``inertia``."""
        p = self.params
        if p["mass"] == "rank":
            strong, rank, sizes = self.kbest(ranks=True)
            C = np.where(strong, (sizes[self.empire] - rank).astype(float), 0.0)
        else:
            C = np.where(self.kbest(), self.powers(), 0.0)
        pull = self._members * C                                             # (n_emp, n): C_j in empire e
        total = pull.sum(axis=1, keepdims=True)
        if total.min() <= 0:                         # every Kbest member massless: the imperialist pulls
            lonely = total[:, 0] <= 0
            pull[lonely, self.imperialist[lonely]] = 1.0
            total = pull.sum(axis=1, keepdims=True)
        pull /= total
        m = colonies.size
        W = self.rng.random((m, self.X.shape[0]))
        W *= pull.take(self.empire[colonies], axis=0)
        x = self.X.take(colonies, axis=0)
        target = W @ self.X - W.sum(axis=1, keepdims=True) * x              # sum_j rand_j C_j (x_j - x_i)
        G = p["zeta0"] * (1.0 / max(self.iteration, 1)) ** p["alpha"]       # eq. (9); alpha = 0: constant
        accel = G * self.rng.random(x.shape) * target
        v = accel
        if p["inertia"]:
            v = v + p["inertia"] * self.rng.random((m, 1)) * self.velocity[colonies]    # eq. (7), damped
        new = x + v                                                          # eq. (8)
        out = (new < self._lo) | (new > self._hi)
        self.velocity[colonies] = np.where(out, 0.0, v)
        return new

    def assimilate_paper(self, colonies: np.ndarray) -> np.ndarray:
        """Gravitational move of eqs. (3)-(8) for ``colonies`` (replaces ICA's assimilation)."""
        n, dim = self.X.shape
        m = colonies.size
        diff, D, W = self._work_arrays(n, dim, m)
        S = np.ascontiguousarray((self.X.T - self._centre) * self._to_paper)   # (dim, n), paper units
        C = self.powers()
        xi = S.take(colonies, axis=1)                                      # (dim, m)
        np.subtract(S[:, None, :], xi[:, :, None], out=diff)               # (dim, m, n): x_j - x_i
        np.einsum("dmn,dmn->mn", diff, diff, out=D)
        np.sqrt(D, out=D)                                                  # eq. (4)
        D += _EPS
        # Eqs. (3), (5), (6): a_i = zeta sum_j rand_j C_j (x_j - x_i) / (D_ij + eps), j in i's empire.
        # j = i needs no mask: its x_j - x_i is exactly 0. pull[e, j] is C_j for j in empire e, else 0.
        pull = self._members * C
        self.rng.random(out=W)
        W *= pull.take(self.empire[colonies], axis=0)
        W /= D
        accel = self.zeta() * np.einsum("mn,dmn->md", W, diff)
        v = self.rng.random((m, 1)) * self.velocity[colonies] + accel      # eq. (7)
        new = xi.T + v                                                     # eq. (8)
        out = (new < -_PAPER_HALF_WIDTH) | (new > _PAPER_HALF_WIDTH)
        self.velocity[colonies] = np.where(out, 0.0, v)
        return self._centre.T + new * self._from_paper

    def _work_arrays(self, n: int, dim: int, m: int):
        """Pairwise work arrays, allocated once per run: fresh ones this size cost a page fault per 4 KiB."""
        if getattr(self, "_work_shape", None) != (n, dim):
            self._work_shape = (n, dim)
            self._work = (np.empty((dim, n, n)), np.empty((n, n)), np.empty((n, n)))
        diff, D, W = self._work
        return diff[:, :m, :], D[:m], W[:m]
