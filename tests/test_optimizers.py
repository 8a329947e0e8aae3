"""The four optimizers behind one interface, and the benchmark functions F1-F4."""

from __future__ import annotations

import numpy as np
import pytest

from nica_mission.errors import OptimizerError
from nica_mission.optimizers import ALGORITHMS, minimize
from nica_mission.optimizers.functions import FUNCTIONS, bessel_j0

NAMES = sorted(ALGORITHMS)


class Bowl:
    """A shifted convex quadratic on [-5, 5]^3, minimum 0 at CENTRE."""

    CENTRE = np.array([1.25, -2.0, 0.5])
    lower = np.full(3, -5.0)
    upper = np.full(3, 5.0)

    def __init__(self):
        self.calls = 0
        self.points = 0

    def evaluate(self, X):
        self.calls += 1
        self.points += X.shape[0]
        return np.sum((X - self.CENTRE) ** 2 * np.array([1.0, 3.0, 0.5]), axis=1)


class Wide:
    """A 20-dimensional sphere on [-5, 5]^20."""

    lower, upper = np.full(20, -5.0), np.full(20, 5.0)

    def evaluate(self, X):
        return np.sum(X ** 2, axis=1)


PAPER_NICA_IMPRECISE = pytest.mark.xfail(strict=True, reason=(
    "known, measured: the paper's NICA with its default revolution gathers colonies at the empire's weighted "
    "median and re-drawn colonies never return in time; it ends about 1e-2 above the bowl's bottom (nica.py)"))


@pytest.mark.parametrize("name, options", [(n, {}) for n in NAMES] + [
    pytest.param("nica", {"variant": "paper"}, marks=PAPER_NICA_IMPRECISE, id="nica-paper")])
def test_each_optimizer_finds_the_bottom_of_a_convex_bowl(name, options):
    res = minimize(Bowl(), name, rng=1, max_iterations=100, population=40, **options)
    assert res.success and res.nit == 100
    assert res.fun < 1e-3, (name, res.fun)
    assert np.linalg.norm(res.x - Bowl.CENTRE) < 0.05


def test_the_papers_newtonian_move_alone_converges_on_a_convex_bowl():
    """The paper's eqs. (3)-(8) without ICA's revolution: the gravitational move contracts onto the bottom."""
    for seed in range(3):
        res = minimize(Bowl(), "nica", rng=seed, max_iterations=100, population=40, revolution_rate=0.0,
                       variant="paper")
        assert res.fun < 1e-3, (seed, res.fun)
    res = minimize(Bowl(), "nica", rng=0, max_iterations=100, population=40, revolution_rate=0.0, alpha=0.9,
                   variant="paper")
    assert res.fun < 1e-5


def test_nica_kbest_shrinks_to_the_imperialist():
    """GSA's Kbest: every member of an empire attracts at the start, only its imperialist from kbest_end on."""
    opt = ALGORITHMS["nica"](population=30, kbest_end=0.5)
    seen = {}

    def watch(iteration, best):
        strong = opt.kbest()
        seen[iteration] = (int(strong.sum()), bool(strong[opt.imperialist].all()))

    # kbest() is computed for the generation about to run: iteration + 1
    minimize(Bowl(), opt, rng=0, max_iterations=20, callback=watch)
    counts = [seen[i][0] for i in sorted(seen)]
    assert all(imp for _, imp in seen.values())
    assert counts[0] > counts[-1] and all(a >= b for a, b in zip(counts, counts[1:]))
    assert counts[-1] == opt.imperialist.size                           # one attractor per empire


def test_nica_greedy_colonies_never_get_worse_unless_revolution_redraws_them():
    """greedy = 'on': a colony moves only where its move improves on it (revolution re-draws regardless)."""
    opt = ALGORITHMS["nica"](population=30, greedy="on", revolution_rate=0.0)
    seen = []

    def watch(iteration, best):
        seen.append((opt.colony_indices().copy(), opt.m.copy(), opt.empire.copy()))

    minimize(Bowl(), opt, rng=2, max_iterations=15, callback=watch)
    for (cols, before, _), (cols_after, after, _) in zip(seen, seen[1:]):
        both = np.intersect1d(cols, cols_after)                   # colonies in both generations
        assert np.all(after[both] <= before[both])


