"""Exhaustive game analysis: utilities against a slow reference, equilibria, potentials.

The claims checked against ``/work/shared/NOTES.md`` ("The paper's utility") are asserted as
found; where the notes are imprecise the test states the corrected fact in its docstring.
"""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from mes_bench.actions import build_action_table
from mes_bench.game.analysis import (
    MAX_JOINT_ACTIONS,
    check_exact_potential,
    check_ordinal_potential,
    equilibrium_report,
    joint_size,
    pure_nash_equilibria,
)
from mes_bench.solving.contract import Budget
from mes_bench.game import UTILITIES, Game
from mes_bench.instance import load_instance
from mes_bench.paths import make_planner
from mes_bench.problem import Problem
from mes_bench.registry import get_solver
from tests.helpers import PAPER, make_problem

# (robots, sensors, m_max, seed): all with fewer robots than sensors
SMALL = [(2, 3, 2, 0), (2, 4, 3, 7), (3, 4, 2, 1), (3, 4, 3, 3), (3, 5, 2, 2)]
TWO_ROBOTS = [(2, 3, 2, 0), (2, 4, 2, 1), (2, 4, 3, 7), (2, 5, 3, 6)]
THREE_ROBOTS = [(3, 4, 2, 1), (3, 4, 3, 3), (3, 5, 2, 2)]


@pytest.fixture(scope="module")
def problems():
    return {args: make_problem(*args) for args in sorted(set(SMALL + TWO_ROBOTS + THREE_ROBOTS))}


@pytest.fixture(scope="module")
def paper_problems():
    """The paper's two cases (3 robots, 4 sensors, m_max 2 and 3) with the continuous planner."""
    out = {}
    for name in ("case1", "case2"):
        inst = load_instance(PAPER / f"{name}.json")
        out[name] = Problem(build_action_table(inst, make_planner("continuous", inst), use_cache=False), name)
    return out


def large_penalty(problem: Problem) -> float:
    """Twice the dearest tour: more than any energy a change of visited set can save."""
    return 2.0 * float(problem.energy_j.max())


# -- a slow reference, from the definitions in mes_bench/game.py's docstring ---------------------
class Reference:
    """Utilities computed with Python sets and loops, sharing no code with :class:`Game`."""

    def __init__(self, problem: Problem, utility: str, penalty: float):
        self.E = problem.energy_j.tolist()
        self.sets = [set(problem.table.sequence(x)) for x in range(problem.n_actions)]
        self.M, self.N = problem.n_sensors, problem.n_robots
        self.utility, self.C = utility, penalty

    def visits(self, a) -> list[int]:
        v = [0] * self.M
        for x in a:
            for s in self.sets[x]:
                v[s] += 1
        return v

    def welfare(self, a) -> float:
        energy = sum(self.E[i][x] for i, x in enumerate(a))
        return -energy - self.C * sum(1 for v in self.visits(a) if v != 1)

    def u(self, i: int, a, x: int) -> float:
        b = list(a)
        b[i] = x
        mine, cost, top = self.sets[x], self.E[i][x], max(self.E[i])
        if self.utility == "marginal":
            b_empty = list(b)
            b_empty[i] = 0
            return self.welfare(b) - self.welfare(b_empty)
        if self.utility == "paper":
            theirs = set()
            for j in range(self.N):
                if j != i:
                    theirs |= self.sets[b[j]]
            if not mine:
                return 0.0
            return top / cost if not (mine & theirs) else -cost
        acceptable = all(v == 1 for v in self.visits(b))
        if self.utility == "paper-global":  # everyone is paid the shared global reward
            if not acceptable:
                return -self.C
            return sum(max(self.E[j]) / self.E[j][b[j]] for j in range(self.N) if self.sets[b[j]])
        if acceptable:
            return top / cost if mine else 0.0
        return -cost


def random_joint(rng, problem: Problem) -> np.ndarray:
    return rng.integers(0, problem.n_actions, problem.n_robots)


def random_acceptable(rng, problem: Problem) -> np.ndarray:
    """A random acceptable joint action (exists: robots x m_max >= sensors)."""
    while True:
        owner = rng.integers(0, problem.n_robots, problem.n_sensors)
        groups = [rng.permutation(np.flatnonzero(owner == r)) for r in range(problem.n_robots)]
        if all(len(g) <= problem.table.m_max for g in groups):
            return np.array([problem.table.index_of(g) for g in groups])


