"""Tour energies and cheapest orderings against the action table and against each other."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from mes_bench.actions import build_action_table
from mes_bench.paths import make_planner
from mes_bench.problem import Problem
from mes_bench.routes import RouteOracle
from tests.helpers import make_instance
from tests.routes.brute import line_instance


@pytest.mark.parametrize("seed, planner_name", [(0, "turn-line"), (1, "turn-line"), (2, "continuous")])
def test_tour_energies_equal_the_table(seed, planner_name):
    inst = make_instance(3, 5, 3, seed)
    planner = make_planner(planner_name, inst)
    table = build_action_table(inst, planner, use_cache=False)
    oracle = RouteOracle(inst, planner)
    rng = np.random.default_rng(seed)
    rows = rng.permutation(table.n_actions)
    for r in range(3):  # planned in a different batch order than the table: equal within round-off
        np.testing.assert_allclose(oracle.tour_energies(r, table.seqs[rows]), table.energy_j[r, rows], rtol=1e-12)
    robots = rng.integers(3, size=table.n_actions)
    np.testing.assert_allclose(oracle.tour_energies(robots, table.seqs), table.energy_j[robots, np.arange(table.n_actions)],
                               rtol=1e-12)
    for a in rows[:20]:
        assert oracle.tour_energy(1, table.sequence(a)) == pytest.approx(table.energy_j[1, a], rel=1e-12)
    assert oracle.tour_energy(0, []) == 0.0


@pytest.mark.parametrize("bad, match", [
    (np.array([[0, 0, 1]]), "at most once"), (np.array([[0, -1, 1]]), "padded"), (np.array([[9, -1, -1]]), "sensor indices"),
    (np.array([0, 1]), "2-D"), (np.array([[0.5, 1.0]]), "integer")])
def test_bad_tours_are_refused(bad, match):
    inst = make_instance(2, 5, 3, 0)
    with pytest.raises(ValueError, match=match):
        RouteOracle(inst, make_planner("turn-line", inst)).tour_energies(0, bad)


@pytest.mark.parametrize("make", [lambda: make_instance(3, 6, 4, 3), lambda: line_instance(2, 6, 4),
                                  lambda: make_instance(2, 5, 3, 9)])
def test_cheapest_order_equals_the_tables_best_ordering(make):
    inst = make()
    planner = make_planner("turn-line", inst)
    problem = Problem(build_action_table(inst, planner, use_cache=False))
    pruned = problem.pruned
    oracle = RouteOracle(inst, planner)
    for r in range(inst.n_robots):
        for method in ("enumerate", "dp", "auto"):
            energy, orders = oracle.cheapest_orders(r, pruned.set_seqs, method=method)
            np.testing.assert_allclose(energy, pruned.energy_j[r], rtol=1e-12)
            for s in range(pruned.n_sets):
                seq = tuple(int(x) for x in orders[s] if x >= 0)
                assert sorted(seq) == sorted(int(x) for x in pruned.set_seqs[s] if x >= 0)
                table_energies = [problem.energy_j[r, problem.table.index_of(p)] for p in itertools.permutations(seq)]
                assert energy[s] == pytest.approx(min(table_energies), rel=1e-12)
                assert seq == tuple(problem.table.sequence(pruned.best_action[r, s])) or np.sum(
                    np.isclose(table_energies, energy[s], rtol=1e-12)) > 1
    e, order = oracle.cheapest_order(0, pruned.set_seqs[-1][::-1])
    assert e == pytest.approx(pruned.energy_j[0, -1], rel=1e-12) and len(order) == inst.m_max


@pytest.mark.parametrize("k", [6, 7, 8])
def test_dp_equals_enumeration_beyond_the_table(k):
    inst = make_instance(2, 10, 8, 5)
    oracle = RouteOracle(inst, make_planner("turn-line", inst))
    rng = np.random.default_rng(k)
    sets = np.stack([rng.choice(10, size=k, replace=False) for _ in range(4)])
    e_dp, o_dp = oracle.cheapest_orders(1, sets, method="dp")
    e_en, o_en = oracle.cheapest_orders(1, sets, method="enumerate")
    np.testing.assert_allclose(e_dp, e_en, rtol=1e-12)
    np.testing.assert_array_equal(o_dp, o_en)
    np.testing.assert_allclose(oracle.tour_energies(1, o_dp), e_dp, rtol=0)


def test_cheapest_orders_mixed_sizes_and_bad_sets():
    inst = make_instance(2, 6, 3, 1)
    oracle = RouteOracle(inst, make_planner("turn-line", inst))
    sets = np.array([[2, -1, -1], [-1, -1, -1], [5, 0, -1], [3, 1, 4]])
    energy, orders = oracle.cheapest_orders(np.array([0, 1, 0, 1]), sets)
    assert energy[1] == 0.0 and (orders[1] == -1).all()
    for i, row in enumerate(sets):
        members = [int(x) for x in row if x >= 0]
        best = min((oracle.tour_energy([0, 1, 0, 1][i], p), p) for p in itertools.permutations(members))
        assert energy[i] == pytest.approx(best[0], rel=1e-12)
        assert tuple(int(x) for x in orders[i] if x >= 0) == best[1]
    assert oracle.cheapest_order(0, []) == (0.0, ())
    with pytest.raises(ValueError, match="twice"):
        oracle.cheapest_orders(0, np.array([[1, 1, -1]]))
    with pytest.raises(ValueError, match="unknown method"):
        oracle.cheapest_orders(0, sets, method="fast")
