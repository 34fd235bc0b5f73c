"""The paper's fictitious-play prior and JSFP's averaging start, against hand computations on case 1."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from mes_bench.actions import build_action_table
from mes_bench.game import Game
from mes_bench.instance import load_instance
from mes_bench.paths import make_planner
from mes_bench.problem import Problem, sensor_cost_scale
from mes_bench.registry import get_solver
from mes_bench.solving.contract import Budget
from tests.helpers import PAPER


@pytest.fixture(scope="module")
def case1():
    inst = load_instance(PAPER / "case1.json")
    return Problem(build_action_table(inst, make_planner("continuous", inst), use_cache=False), inst.name)


def _welfare(problem: Problem, joint, C: float) -> float:
    """W = -energy - C (#unvisited + #visited more than once), from the table's sequences."""
    visits = np.zeros(problem.n_sensors, int)
    for a in joint:
        for s in problem.table.sequence(int(a)):
            visits[s] += 1
    energy = sum(problem.energy_j[r, int(a)] for r, a in enumerate(joint))
    return -energy - C * (np.sum(visits == 0) + np.sum(visits > 1))


def _paper_reward(problem: Problem, i: int, joint) -> float:
    """The paper's Eq. (reward) for robot i: P_i / c_i without overlap, else -c_i (0 for idle)."""
    own = set(problem.table.sequence(int(joint[i])))
    others = {s for j, a in enumerate(joint) if j != i for s in problem.table.sequence(int(a))}
    c = problem.energy_j[i, int(joint[i])]
    if not own:
        return 0.0
    return problem.energy_j[i].max() / c if not (own & others) else -c


def _expected_against(problem: Problem, i: int, beliefs: np.ndarray, utility) -> np.ndarray:
    """E[U_i(x, a_-i)] for every x, with a_-i drawn from independent beliefs, by enumeration."""
    n, N = problem.n_actions, problem.n_robots
    others = [j for j in range(N) if j != i]
    out = np.zeros(n)
    for combo in itertools.product(range(n), repeat=len(others)):
        w = np.prod([beliefs[j, a] for j, a in zip(others, combo)])
        if w == 0:
            continue
        joint = np.zeros(N, dtype=int)
        joint[others] = combo
        for x in range(n):
            joint[i] = x
            out[x] += w * utility(joint)
    return out


def _marginal(problem: Problem, i: int, C: float):
    def u(joint):
        empty = joint.copy()
        empty[i] = 0
        return _welfare(problem, joint, C) - _welfare(problem, empty, C)
    return u


def test_uniform_prior_first_move_is_the_best_reply_to_uniform_opponents(case1):
    # the learning rule's first move itself: no finishing rounds after the single iteration
    solver = get_solver("fictitious-play", penalty_schedule="fixed", finish="none")
    C = solver.options["penalty"] * sensor_cost_scale(case1)
    uniform = np.full((case1.n_robots, case1.n_actions), 1.0 / case1.n_actions)
    expected = [int(np.argmax(_expected_against(case1, i, uniform, _marginal(case1, i, C))))
                for i in range(case1.n_robots)]
    for seed in (0, 1, 2):  # the random start does not enter (no ties here)
        sol = solver.solve(case1, seed=seed, budget=Budget(max_iter=1))
        assert sol.actions.tolist() == expected
    # the first round's reading starts from a random joint action: its first move depends on it
    firsts = {tuple(get_solver("fictitious-play", penalty_schedule="fixed", prior="random-play", finish="none").solve(
        case1, seed=s, budget=Budget(max_iter=1)).actions.tolist()) for s in range(6)}
    assert len(firsts) > 1


def test_uniform_prior_first_move_under_the_paper_reward(case1):
    # exact expectations (no sampling) need the whole joint support: 17^2 = 289 profiles
    solver = get_solver("fictitious-play", utility="paper", exact_limit=1000)
    uniform = np.full((case1.n_robots, case1.n_actions), 1.0 / case1.n_actions)
    for i in range(case1.n_robots):
        hand = _expected_against(case1, i, uniform, lambda joint, i=i: _paper_reward(case1, i, joint))
        best = set(np.flatnonzero(hand >= hand.max() - 1e-9 * abs(hand.max())))
        sol = solver.solve(case1, seed=0, budget=Budget(max_iter=1))
        assert int(sol.actions[i]) in best


@pytest.mark.slow
def test_geometric_fp_recursion_from_the_uniform_prior(case1):
    gamma = 0.3
    solver = get_solver("geometric-fp-0.3", penalty_schedule="fixed")
    C = solver.options["penalty"] * sensor_cost_scale(case1)
    game = Game(case1, "marginal", penalty=C)
    rng = np.random.default_rng(0)
    a = solver.initial(game, rng)
    state = solver.start(game, a, rng, max_iter=3)
    hand = np.full((case1.n_robots, case1.n_actions), 1.0 / case1.n_actions)
    for t in (1, 2, 3):
        replies = [int(np.argmax(_expected_against(case1, i, hand, _marginal(case1, i, C))))
                   for i in range(case1.n_robots)]
        a = solver.step(game, a, state, t, rng)
        assert a.tolist() == replies, f"step {t}"
        played = np.zeros_like(hand)
        played[np.arange(case1.n_robots), replies] = 1.0
        hand = (1 - gamma) * hand + gamma * played
        np.testing.assert_allclose(state["sigma"], hand, rtol=0, atol=1e-15)
    # after three steps the prior still carries (1 - gamma)^3 of the weight
    assert state["sigma"].min() == pytest.approx((1 - gamma) ** 3 / case1.n_actions)


@pytest.mark.parametrize("t0", [0, 1])
def test_jsfp_averaging_start(case1, t0):
    solver = get_solver("jsfp-inertia", utility="paper", t0=t0)
    game = Game(case1, "paper")
    rng = np.random.default_rng(5)
    a = solver.initial(game, rng)
    state = solver.start(game, a, rng, max_iter=4)
    seen = []
    for t in (1, 2, 3, 4):
        seen.append([[_paper_reward(case1, i, np.r_[a[:i], [x], a[i + 1:]]) for x in range(case1.n_actions)]
                     for i in range(case1.n_robots)])
        a = solver.step(game, a, state, t, rng)
        U = np.array(seen)  # (t, N, n): the utility of every action against each observed play
        hand = U.mean(axis=0) if t0 == 0 else U.sum(axis=0) / (t + 1)  # r from 0, weights 1/(t0 + t)
        np.testing.assert_allclose(state["memory"], hand, rtol=1e-12, atol=1e-12)


def test_jsfp_options_are_checked_and_recorded(case1):
    with pytest.raises(ValueError, match="t0"):
        get_solver("jsfp-inertia", t0=2)
    with pytest.raises(ValueError, match="tau"):
        get_solver("jsfp-inertia", tau=0)
    with pytest.raises(ValueError, match="prior"):
        get_solver("fictitious-play", prior="dirichlet")
    sol = get_solver("jsfp-inertia").solve(case1, seed=0, budget=Budget())
    p = sol.info["softmax_max_p_median"]
    assert sol.info["softmax_draws"] == 0 or 0 < p <= 1
