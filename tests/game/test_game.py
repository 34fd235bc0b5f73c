"""The game: counts, team quantities, potentials and the Nash check on a hand-made game.

The game and the from-scratch reference are those of :mod:`tests.game.test_utilities`.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from mes_bench.game import Game
from tests.game.test_utilities import ENERGY, JOINT, PENALTY, SEQS, Reference, reference_utilities, tiny_problem
from tests.helpers import make_problem


@pytest.fixture(scope="module")
def ref() -> Reference:
    return Reference(SEQS, ENERGY, PENALTY)


@pytest.fixture(scope="module")
def problem():
    return tiny_problem()


def test_counts_energy_and_acceptability_equal_the_problems_and_the_reference(problem, ref):
    game = Game(problem, penalty=PENALTY)
    arrays = [np.array(a) for a in JOINT]
    counts = np.array([game.counts(a) for a in arrays])
    np.testing.assert_array_equal(counts, [problem.visits(a) for a in arrays])
    np.testing.assert_array_equal(counts, [ref.counts(a) for a in JOINT])
    energy = [game.energy(a) for a in arrays]
    np.testing.assert_array_equal(energy, [problem.team_energy(a) for a in arrays])
    np.testing.assert_allclose(energy, [ref.energy(a) for a in JOINT], rtol=0, atol=1e-12)
    acceptable = [game.acceptable(a) for a in arrays]
    assert acceptable == [problem.is_acceptable(a) for a in arrays] == [ref.acceptable(a) for a in JOINT]
    assert 0 < sum(acceptable) < len(JOINT)


def test_counts_on_a_generated_problem_equal_problem_visits():
    problem = make_problem(3, 5, 2, seed=3)
    game = Game(problem)
    rng = np.random.default_rng(0)
    for _ in range(50):
        a = rng.integers(problem.n_actions, size=problem.n_robots)
        np.testing.assert_array_equal(game.counts(a), problem.visits(a))


def test_others_removes_one_players_visits(problem, ref):
    game = Game(problem)
    for a in JOINT[::13]:
        for i in range(3):
            expected = [sum(s in ref.sets[y] for j, y in enumerate(a) if j != i) for s in range(3)]
            np.testing.assert_array_equal(game.others(i, np.array(a)), expected)
            counts = game.counts(np.array(a))
            before = counts.copy()
            np.testing.assert_array_equal(game.others(i, np.array(a), counts), expected)
            np.testing.assert_array_equal(counts, before)  # the caller's counts are not modified


def test_welfare_and_global_reward(problem, ref):
    game = Game(problem, penalty=PENALTY)
    np.testing.assert_allclose([game.welfare(np.array(a)) for a in JOINT], [ref.welfare(a) for a in JOINT],
                               rtol=0, atol=1e-12)
    np.testing.assert_allclose([game.global_reward(np.array(a)) for a in JOINT],
                               [ref.global_reward(a) for a in JOINT], rtol=0, atol=1e-12)
    # by hand: r0 (0), r1 (0, 1), r2 () -> energy 2 + 7, s0 twice and s2 unvisited -> 2 C
    assert game.welfare(np.array([1, 4, 0])) == -9.0 - 2 * PENALTY
    assert game.welfare(np.array([1, 4, 0]), penalty=1.0) == -9.0 - 2.0
    assert game.global_reward(np.array([1, 4, 0])) == -PENALTY


@pytest.mark.parametrize("utility", ["paper", "paper-gated", "paper-global", "marginal"])
def test_potential(problem, ref, utility):
    """marginal: the welfare; paper-global: the global reward; otherwise the sum of utilities."""
    game = Game(problem, utility=utility, penalty=PENALTY)
    if utility == "marginal":
        expected = [ref.welfare(a) for a in JOINT]
    elif utility == "paper-global":
        expected = [ref.global_reward(a) for a in JOINT]
    else:
        u = reference_utilities(utility)
        expected = [sum(u[k, i, a[i]] for i in range(3)) for k, a in enumerate(JOINT)]
    np.testing.assert_allclose([game.potential(np.array(a)) for a in JOINT], expected, rtol=0, atol=1e-12)


def test_marginal_is_an_exact_potential_game(problem):
    """Every unilateral change of utility equals the change of the welfare (spot checks)."""
    game = Game(problem, utility="marginal", penalty=PENALTY)
    for a in JOINT[::17]:
        for i in range(3):
            u = game.utilities(i, np.array(a))
            for x in range(len(SEQS)):
                b = np.array(a)
                b[i] = x
                assert u[x] - u[a[i]] == pytest.approx(game.welfare(b) - game.welfare(np.array(a)), abs=1e-9)


def test_is_nash_on_hand_checked_joint_actions(problem):
    game = Game(problem, utility="marginal", penalty=PENALTY)
    # r0 (0), r1 (1, 2), r2 (): r0's best is (0) (-2 + 10), r1's (1, 2) (-5 + 20 beats (2, 1)'s
    # -6.5 + 20), r2's the empty action (every sensor is taken: anything else costs energy and C)
    assert game.is_nash(np.array([1, 7, 0]))
    # r1 on the dearer ordering (2, 1) gains 1.5 J by reversing it
    assert not game.is_nash(np.array([1, 9, 0]))
    # r2 visiting s2 a second time loses 2.5 + 10 against staying home
    assert not game.is_nash(np.array([1, 7, 3]))
    # nobody visits s1, s2: r1 gains by taking them
    assert not game.is_nash(np.array([1, 0, 0]))


@pytest.mark.parametrize("utility", ["paper", "paper-gated", "paper-global", "marginal"])
def test_is_nash_equals_a_brute_force_check(problem, utility):
    game = Game(problem, utility=utility, penalty=PENALTY)
    utilities = reference_utilities(utility)
    n_eq = 0
    for k, a in enumerate(JOINT):
        expected = True
        for i in range(3):
            u = utilities[k, i]
            if u.max() > u[a[i]] + 1e-9 * max(1.0, abs(u[a[i]])):
                expected = False
                break
        n_eq += expected
        assert game.is_nash(np.array(a)) is expected, (utility, a)
    assert 0 < n_eq < len(JOINT)  # the check is not vacuous


@pytest.mark.parametrize("penalty", [-1.0, math.nan, math.inf])
def test_penalty_must_be_finite_and_non_negative(problem, penalty):
    with pytest.raises(ValueError, match="penalty"):
        Game(problem, penalty=penalty)


def test_acceptable_with_completes_the_others_partition(problem, ref):
    game = Game(problem)
    for a in JOINT[::7]:
        for i in range(3):
            c_other = game.others(i, np.array(a))
            expected = [ref.acceptable(tuple(x if j == i else y for j, y in enumerate(a))) for x in range(len(SEQS))]
            np.testing.assert_array_equal(game.acceptable_with(c_other), expected)