def well_ordered_acceptable(problem: Problem) -> set[tuple[int, ...]]:
    """Acceptable joint actions whose tours are each robot's cheapest ordering of its set (loops)."""
    t = problem.table
    key = [frozenset(t.sequence(x)) for x in range(problem.n_actions)]
    cheapest = [{} for _ in range(problem.n_robots)]
    for r in range(problem.n_robots):
        for x in range(problem.n_actions):
            e = problem.energy_j[r, x]
            cheapest[r][key[x]] = min(cheapest[r].get(key[x], np.inf), e)
    out = set()
    for a in itertools.product(range(problem.n_actions), repeat=problem.n_robots):
        if problem.is_acceptable(np.array(a)) and all(
                problem.energy_j[r, x] == cheapest[r][key[x]] for r, x in enumerate(a)):
            out.add(a)
    return out


def utility_of(game: Game, i: int, a) -> float:
    """``U_i(a)`` (``Game.utility`` is shadowed by the dataclass field of the same name)."""
    return float(game.utilities(i, np.asarray(a))[int(a[i])])


def verify_deviation(game: Game, dev, potential=None) -> None:
    """A reported deviation is one player's move and its numbers are the game's."""
    before, after = np.array(dev.before), np.array(dev.after)
    assert [j for j in range(game.N) if before[j] != after[j]] == [dev.player]
    assert dev.utility_before == pytest.approx(utility_of(game, dev.player, before), rel=1e-12, abs=1e-9)
    assert dev.utility_after == pytest.approx(utility_of(game, dev.player, after), rel=1e-12, abs=1e-9)
    phi = game.potential if potential is None else potential
    assert dev.potential_before == pytest.approx(phi(before), rel=1e-12, abs=1e-9)
    assert dev.potential_after == pytest.approx(phi(after), rel=1e-12, abs=1e-9)


def verify_cycle(game: Game, cycle) -> None:
    """Each step strictly improves its mover (by ``Game.utilities``) and the walk closes."""
    assert len(cycle) >= 3 and cycle[-1].after == cycle[0].before
    for step, nxt in zip(cycle, cycle[1:]):
        assert step.after == nxt.before
    for step in cycle:
        verify_deviation(game, step)
        assert utility_of(game, step.player, step.after) > utility_of(game, step.player, step.before)


# -- utilities against the reference ------------------------------------------------------------
@pytest.mark.parametrize("utility", UTILITIES)
def test_utilities_match_the_reference(utility, problems):
    rng = np.random.default_rng(0)
    for args in SMALL + [(4, 5, 2, 4)]:
        problem = problems.get(args) or make_problem(*args)
        C = float(rng.uniform(0, 2)) * float(problem.energy_j.max())
        game, ref = Game(problem, utility, C), Reference(problem, utility, C)
        # random joint actions, and acceptable ones (where "paper-gated" pays its reward)
        joints = ([random_joint(rng, problem) for _ in range(8)]
                  + [random_acceptable(rng, problem) for _ in range(4)])
        for a in joints:
            for i in range(problem.n_robots):
                expected = [ref.u(i, a, x) for x in range(problem.n_actions)]
                np.testing.assert_allclose(game.utilities(i, a), expected, rtol=1e-12, atol=1e-9)


# -- enumeration against Game ---------------------------------------------------------------------
@pytest.mark.parametrize("utility", UTILITIES)
def test_enumerated_equilibria_agree_with_is_nash(utility, problems):
    rng = np.random.default_rng(1)
    for args in [(2, 4, 3, 7), (3, 4, 2, 1), (3, 5, 2, 2)]:
        problem = problems[args]
        game = Game(problem, utility, large_penalty(problem) * rng.uniform(0.1, 1.0))
        ne = pure_nash_equilibria(game)
        assert ne.ndim == 2 and ne.shape[1] == problem.n_robots
        found = {tuple(a) for a in ne.tolist()}
        assert all(game.is_nash(a) for a in ne)
        joints = ([random_joint(rng, problem) for _ in range(300)]
                  + [random_acceptable(rng, problem) for _ in range(50)])
        for a in joints:
            assert game.is_nash(a) == (tuple(a.tolist()) in found)


def test_every_joint_action_of_a_tiny_game_agrees_with_is_nash(problems):
    problem = problems[(2, 3, 2, 0)]
    for utility in UTILITIES:
        game = Game(problem, utility, large_penalty(problem))
        found = {tuple(a) for a in pure_nash_equilibria(game).tolist()}
        every = {a for a in itertools.product(range(problem.n_actions), repeat=2)
                 if game.is_nash(np.array(a))}
        assert found == every


@pytest.mark.parametrize("utility", UTILITIES)
def test_vectorised_potential_is_game_potential(utility, problems):
    problem = problems[(3, 4, 2, 1)]
    game = Game(problem, utility, 0.5 * large_penalty(problem))
    fast, slow = check_exact_potential(game), check_exact_potential(game, potential=game.potential)
    assert fast.is_exact == slow.is_exact
    assert fast.n_violating_lines == slow.n_violating_lines
    assert fast.max_violation == pytest.approx(slow.max_violation, rel=1e-9, abs=1e-6)