class Ring:
    """A bowl whose feasible set is a thin ring (|x| within 0.05 of 3): most moves of a feasible colony leave it."""

    lower, upper = np.full(3, -5.0), np.full(3, 5.0)

    def evaluate(self, X):
        r = np.linalg.norm(X, axis=1)
        return (X[:, 0] - 3.0) ** 2, np.maximum(np.abs(r - 3.0) - 0.05, 0.0)


def _colony_violations(greedy):
    opt = ALGORITHMS["nica"](population=30, greedy=greedy, revolution_rate=0.0)
    seen = []

    def watch(iteration, best):
        seen.append((opt.colony_indices().copy(), opt.cv.copy()))

    minimize(Ring(), opt, rng=3, max_iterations=30, callback=watch)
    rises = 0
    for (cols, before), (cols_after, after) in zip(seen, seen[1:]):
        both = np.intersect1d(cols, cols_after)
        rises += int(np.count_nonzero(after[both] > before[both]))
    return rises


def test_nica_default_move_never_raises_a_colonys_constraint_violation():
    """greedy = 'violation' (the default): a move that raises a colony's violation is not taken, so a feasible
    colony stays feasible (revolution, off here, re-draws regardless); with every move taken they rise often."""
    assert ALGORITHMS["nica"]().params["greedy"] == "violation"
    assert _colony_violations("violation") == 0
    assert _colony_violations("off") > 10


def test_nica_partial_revolution_redraws_only_some_coordinates():
    """revolution_share < 1: a revolving colony keeps most coordinates; with revolution_scale it moves by a
    Gaussian step of that share of the box instead of a uniform re-draw."""
    for scale, largest in ((0.0, 10.0), (0.01, 0.5)):
        opt = ALGORITHMS["nica"](population=40, revolution_share=0.1, revolution_scale=scale, revolution="uniform")
        minimize(Wide(), opt, rng=0, max_iterations=1)
        colonies = opt.colony_indices()
        moved = opt.X[colonies].copy()
        chosen = opt.revolve(colonies, moved)
        rows = np.searchsorted(colonies, chosen)
        changed = moved[rows] != opt.X[chosen]
        assert chosen.size == round(opt.revolution_rate * colonies.size) > 0
        assert changed.any(axis=1).all() and changed.sum(axis=1).max() < 20
        assert np.abs(moved[rows] - opt.X[chosen]).max() <= largest


class Recorded(Ring):
    """The ring problem, recording every point it evaluates."""

    def __init__(self):
        self.X, self.f, self.cv = [], [], []

    def evaluate(self, X):
        f, cv = super().evaluate(X)
        self.X.append(X.copy()), self.f.append(f), self.cv.append(cv)
        return f, cv


def test_nica_memory_holds_the_best_countries_ever_evaluated():
    """The memory revolution draws from: the best ``population`` of every point evaluated, by Deb's rule."""
    problem, opt = Recorded(), ALGORITHMS["nica"](population=30)
    minimize(problem, opt, rng=4, max_iterations=25)
    f, cv = np.concatenate(problem.f), np.concatenate(problem.cv)
    best = np.lexsort((f, cv))[:30]
    MX, Mf, Mcv = opt.memory
    assert np.array_equal(np.sort(Mf), np.sort(f[best])) and np.array_equal(np.sort(Mcv), np.sort(cv[best]))
    assert Mcv[0] == 0.0 and np.isin(MX[:, 0], np.concatenate(problem.X)[best, 0]).all()


def test_nica_revolution_redraws_from_the_memory_once_the_imperialist_alone_attracts():
    """revolution = 'late-memory' (the default): uniform re-draws while Kbest shrinks, then each revolving colony
    is a member of the memory with a Gaussian mutation of some (at least one) of its coordinates."""
    opt = ALGORITHMS["nica"](population=40)
    assert opt.params["revolution"] == "late-memory"
    phases = []
    minimize(Wide(), opt, rng=0, max_iterations=30, callback=lambda i, b: phases.append(opt.from_memory()))
    assert phases.index(True) == np.ceil(opt.kbest_generations()) and all(phases[phases.index(True):])
    colonies = opt.colony_indices()
    moved = opt.X[colonies].copy()
    rows = np.searchsorted(colonies, opt.revolve(colonies, moved))
    assert rows.size == round(opt.revolution_rate * colonies.size) > 0
    same = moved[rows][:, None, :] == opt.memory[0][None, :, :]       # (re-drawn, memory member, coordinate)
    kept = same.sum(axis=2).max(axis=1)                                 # coordinates shared with its parent
    assert (kept < 20).all() and (kept >= 10).all()
    with pytest.raises(OptimizerError, match="revolution"):
        minimize(Bowl(), "nica", rng=0, variant="paper", revolution="memory")


