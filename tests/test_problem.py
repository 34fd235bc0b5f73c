"""Problem: joint-action evaluation, the pruned table, the incidence matrix, the cost scale.

The tiny table below is written out by hand (two robots, three sensors, ``m_max = 2``), so
every expected value in this file is a sum or a minimum one can check on paper.
"""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from mes_bench.actions import ActionTable
from mes_bench.problem import Problem, sensor_cost_scale
from tests.helpers import make_problem

ROBOTS = ["north", "south"]
SENSORS = ["s_a", "s_b", "s_c"]
#: Every ordered sequence of at most two of the three sensors (row 0: the empty action).
SEQS = [(), (0,), (1,), (2,), (0, 1), (0, 2), (1, 0), (1, 2), (2, 0), (2, 1)]
#: Hand-chosen energies (J). north: {0,1} is cheaper as (1,0) (5 < 6), {0,2} is a tie (7 = 7),
#: {1,2} is cheaper as (1,2). south: (0,1), (1,2) and (2,0) are the cheaper orderings.
ENERGY = [
    [0.0, 2.0, 3.0, 4.0, 6.0, 7.0, 5.0, 8.0, 7.0, 8.5],
    [0.0, 4.0, 2.0, 3.0, 7.0, 8.0, 9.0, 5.0, 6.0, 6.5],
]


def tiny_table() -> ActionTable:
    seqs = np.full((len(SEQS), 2), -1, dtype=np.int32)
    for row, seq in enumerate(SEQS):
        seqs[row, : len(seq)] = seq
    return ActionTable(robot_ids=list(ROBOTS), sensor_ids=list(SENSORS), m_max=2, seqs=seqs,
                       energy_j=np.array(ENERGY))


@pytest.fixture
def tiny() -> Problem:
    return Problem(tiny_table(), "tiny")


def test_sizes(tiny):
    assert (tiny.n_robots, tiny.n_sensors, tiny.n_actions) == (2, 3, 10)
    np.testing.assert_array_equal(tiny.energy_j, np.array(ENERGY))


@pytest.mark.parametrize("actions, visits, acceptable, energy", [
    ([6, 3], [1, 1, 1], True, 5.0 + 3.0),      # north (s_b, s_a), south (s_c)
    ([3, 4], [1, 1, 1], True, 4.0 + 7.0),      # north (s_c), south (s_a, s_b)
    ([4, 7], [1, 2, 1], False, 6.0 + 5.0),     # s_b twice
    ([1, 0], [1, 0, 0], False, 2.0 + 0.0),     # s_b and s_c unvisited
    ([0, 0], [0, 0, 0], False, 0.0),
    ([9, 8], [1, 1, 2], False, 8.5 + 6.0),   # s_c twice
])
def test_visits_acceptability_and_team_energy(tiny, actions, visits, acceptable, energy):
    np.testing.assert_array_equal(tiny.visits(np.array(actions)), visits)
    assert tiny.is_acceptable(np.array(actions)) is acceptable
    assert tiny.team_energy(np.array(actions)) == pytest.approx(energy, abs=1e-12)


def test_acceptability_agrees_with_brute_force_over_every_joint_action(tiny):
    for a in itertools.product(range(len(SEQS)), repeat=2):
        visited = [s for x in a for s in SEQS[x]]
        expected = sorted(visited) == [0, 1, 2]
        assert tiny.is_acceptable(np.array(a)) is expected, a
        assert tiny.team_energy(np.array(a)) == pytest.approx(ENERGY[0][a[0]] + ENERGY[1][a[1]], abs=1e-12)


def test_routes_are_ids_in_visiting_order(tiny):
    assert tiny.routes(np.array([6, 3])) == {"north": ["s_b", "s_a"], "south": ["s_c"]}
    assert tiny.routes(np.array([0, 9])) == {"north": [], "south": ["s_c", "s_b"]}


def test_check_actions_accepts_a_valid_joint_action_as_int64(tiny):
    out = tiny.check_actions(np.array([9, 0], dtype=np.int32))
    assert out.dtype == np.int64
    np.testing.assert_array_equal(out, [9, 0])
    np.testing.assert_array_equal(tiny.check_actions([1, 2]), [1, 2])


@pytest.mark.parametrize("actions, needle", [
    ([1, 2, 3], "one entry per robot"),
    ([[1, 2]], "one entry per robot"),
    ([1.0, 2.0], "integers"),
    ([True, False], "integers"),
    ([-1, 0], r"\[0, 10\)"),
    ([0, 10], r"\[0, 10\)"),
])
def test_check_actions_rejects_bad_joint_actions(tiny, actions, needle):
    with pytest.raises(ValueError, match=needle):
        tiny.check_actions(np.array(actions))


def test_incidence_matrix_by_hand(tiny):
    expected = np.zeros((len(SEQS), 3))
    for row, seq in enumerate(SEQS):
        expected[row, list(seq)] = 1.0
    B = tiny.incidence
    assert B.shape == (10, 3)
    np.testing.assert_array_equal(B.toarray(), expected)