def test_too_large_a_game_is_refused():
    problem = make_problem(5, 8, 2, seed=0)            # 65 actions: 65^5 joint actions
    game = Game(problem, "marginal", 1.0)
    assert joint_size(game) > MAX_JOINT_ACTIONS
    for fn in (pure_nash_equilibria, check_exact_potential, check_ordinal_potential):
        with pytest.raises(ValueError, match="joint actions"):
            fn(game)


# -- the marginal utility -----------------------------------------------------------------------
@pytest.mark.slow
def test_marginal_utility_is_an_exact_potential_game_for_any_penalty(problems, paper_problems):
    # every penalty on the two small games; the paper's case 2 (68,921 joint actions, each
    # potential a Python call) at the penalty its learners use, to keep the suite's time down
    cases = [(problems[(3, 4, 2, 1)], (0.0, 0.05, 1.0, 10.0)), (problems[(2, 5, 3, 6)], (0.0, 0.05, 1.0, 10.0)),
             (paper_problems["case2"], (1.0,))]
    for problem, factors in cases:
        for C in (f * large_penalty(problem) for f in factors):
            game = Game(problem, "marginal", C)
            exact = check_exact_potential(game, potential=lambda a, g=game: g.welfare(a))
            assert exact.is_exact and exact.counterexample is None
            ordinal = check_ordinal_potential(game)
            assert ordinal.has_generalized_ordinal_potential and ordinal.cycle is None
            assert ordinal.phi_is_ordinal


def test_exact_check_finds_a_broken_potential(problems):
    problem = problems[(3, 4, 2, 1)]
    game = Game(problem, "marginal", large_penalty(problem))
    rng = np.random.default_rng(2)
    phi = np.vectorize(lambda *a: game.welfare(np.array(a)))(*np.indices((problem.n_actions,) * 3))
    phi[tuple(random_joint(rng, problem))] += 1.0         # one joint action off by 1 J
    result = check_exact_potential(game, potential=phi)
    assert not result.is_exact and result.max_violation == pytest.approx(1.0, rel=1e-6)
    dev = result.counterexample
    verify_deviation(game, dev, potential=lambda a: phi[tuple(a)])
    assert abs(dev.d_utility - dev.d_potential) == pytest.approx(1.0, rel=1e-6)


@pytest.mark.slow
def test_marginal_best_equilibrium_is_the_milp_optimum(problems, paper_problems):
    """With ``C`` above every tour cost, the equilibrium of largest welfare is the energy optimum."""
    for problem in [problems[(3, 4, 3, 3)], problems[(3, 5, 2, 2)], *paper_problems.values()]:
        report = equilibrium_report(problem, "marginal", large_penalty(problem))
        milp = get_solver("milp").solve(problem, seed=0, budget=Budget(time_limit_s=30))
        assert milp.status == "optimal"
        top = report["max_potential_ne"]
        assert top["acceptable"] and top["energy_j"] == pytest.approx(milp.energy_j, rel=1e-9)
        assert report["best_acceptable_j"] == pytest.approx(milp.energy_j, rel=1e-9)
        assert report["optimum_is_ne"]


def test_marginal_equilibria_with_a_large_penalty_are_the_well_ordered_partitions(problems, paper_problems):
    """``C`` > every tour cost: a move that changes the visited set loses ``C`` and saves less.

    So every acceptable joint action whose tours are cheapest orderings is an equilibrium,
    and (since a robot can always add an unvisited sensor or drop a doubly visited one, and
    reordering a tour saves energy) those are the only equilibria.
    """
    for problem in [problems[(2, 4, 3, 7)], problems[(3, 4, 2, 1)], paper_problems["case1"]]:
        game = Game(problem, "marginal", large_penalty(problem))
        ne = {tuple(a) for a in pure_nash_equilibria(game).tolist()}
        assert ne == well_ordered_acceptable(problem)


# -- NOTES.md: the paper's utility read literally ------------------------------------------------
def test_literal_sum_of_rewards_is_not_an_exact_potential(problems, paper_problems):
    for problem in [*paper_problems.values(), *(problems[a] for a in SMALL)]:
        game = Game(problem, "paper")
        result = check_exact_potential(game)
        assert not result.is_exact
        verify_deviation(game, result.counterexample)
        assert abs(result.counterexample.d_utility - result.counterexample.d_potential) > 1.0


