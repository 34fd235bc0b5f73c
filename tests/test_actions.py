"""Action tables: counts, sequences, masks, energies, caching and CSV."""

from __future__ import annotations

import math

import numpy as np
import pandas as pd
import pytest

from mes_bench.actions import build_action_table, count_actions, enumerate_sequences, sequence_masks
from mes_bench.errors import TooLargeError
from mes_bench.paths import make_planner
from mes_bench.problem import Problem
from mes_bench.tours import tour_segments
from tests.helpers import CountingPlanner, make_instance


@pytest.mark.parametrize("M, k, expected", [(4, 2, 17), (4, 3, 41), (20, 3, 7241), (1, 1, 2), (5, 5, 326)])
def test_action_counts(M, k, expected):
    assert count_actions(M, k) == expected == len(enumerate_sequences(M, k))


@pytest.mark.parametrize("M, k", [(4, 2), (6, 3), (7, 1)])
def test_sequences_are_all_distinct_orderings(M, k):
    seqs = enumerate_sequences(M, k)
    assert (seqs[0] == -1).all()
    as_tuples = {tuple(int(s) for s in row if s >= 0) for row in seqs}
    assert len(as_tuples) == len(seqs) == 1 + sum(math.perm(M, j) for j in range(1, k + 1))
    for t in as_tuples:
        assert len(set(t)) == len(t) <= k and all(0 <= s < M for s in t)


def test_masks_match_sequences_beyond_64_sensors():
    M = 70
    seqs = enumerate_sequences(M, 1)
    masks = sequence_masks(seqs, M)
    assert masks.shape == (len(seqs), 2)
    for row, mask in zip(seqs, masks):
        bits = {w * 64 + b for w in range(2) for b in range(64) if int(mask[w]) >> b & 1}
        assert bits == {int(s) for s in row if s >= 0}


def test_paper_case_table(paper_case1, paper_case2):
    for inst, n in ((paper_case1, 17), (paper_case2, 41)):
        table = build_action_table(inst, make_planner("turn-line", inst), use_cache=False)
        assert table.energy_j.shape == (3, n)
        assert np.all(table.energy_j[:, 0] == 0) and np.all(table.energy_j[:, 1:] > 0)


@pytest.mark.parametrize("seed", range(3))
def test_energies_equal_independently_planned_tours(seed):
    inst = make_instance(3, 5, 3, seed)
    planner = make_planner("turn-line", inst)
    table = build_action_table(inst, planner, use_cache=False)
    rng = np.random.default_rng(seed)
    poses, sxy = inst.robot_poses(), inst.sensor_xy()
    for _ in range(25):
        r, a = int(rng.integers(3)), int(rng.integers(table.n_actions))
        expected = sum(planner.plan(s, g).energy_j for s, g in tour_segments(poses[r], sxy, table.sequence(a)))
        assert table.energy_j[r, a] == pytest.approx(expected, rel=1e-12, abs=1e-12)


def test_each_distinct_segment_is_planned_once():
    inst = make_instance(4, 6, 3, 1)
    counting = CountingPlanner(make_planner("turn-line", inst))
    table = build_action_table(inst, counting, use_cache=False)
    M, N = 6, 4
    shared = M * (M - 1) * (M - 2)               # (s, t, u) never involve home
    per_robot = M * M + M * (M - 1) + M          # (H, s, c) + (s, t, H) + (s, H, -)
    assert counting.calls == 1
    assert counting.rows == table.n_segments == shared + N * per_robot


def test_cache_round_trip_and_invalidation(tmp_path):
    inst = make_instance(3, 5, 2, 7)
    planner = make_planner("turn-line", inst)
    first = build_action_table(inst, planner, cache_dir=tmp_path)
    second = build_action_table(inst, planner, cache_dir=tmp_path)
    assert not first.cached and second.cached and second.build_s == 0.0
    np.testing.assert_array_equal(first.energy_j, second.energy_j)
    np.testing.assert_array_equal(first.seqs, second.seqs)
    # a different energy constant must not hit the same cache entry
    other = inst.model_copy(update={"energy": inst.energy.model_copy(update={"c4": inst.energy.c4 * 2})})
    third = build_action_table(other, make_planner("turn-line", other), cache_dir=tmp_path)
    assert not third.cached and np.all(third.energy_j[:, 1:] > first.energy_j[:, 1:])
    # a corrupt cache file is recomputed, not trusted
    for f in (tmp_path / "tables").glob("*.npz"):
        f.write_bytes(b"garbage")
    again = build_action_table(inst, planner, cache_dir=tmp_path)
    assert not again.cached
    np.testing.assert_array_equal(again.energy_j, first.energy_j)


def test_csv_columns_and_rows(tmp_path, paper_case1):
    table = build_action_table(paper_case1, make_planner("turn-line", paper_case1), use_cache=False)
    out = tmp_path / "t.csv"
    table.write_csv(out)
    df = pd.read_csv(out, keep_default_na=False)
    assert list(df.columns) == ["robot", "action", "n_sensors", "energy_j"]
    assert len(df) == 3 * 17
    assert set(df["robot"]) == {"A1", "A2", "A3"}
    empty = df[df["n_sensors"] == 0]
    assert len(empty) == 3 and (empty["action"] == "").all() and (empty["energy_j"] == 0).all()
    assert "T1-T2" in set(df["action"]) and "T2-T1" in set(df["action"])
    row = df[(df["robot"] == "A2") & (df["action"] == "T3-T1")].iloc[0]
    a = table.index_of([2, 0])
    assert row["energy_j"] == pytest.approx(table.energy_j[1, a], rel=1e-15)


def test_table_size_limit():
    inst = make_instance(4, 12, 3, 0)
    with pytest.raises(TooLargeError, match="partition"):
        build_action_table(inst, make_planner("turn-line", inst), use_cache=False, max_entries=1000)


def test_pruned_table_keeps_the_cheapest_ordering():
    inst = make_instance(3, 5, 3, 4)
    problem = Problem(build_action_table(inst, make_planner("turn-line", inst), use_cache=False))
    pr = problem.pruned
    assert pr.n_sets == sum(math.comb(5, k) for k in range(4))
    E = problem.energy_j
    for s, members in enumerate(pr.set_seqs):
        key = sorted(int(x) for x in members if x >= 0)
        rows = [a for a in range(problem.n_actions) if sorted(problem.table.sequence(a)) == key]
        for r in range(3):
            assert pr.energy_j[r, s] == E[r, rows].min()
            assert sorted(problem.table.sequence(pr.best_action[r, s])) == key


def test_segment_table_sums_to_the_action_energies(tmp_path):
    from mes_bench.tours import sequence_triples

    inst = make_instance(3, 5, 3, 2)
    planner = make_planner("turn-line", inst)
    for table in (build_action_table(inst, planner, cache_dir=tmp_path),
                  build_action_table(inst, planner, cache_dir=tmp_path)):  # built, then cached
        index = {tuple(t): k for k, t in enumerate(table.segment_triples.tolist())}
        triples, valid = sequence_triples(table.seqs, table.n_sensors)
        for a in range(table.n_actions):
            ids = [index[tuple(t)] for t in triples[a][valid[a]].tolist()]
            for r in range(table.n_robots):
                assert table.segment_energy_j[r, ids].sum() == pytest.approx(table.energy_j[r, a], rel=1e-12, abs=1e-12)
    assert table.cached
