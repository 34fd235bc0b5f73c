"""The utility readings against a from-scratch computation of their formulas on a hand-made game.

The game: three robots, three sensors, ``m_max = 2``, energies typed in by hand. The
reference below uses Python sets and loops and the formulas as the module docstring of
:mod:`mes_bench.game.utilities` states them (``r_i = P_i / E_i``, the marginal utility as a
difference of welfares); it shares no code with :class:`~mes_bench.game.Game`.
"""

from __future__ import annotations

import functools
import itertools

import numpy as np
import pytest

from mes_bench.actions import ActionTable
from mes_bench.game import RULES, UTILITIES, Game, utility_rule
from mes_bench.problem import Problem

SEQS = [(), (0,), (1,), (2,), (0, 1), (0, 2), (1, 0), (1, 2), (2, 0), (2, 1)]
ENERGY = [
    [0.0, 2.0, 3.0, 4.0, 6.0, 7.0, 5.0, 8.0, 7.0, 8.5],
    [0.0, 4.0, 2.0, 3.0, 7.0, 8.0, 9.0, 5.0, 6.0, 6.5],
    [0.0, 3.0, 3.5, 2.5, 6.5, 5.5, 7.5, 6.0, 5.0, 9.0],
]
PENALTY = 10.0
JOINT = list(itertools.product(range(len(SEQS)), repeat=3))


def table_of(seqs, energy, robots=None, sensors=None) -> ActionTable:
    m_max = max(1, max(len(s) for s in seqs))
    n_sensors = 1 + max(s for seq in seqs for s in seq)
    arr = np.full((len(seqs), m_max), -1, dtype=np.int32)
    for row, seq in enumerate(seqs):
        arr[row, : len(seq)] = seq
    energy = np.asarray(energy, dtype=float)
    return ActionTable(robot_ids=robots or [f"r{i}" for i in range(len(energy))],
                       sensor_ids=sensors or [f"s{j}" for j in range(n_sensors)],
                       m_max=m_max, seqs=arr, energy_j=energy)


def tiny_problem() -> Problem:
    return Problem(table_of(SEQS, ENERGY), "tiny-game")


class Reference:
    """The readings computed from their definitions with sets and loops."""

    def __init__(self, seqs, energy, penalty):
        self.sets = [frozenset(s) for s in seqs]
        self.E = [list(map(float, row)) for row in energy]
        self.N, self.C = len(self.E), float(penalty)
        self.M = 1 + max(s for st in self.sets for s in st)
        self.P = [max(row) for row in self.E]

    def r(self, i, x) -> float:
        return self.P[i] / self.E[i][x] if self.E[i][x] > 0 else 0.0

    def counts(self, b) -> list[int]:
        return [sum(s in self.sets[x] for x in b) for s in range(self.M)]

    def acceptable(self, b) -> bool:
        return all(c == 1 for c in self.counts(b))

    def energy(self, b) -> float:
        return sum(self.E[j][x] for j, x in enumerate(b))

    def welfare(self, b) -> float:
        return -self.energy(b) - self.C * sum(1 for c in self.counts(b) if c != 1)

    def global_reward(self, b) -> float:
        return sum(self.r(j, x) for j, x in enumerate(b)) if self.acceptable(b) else -self.C

    def u(self, utility, i, a, x) -> float:
        b = list(a)
        b[i] = x
        others = set().union(*(self.sets[y] for j, y in enumerate(a) if j != i))
        if utility == "paper":
            return self.r(i, x) if not (self.sets[x] & others) else -self.E[i][x]
        if utility == "paper-gated":
            return self.r(i, x) if self.acceptable(b) else -self.E[i][x]
        if utility == "paper-global":
            return self.global_reward(b)
        if utility == "marginal":
            empty = list(b)
            empty[i] = 0
            return self.welfare(b) - self.welfare(empty)
        raise AssertionError(utility)

    def marginal_terms(self, i, a, x) -> float:
        """``-E_i(x) + C sum_{s in x} g(s)``: +C if nobody else visits s, -C if one does, 0 if more."""
        c_other = [sum(s in self.sets[y] for j, y in enumerate(a) if j != i) for s in range(self.M)]
        g = {0: 1.0, 1: -1.0}
        return -self.E[i][x] + self.C * sum(g.get(c_other[s], 0.0) for s in self.sets[x])

    def vector(self, utility, i, a) -> np.ndarray:
        return np.array([self.u(utility, i, a, x) for x in range(len(self.sets))])


@functools.lru_cache(maxsize=None)
def reference_utilities(utility: str, penalty: float = PENALTY) -> np.ndarray:
    """``(len(JOINT), 3, n)``: every player's utility of every action, at every joint action of the tiny game."""
    ref = Reference(SEQS, ENERGY, penalty)
    out = np.array([[ref.vector(utility, i, a) for i in range(3)] for a in JOINT])
    out.flags.writeable = False
    return out


def game_utilities(game: Game) -> np.ndarray:
    """The same array from :meth:`Game.utilities`."""
    return np.array([[game.utilities(i, np.array(a)) for i in range(3)] for a in JOINT])


@pytest.fixture(scope="module")
def ref() -> Reference:
    return Reference(SEQS, ENERGY, PENALTY)


def test_the_readings_are_the_four_documented_ones():
    assert set(UTILITIES) == set(RULES) == {"paper", "paper-gated", "paper-global", "marginal"}
    for name in UTILITIES:
        assert utility_rule(name).name == name


def test_an_unknown_reading_is_an_error_listing_the_known_ones():
    with pytest.raises(ValueError) as err:
        utility_rule("papr")
    assert "'papr'" in str(err.value)
    for name in ("paper", "paper-gated", "paper-global", "marginal"):
        assert name in str(err.value)
    with pytest.raises(ValueError, match="unknown utility"):
        Game(tiny_problem(), utility="wonderful-life")