def test_literal_utility_has_improvement_cycles_with_three_robots(problems, paper_problems):
    """NOTES: "for 3 or more robots improvement cycles exist": found on every 3-robot instance."""
    for problem in [*paper_problems.values(), *(problems[a] for a in THREE_ROBOTS)]:
        game = Game(problem, "paper")
        result = check_ordinal_potential(game)
        assert not result.has_generalized_ordinal_potential and result.n_on_cycles > 0
        assert not result.phi_is_ordinal and not result.phi_is_generalized_ordinal
        verify_cycle(game, result.cycle)
        verify_deviation(game, result.phi_counterexample)
        assert result.phi_counterexample.d_utility > 0 >= result.phi_counterexample.d_potential


def test_literal_utility_with_two_robots_has_the_ordinal_potential_sum_of_rewards(problems):
    """Structural: with two robots, overlap is symmetric, so a move flips both rewards' signs together.

    Hence ``phi = r_1 + r_2`` is an ordinal potential and there is no improvement cycle,
    although it is still not an exact one.
    """
    for args in TWO_ROBOTS:
        game = Game(problems[args], "paper")
        result = check_ordinal_potential(game)
        assert result.has_generalized_ordinal_potential and result.cycle is None and result.n_on_cycles == 0
        assert result.phi_is_ordinal and result.phi_counterexample is None
        assert not check_exact_potential(game).is_exact


def test_literal_utility_has_no_acceptable_equilibrium_with_fewer_robots(problems, paper_problems):
    """NOTES: with N < M no acceptable joint action is an equilibrium: found on every instance."""
    for problem in [*paper_problems.values(), *(problems[a] for a in SMALL)]:
        assert problem.n_robots < problem.n_sensors
        report = equilibrium_report(problem, "paper")
        assert report["acceptable"] > 0 and report["pure_ne"] > 0
        assert report["acceptable_ne"] == 0 and not report["optimum_is_ne"]


# -- NOTES.md: the gated reading ------------------------------------------------------------------
def test_gated_sum_of_rewards_is_an_ordinal_but_not_exact_potential(problems, paper_problems):
    for problem in [*paper_problems.values(), *(problems[a] for a in SMALL)]:
        game = Game(problem, "paper-gated")
        ordinal = check_ordinal_potential(game)
        assert ordinal.phi_is_ordinal and ordinal.has_generalized_ordinal_potential and ordinal.cycle is None
        exact = check_exact_potential(game)
        assert not exact.is_exact
        verify_deviation(game, exact.counterexample)


def test_gated_equilibria_are_the_well_ordered_partitions_and_the_idle_plan(problems, paper_problems):
    """NOTES says every acceptable partition is an equilibrium; true only with cheapest orderings.

    Leaving an acceptable joint action makes it unacceptable (``P_i / E_i > 0 >= -E_i``),
    except reordering one's own tour, which pays when it is cheaper: the acceptable
    equilibria are exactly the well-ordered ones. Off acceptability every robot prefers
    the empty action (``0 > -E``) unless it can complete the plan alone, so with
    ``m_max < M`` the only other equilibrium is everybody idle.
    """
    for problem in [paper_problems["case1"], *(problems[a] for a in [(2, 4, 3, 7), (3, 4, 2, 1)])]:
        assert problem.table.m_max < problem.n_sensors
        game = Game(problem, "paper-gated")
        ne = {tuple(a) for a in pure_nash_equilibria(game).tolist()}
        idle = (0,) * problem.n_robots
        well = well_ordered_acceptable(problem)
        assert ne == well | {idle}
        report = equilibrium_report(problem, "paper-gated")
        assert report["acceptable"] > report["acceptable_ne"] == report["well_ordered"] == len(well)
        # the badly ordered acceptable joint actions are not equilibria
        rng = np.random.default_rng(3)
        sample = {tuple(random_acceptable(rng, problem).tolist()) for _ in range(100)}
        bad = sample - well
        assert bad and not any(game.is_nash(np.array(a)) for a in bad)


def test_marginal_idle_plan_is_an_equilibrium_iff_penalty_below_cheapest_cost_per_sensor(problems):
    """From the idle plan, tour ``x`` pays ``C |x| - E_i(x)``: idle is an NE iff ``C <= min E_i(x) / |x|``."""
    for args in [(2, 4, 3, 7), (3, 4, 2, 1)]:
        problem = problems[args]
        threshold = float((problem.energy_j[:, 1:] / problem.table.sizes[1:]).min())
        idle = (0,) * problem.n_robots
        for C, expected in ((0.99 * threshold, True), (1.01 * threshold, False)):
            ne = {tuple(a) for a in pure_nash_equilibria(Game(problem, "marginal", C)).tolist()}
            assert (idle in ne) is expected