def test_nica_kbest_start_and_rank_masses():
    """kbest_start / kbest_min: the share of an empire attracting at the first generation and the attractors
    left at the end; mass = 'rank': masses by rank."""
    opt = ALGORITHMS["nica"](population=30, kbest_start=0.25)
    minimize(Bowl(), opt, rng=0, max_iterations=1)
    opt.iteration = 1                                   # kbest() of the first generation
    sizes = np.bincount(opt.empire)
    assert opt.kbest().sum() == np.maximum(1, np.ceil(0.25 * sizes)).sum()
    opt.params["kbest_min"], opt.iteration = 2, 10 ** 6                # long after Kbest's end: 2 per empire
    assert opt.kbest().sum() == np.minimum(2, sizes).sum()
    res = minimize(Bowl(), "nica", rng=1, max_iterations=100, population=40, mass="rank")
    assert res.fun < 1e-3


def test_nica_paper_variant_keeps_table2():
    nica = ALGORITHMS["nica"](variant="paper").params
    assert (nica["zeta0"], nica["alpha"], nica["inertia"]) == (10.0, 0.3, 1.0)
    with pytest.raises(OptimizerError, match="variant"):
        minimize(Bowl(), "nica", rng=0, variant="faithful")


@pytest.mark.parametrize("name", NAMES)
def test_a_seed_reproduces_a_run_exactly(name):
    a = minimize(FUNCTIONS["F4"], name, rng=123, max_iterations=30, population=30)
    b = minimize(FUNCTIONS["F4"], name, rng=123, max_iterations=30, population=30)
    c = minimize(FUNCTIONS["F4"], name, rng=124, max_iterations=30, population=30)
    assert a.fun == b.fun and np.array_equal(a.x, b.x) and a.nfev == b.nfev
    for key in ("history_best", "history_mean", "history_nfev", "population", "population_fun"):
        assert np.array_equal(a[key], b[key]), key
    assert not np.array_equal(a.population, c.population)


@pytest.mark.parametrize("name", NAMES)
@pytest.mark.parametrize("budget", [30, 31, 977, 1000])
def test_the_evaluation_budget_is_used_exactly(name, budget):
    bowl = Bowl()
    res = minimize(bowl, name, rng=0, max_iterations=None, max_evaluations=budget, population=30)
    assert res.nfev == budget == bowl.points
    assert res.message == "evaluation budget used"
    assert res.history_nfev[-1] == budget and np.all(np.diff(res.history_nfev) > 0)


@pytest.mark.parametrize("name", NAMES)
def test_the_iteration_limit_comes_first_when_the_budget_is_large(name):
    bowl = Bowl()
    res = minimize(bowl, name, rng=0, max_iterations=5, max_evaluations=10_000, population=20)
    assert res.nit == 5 and res.nfev == bowl.points <= 20 * 6
    # Never more than one population per generation, and one evaluation call per generation at most.
    assert np.all(np.diff(res.history_nfev) <= 20)
    assert bowl.calls <= 6


@pytest.mark.parametrize("name", NAMES)
def test_the_population_size_is_constant(name):
    opt = ALGORITHMS[name](population=25)
    sizes = []

    def watch(iteration, best):
        X, f = opt.population_arrays()
        sizes.append((X.shape, f.shape))

    minimize(FUNCTIONS["F2"], opt, rng=5, max_iterations=60, callback=watch)
    assert len(sizes) == 60 and set(sizes) == {((25, 2), (25,))}


def test_best_so_far_is_monotone_and_matches_the_best_point():
    for name in NAMES:
        res = minimize(FUNCTIONS["F1"], name, rng=2, max_iterations=40, population=30)
        assert np.all(np.diff(res.history_best) <= 0)
        assert res.history_best[-1] == res.fun
        assert FUNCTIONS["F1"](res.x[None, :])[0] == res.fun and res.maxcv == 0