def test_the_reference_ratio_and_marginal_terms_by_hand(ref):
    """Pin the reference itself on a few values worked out on paper."""
    # robot 0: P = 8.5; action (0) costs 2 J -> r = 4.25; the empty action -> 0
    assert ref.r(0, 1) == 4.25 and ref.r(0, 0) == 0.0
    # a = (r0: (0), r1: (1, 2), r2: ()): for r1, g = (-1, +1, +1); U_1((1, 2)) = -5 + 10 (1 + 1)
    assert ref.u("marginal", 1, (1, 7, 0), 7) == -5.0 + 20.0
    # for r2 every sensor is visited once by the others: U_2((2)) = -2.5 - 10
    assert ref.u("marginal", 2, (1, 7, 0), 3) == -12.5
    # two others on s0 (r0 (0), r1 (0, 1)): g(s0) = 0, g(s1) = -1 for r2's (0, 1)
    assert ref.marginal_terms(2, (1, 4, 0), 4) == -6.5 + 10.0 * (0.0 - 1.0)
    assert ref.u("marginal", 2, (1, 4, 0), 4) == ref.marginal_terms(2, (1, 4, 0), 4)
    # paper: r0's (0) overlaps r1's (0, 1) -> -E; r0's (2) overlaps nobody -> r = 8.5 / 4
    assert ref.u("paper", 0, (0, 4, 0), 1) == -2.0 and ref.u("paper", 0, (0, 4, 0), 3) == 8.5 / 4.0
    # paper-global: acceptable (r0 (0), r1 (1, 2), r2 ()) -> 8.5/2 + 9/5 + 0
    assert ref.global_reward((1, 7, 0)) == pytest.approx(4.25 + 1.8)


def test_marginal_reference_two_ways(ref):
    """The welfare difference equals the +C / -C / 0 per-sensor form for every deviation."""
    for a in JOINT[::7]:
        for i in range(3):
            for x in range(len(SEQS)):
                assert ref.u("marginal", i, a, x) == pytest.approx(ref.marginal_terms(i, a, x), abs=1e-12)


def player_utility(game, i: int, a: np.ndarray) -> float:
    """``U_i(a)``: player ``i``'s utility of the joint action ``a`` (its own action's entry)."""
    return float(game.utilities(i, a)[int(a[i])])


@pytest.mark.parametrize("utility", ["paper", "paper-gated", "paper-global", "marginal"])
def test_game_utilities_equal_the_formulas_for_every_joint_action(utility):
    game = Game(tiny_problem(), utility=utility, penalty=PENALTY)
    expected = reference_utilities(utility)
    np.testing.assert_allclose(game_utilities(game), expected, rtol=0, atol=1e-12, err_msg=utility)
    own = expected[np.arange(len(JOINT))[:, None], np.arange(3)[None, :], np.array(JOINT)]  # U_i(a)
    for k in range(0, len(JOINT), 37):
        for i in range(3):
            assert player_utility(game, i, np.array(JOINT[k])) == pytest.approx(own[k, i], abs=1e-12)


@pytest.mark.parametrize("utility", ["paper-global", "marginal"])
def test_a_penalty_given_per_call_replaces_the_games(utility):
    game = Game(tiny_problem(), utility=utility, penalty=PENALTY)
    some = JOINT[::7]
    low, usual = Reference(SEQS, ENERGY, 3.0), Reference(SEQS, ENERGY, PENALTY)
    expected = np.array([[low.vector(utility, i, a) for i in range(3)] for a in some])
    got = np.array([[game.utilities(i, np.array(a), penalty=3.0) for i in range(3)] for a in some])
    np.testing.assert_allclose(got, expected, rtol=0, atol=1e-12)
    assert not np.allclose(expected, [[usual.vector(utility, i, a) for i in range(3)] for a in some])  # C matters


def test_identical_interests_for_the_global_reward(ref):
    game = Game(tiny_problem(), utility="paper-global", penalty=PENALTY)
    assert utility_rule("paper-global").shared and not utility_rule("marginal").shared
    for a in JOINT[::5]:
        paid = {player_utility(game, i, np.array(a)) for i in range(3)}
        assert len(paid) == 1 and paid.pop() == pytest.approx(ref.global_reward(a), abs=1e-12)


@pytest.mark.parametrize("n_sensors", [64, 65])
def test_paper_reading_on_both_overlap_paths(n_sensors):
    """``overlaps`` uses a bitmask up to 64 sensors and a gather beyond: both equal the formula."""
    rng = np.random.default_rng(n_sensors)
    seqs = [()] + [(s,) for s in range(n_sensors)] + [(n_sensors - 1, 0), (0, n_sensors - 2)]
    energy = np.zeros((3, len(seqs)))
    energy[:, 1:] = rng.uniform(1.0, 10.0, size=(3, len(seqs) - 1))
    problem = Problem(table_of(seqs, energy), f"wide{n_sensors}")
    game = Game(problem, utility="paper")
    assert (game._bits is not None) == (n_sensors <= 64)
    ref = Reference(seqs, energy, 0.0)
    joint = [tuple(int(x) for x in rng.integers(len(seqs), size=3)) for _ in range(40)]
    joint += [(len(seqs) - 2, len(seqs) - 1, n_sensors)]  # overlaps on sensors 0 and M-1 (the top bit)
    for a in joint:
        for i in range(3):
            np.testing.assert_allclose(game.utilities(i, np.array(a)), ref.vector("paper", i, a), rtol=0,
                                       atol=1e-12)