def test_pruned_tiny_table_by_hand(tiny):
    pruned = tiny.pruned
    sets = [frozenset(int(s) for s in row if s >= 0) for row in pruned.set_seqs]
    assert sets[0] == frozenset()
    assert len(set(sets)) == len(sets) == pruned.n_sets == 7  # {}, three singletons, three pairs
    assert set(sets) == {frozenset(c) for k in range(3) for c in itertools.combinations(range(3), k)}
    for row in pruned.set_seqs:  # sorted, padding last
        k = int((row >= 0).sum())
        assert list(row[:k]) == sorted(row[:k]) and all(row[k:] == -1)
    # cheapest energy of each set, read off ENERGY by hand
    cheapest = {
        0: {(): 0.0, (0,): 2.0, (1,): 3.0, (2,): 4.0, (0, 1): 5.0, (0, 2): 7.0, (1, 2): 8.0},
        1: {(): 0.0, (0,): 4.0, (1,): 2.0, (2,): 3.0, (0, 1): 7.0, (0, 2): 6.0, (1, 2): 5.0},
    }
    for r in range(2):
        for k, s in enumerate(sets):
            row = int(pruned.best_action[r, k])
            assert frozenset(SEQS[row]) == s
            assert pruned.energy_j[r, k] == ENERGY[r][row] == cheapest[r][tuple(sorted(s))]
    # the ones with a strict winner
    k01, k12 = sets.index(frozenset({0, 1})), sets.index(frozenset({1, 2}))
    assert pruned.best_action[0, k01] == 6 and pruned.best_action[1, k01] == 4
    assert pruned.best_action[0, k12] == 7 and pruned.best_action[1, k12] == 7


def test_set_id_names_each_actions_set(tiny):
    sets = tiny.pruned.set_seqs
    for a, seq in enumerate(SEQS):
        assert set(int(s) for s in sets[tiny.set_id[a]] if s >= 0) == set(seq)


def test_pruned_table_of_a_generated_instance_against_brute_force():
    problem = make_problem(3, 5, 3, seed=2)
    t, pruned = problem.table, problem.pruned
    best: dict[tuple[int, frozenset], float] = {}
    for r in range(problem.n_robots):
        for a in range(problem.n_actions):
            key = (r, frozenset(t.sequence(a)))
            best[key] = min(best.get(key, np.inf), float(t.energy_j[r, a]))
    sets = [frozenset(int(s) for s in row if s >= 0) for row in pruned.set_seqs]
    assert set(sets) == {k for (_, k) in best} and len(sets) == 1 + 5 + 10 + 10
    for r in range(problem.n_robots):
        for k, s in enumerate(sets):
            row = int(pruned.best_action[r, k])
            assert frozenset(t.sequence(row)) == s
            assert pruned.energy_j[r, k] == t.energy_j[r, row] == best[(r, s)]


def test_sensor_cost_scale_by_hand(tiny):
    # single-sensor tours: north (2, 3, 4), south (4, 2, 3); nearest robot per sensor (2, 2, 3)
    assert sensor_cost_scale(tiny) == 3.0


def test_sensor_cost_scale_of_a_generated_instance_against_a_loop():
    problem = make_problem(3, 5, 2, seed=4)
    t = problem.table
    per_sensor = [min(float(t.energy_j[r, t.index_of([s])]) for r in range(problem.n_robots))
                  for s in range(problem.n_sensors)]
    assert sensor_cost_scale(problem) == max(per_sensor)


def test_sensor_cost_scale_from_the_oracle_equals_the_table_and_plans_few_tours():
    """Without a table the scale comes from the oracle, bound-pruned: the same number, fewer tours planned."""
    from mes_bench.actions import build_action_table
    from mes_bench.generate import generate_instance
    from mes_bench.paths import make_planner
    from mes_bench.routes import RouteOracle

    for seed in range(4):
        inst = generate_instance(8, 14, 2, seed=seed)
        planner = make_planner("continuous", inst)
        table = build_action_table(inst, planner, use_cache=False)
        oracle = RouteOracle(inst, make_planner("continuous", inst))
        got = sensor_cost_scale(Problem(None, inst.name, oracle=oracle))
        assert got == sensor_cost_scale(Problem(table, inst.name))
        # every robot's single tours would be 2 segments each for N x M tours (segments shared at home)
        assert oracle.stats()["segments_planned"] < inst.n_robots * inst.n_sensors


def test_a_problem_on_another_oracle_keeps_the_table_and_its_computed_views():
    from mes_bench.paths import make_planner
    from mes_bench.routes import RouteOracle

    from tests.helpers import make_instance

    problem = make_problem(3, 6, 2, seed=5)
    inst = make_instance(3, 6, 2, 5)
    bare = problem.with_oracle(RouteOracle(inst, make_planner("turn-line", inst)))
    assert "pruned" not in bare.__dict__  # nothing computed yet: nothing shared
    problem.table_views()
    other = problem.with_oracle(RouteOracle(inst, make_planner("turn-line", inst)))
    assert other.oracle is not problem.oracle and other.table is problem.table
    for name in Problem.TABLE_VIEWS:
        assert other.__dict__[name] is problem.__dict__[name]
    # the shared views are what a fresh problem computes from the same table
    np.testing.assert_array_equal(bare.pruned.energy_j, other.pruned.energy_j)
    assert (bare.incidence != other.incidence).nnz == 0