def test_unknown_algorithms_and_options_are_refused():
    with pytest.raises(OptimizerError):
        minimize(Bowl(), "de", rng=0)
    with pytest.raises(OptimizerError, match="unknown option"):
        minimize(Bowl(), "pso", rng=0, inertia=0.5)
    with pytest.raises(OptimizerError, match="w_min"):
        minimize(Bowl(), "pso", rng=0, w_min=0.5, w_max=0.2)
    with pytest.raises(OptimizerError, match="elite"):
        minimize(Bowl(), "ga", rng=0, population=10, elite=10)
    with pytest.raises(OptimizerError, match="crossover"):
        minimize(Bowl(), "ga", rng=0, crossover=1.5)
    with pytest.raises(OptimizerError, match="alpha"):
        minimize(Bowl(), "nica", rng=0, alpha=1.0)


def test_table2_defaults():
    pso = ALGORITHMS["pso"]().params
    assert {k: pso[k] for k in ("population", "w_max", "w_min", "c1", "c2")} == {
        "population": 100, "w_max": 0.2, "w_min": 0.1, "c1": 1.0, "c2": 1.0}
    ga = ALGORITHMS["ga"]().params
    assert (ga["population"], ga["crossover"], ga["mutation"]) == (100, 0.7, 0.2)
    nica = ALGORITHMS["nica"]().params
    assert (nica["population"], nica["n_imperialists"], nica["xi"], nica["variant"]) == (100, 6, 0.2, "repaired")
    ica = ALGORITHMS["ica"]().params
    assert (ica["population"], ica["n_imperialists"], ica["beta"], ica["xi"], ica["revolution_damping"]) == \
        (100, 6, 2.0, 0.2, 0.99)


def test_pso_inertia_falls_linearly_from_w_max_to_w_min():
    opt = ALGORITHMS["pso"](population=10)
    seen = []
    minimize(Bowl(), opt, rng=0, max_iterations=11, callback=lambda i, b: seen.append(opt.inertia()))
    assert seen[0] == pytest.approx(0.2) and seen[-1] == pytest.approx(0.1)
    assert np.allclose(np.diff(seen), -0.01)


def test_nica_survives_a_flat_function_and_coincident_points():
    class Flat:
        lower, upper = np.zeros(2), np.ones(2)

        def evaluate(self, X):
            return np.zeros(X.shape[0])

    res = minimize(Flat(), "nica", rng=0, max_iterations=20, population=20)
    assert res.fun == 0.0 and np.all(np.isfinite(res.population))

    class Corner:  # pulls everything into one corner, where clipped points coincide
        lower, upper = np.zeros(2), np.ones(2)

        def evaluate(self, X):
            return -X.sum(axis=1)

    res = minimize(Corner(), "nica", rng=0, max_iterations=50, population=20)
    assert np.all(np.isfinite(res.population)) and res.fun == pytest.approx(-2.0, abs=1e-2)


def test_nan_costs_count_as_infinitely_bad():
    class Holes(Bowl):
        def evaluate(self, X):
            f = super().evaluate(X)
            return np.where(X[:, 0] > 3.0, np.nan, f)

    for name in NAMES:
        res = minimize(Holes(), name, rng=0, max_iterations=20, population=20)
        assert np.isfinite(res.fun) and res.x[0] <= 3.0


class Walled(Bowl):
    """The bowl with the constraint x_0 >= 3 (its free minimum at x_0 = 1.25 is infeasible): cv = max(0, 3 - x_0).
    Infeasible points are cheaper, so only a ranking that puts feasibility first ends at the wall."""

    def evaluate(self, X):
        return super().evaluate(X), np.maximum(0.0, 3.0 - X[:, 0])


@pytest.mark.parametrize("name", NAMES)
def test_cost_and_violation_stay_apart_and_feasible_points_rank_first(name):
    res = minimize(Walled(), name, rng=0, max_iterations=100, population=40)
    assert res.maxcv == 0 and res.success and res.x[0] >= 3.0
    assert res.fun == pytest.approx(1.75 ** 2, abs=0.05)            # at the wall: (3 - 1.25)^2, other axes at 0
    assert np.all(res.population_cv >= 0) and res.population_cv.shape == res.population_fun.shape
    cv = res.history_maxcv
    assert np.all(np.diff(cv) <= 0) and cv[-1] == 0                  # the best's violation never grows
    # Once feasible, the best cost only falls; before, it may rise (a feasible point beats a cheaper infeasible one)
    feasible = cv == 0
    assert np.all(np.diff(res.history_best[feasible]) <= 0)


def test_evaluator_ranks_by_violation_then_cost():
    from nica_mission.optimizers import Evaluator

    class Pairs:
        lower, upper = np.zeros(1), np.ones(1)

        def __init__(self, f, cv):
            self.out = (np.array(f, float), np.array(cv, float))

        def evaluate(self, X):
            return self.out

    ev = Evaluator(Pairs([1.0, 5.0, 0.5, 7.0], [2.0, 0.0, 1.0, 0.0]), None)
    ev(np.arange(4.0)[:, None])
    assert (ev.best_fun, ev.best_cv, ev.best_x[0]) == (5.0, 0.0, 1.0)
    ev = Evaluator(Pairs([1.0, 0.2, np.nan], [2.0, 1.0, 0.0]), None)
    f, cv = ev(np.arange(3.0)[:, None])
    assert (ev.best_fun, ev.best_cv) == (0.2, 1.0) and f[2] == cv[2] == np.inf      # a NaN is infinitely bad
    with pytest.raises(OptimizerError, match="negative"):
        Evaluator(Pairs([1.0], [-1.0]), None)(np.zeros((1, 1)))


def test_merit_keeps_the_order_of_violation_then_cost():
    from nica_mission.optimizers.base import merit, ranking

    rng = np.random.default_rng(3)
    f = rng.normal(size=200)
    cv = np.where(rng.random(200) < 0.5, 0.0, rng.random(200))
    m = merit(f, cv)
    order = ranking(f, cv)
    assert np.all(np.diff(m[order]) >= 0)
    assert np.all(cv[order][:int((cv == 0).sum())] == 0)
    assert merit(f, np.zeros(200)) is f


# ----- F1-F4 -----------------------------------------------------------------------------------------------
@pytest.mark.parametrize("name", sorted(FUNCTIONS))
def test_benchmark_functions_reach_their_true_minimum_at_argmin(name):
    f = FUNCTIONS[name]
    assert f(np.array([f.argmin]))[0] == pytest.approx(f.true_minimum, abs=2e-6)
    g = np.linspace(-10, 10, 801)
    X = np.stack(np.meshgrid(g, g), axis=-1).reshape(-1, 2)
    assert f(X).min() >= f.true_minimum - 1e-6
    assert set(f.paper) == {"ICA", "NICA", "PSO", "GA"} and all(len(v) == 3 for v in f.paper.values())
    assert f.lower.shape == f.upper.shape == (2,)


def test_benchmark_functions_are_vectorised_and_check_their_input():
    X = np.random.default_rng(0).uniform(-10, 10, (50, 2))
    for f in FUNCTIONS.values():
        assert np.allclose(f(X), [f(x[None, :])[0] for x in X])
    with pytest.raises(ValueError):
        FUNCTIONS["F1"](np.zeros(2))


def test_f4_and_f3_closed_forms():
    F3, F4 = FUNCTIONS["F3"], FUNCTIONS["F4"]
    x = np.array([[0.3, -1.7]])
    assert F4(x)[0] == pytest.approx(0.3 * np.sin(1.2) + 1.1 * -1.7 * np.sin(-3.4))
    assert F3(x)[0] == pytest.approx(sum(abs(v) - 10 * np.cos(np.sqrt(abs(10 * v))) for v in x[0]))
    # F3's trap: the second-best basin lies at about -16.13.
    assert F3(np.array([[0.0, 3.97]]))[0] < -16.0


def test_bessel_j0_against_known_values():
    known = {0.0: 1.0, 1.0: 0.7651976866, 2.404825557695773: 0.0, 5.0: -0.1775967713, 10.0: -0.2459357645,
             50.0: 0.05581232767}
    for x, v in known.items():
        assert bessel_j0(np.array([x]))[0] == pytest.approx(v, abs=1e-7)
    # F2 at its true minimum uses it: the table's minimum must come out of the function itself
    f2 = FUNCTIONS["F2"]
    assert f2(np.array([f2.argmin]))[0] == pytest.approx(f2.true_minimum, abs=1e-6)
