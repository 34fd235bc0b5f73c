"""The segment memo, planning in batches, seeding from tables, and the action table as a client."""

from __future__ import annotations

import numpy as np
import pytest

from mes_bench.actions import build_action_table, enumerate_sequences
from mes_bench.instance import load_instance
from mes_bench.paths import make_planner
from mes_bench.routes import RouteOracle
from mes_bench.routes.segments import SegmentMemo, possible_segments
from mes_bench.tours import sequence_triples, triple_poses
from tests.helpers import PAPER, CountingPlanner, make_instance


def reference_energies(instance, planner, seqs):
    """The action-table energies as computed before the oracle (the old code path, kept as reference)."""
    M = instance.n_sensors
    homes, sensor_xy = instance.robot_poses(), instance.sensor_xy()
    triples, valid = sequence_triples(seqs, M)
    codes = triples[valid]
    base = M + 2
    flat = (codes[:, 0] * base + codes[:, 1]) * base + codes[:, 2]
    uniq_codes, inv = np.unique(flat, return_inverse=True)
    uniq = np.stack([uniq_codes // (base * base), (uniq_codes // base) % base, uniq_codes % base], axis=1)
    starts, goals = zip(*(triple_poses(uniq, home, sensor_xy) for home in homes))
    rows = np.hstack([np.vstack(starts), np.vstack(goals)])
    uniq_rows, row_inv = np.unique(rows, axis=0, return_inverse=True)
    seg_energy = planner.batch(uniq_rows[:, :3], uniq_rows[:, 3:])[0]
    per_robot = seg_energy[row_inv.reshape(-1)].reshape(len(homes), len(uniq))
    seg_index = np.zeros(valid.shape, dtype=np.int64)
    seg_index[valid] = inv.reshape(-1)
    return np.stack([np.where(valid, per_robot[r][seg_index], 0.0).sum(axis=1) for r in range(len(homes))])


@pytest.mark.parametrize("source, planner_name", [
    ("case1", "continuous"), ("case2", "continuous"), ("case1", "turn-line"), ("case2", "turn-line"),
    ("random", "continuous"), ("random", "turn-line")])
def test_action_table_from_the_oracle_equals_the_previous_computation(source, planner_name):
    inst = make_instance(3, 6, 3, 12) if source == "random" else load_instance(PAPER / f"{source}.json")
    planner = make_planner(planner_name, inst)
    table = build_action_table(inst, planner, use_cache=False)
    expected = reference_energies(inst, planner, enumerate_sequences(inst.n_sensors, inst.m_max))
    np.testing.assert_allclose(table.energy_j, expected, rtol=1e-12, atol=0)


def test_memo_keys_round_trip_and_reject_non_segments():
    N, M = 3, 5
    memo = SegmentMemo(N, M)
    H, NONE = M, M + 1
    triples = [(0, 1, 2), (H, 3, 4), (H, 2, H), (4, 1, H), (3, H, NONE)]
    for robot in range(N):
        kind, idx = memo.keys(robot, *np.array(triples).T)
        r, a, b, c = memo.decode(kind, idx)
        assert [tuple(t) for t in np.column_stack([a, b, c]).tolist()] == triples
        assert r.tolist() == [0] + [robot] * 4  # interior triples are shared
    for bad in [(0, 0, 1), (0, 1, 0), (H, 1, 1), (1, H, 2), (H, H, NONE), (NONE, 1, 2), (0, 1, NONE), (-1, 0, 1)]:
        with pytest.raises(ValueError, match="segment"):
            memo.keys(0, *bad)
    with pytest.raises(ValueError, match="robot indices"):
        memo.keys(N, 0, 1, 2)


def test_hash_memo_gives_the_same_energies_as_the_dense_one():
    inst = make_instance(2, 6, 3, 3)
    planner = make_planner("turn-line", inst)
    seqs = enumerate_sequences(6, 3)
    dense = RouteOracle(inst, planner)
    sparse = RouteOracle(inst, planner, dense_limit=0)
    assert not any(t.dense for t in sparse.memo.tables) and all(t.dense for t in dense.memo.tables)
    for r in range(2):
        np.testing.assert_array_equal(dense.tour_energies(r, seqs), sparse.tour_energies(r, seqs))
    assert dense.stats()["segments_stored"] == sparse.stats()["segments_stored"]


def test_one_batch_per_request_identical_poses_once_and_memoised():
    inst = make_instance(3, 6, 3, 1)
    counting = CountingPlanner(make_planner("turn-line", inst))
    oracle = RouteOracle(inst, counting)
    H = 6
    robot = np.array([0, 1, 2, 0, 1])
    a = np.array([0, 0, 0, H, H])
    b = np.array([1, 1, 1, 2, 2])
    c = np.array([2, 2, 2, 3, 3])
    first = oracle.segment_energy(robot, a, b, c)
    assert counting.calls == 1 and counting.rows == 3  # the interior triple once for all robots
    assert first[0] == first[1] == first[2]
    again = oracle.segment_energy(robot[:, None], a[:, None], b[:, None], c[:, None])
    assert again.shape == (5, 1) and counting.calls == 1
    np.testing.assert_array_equal(again[:, 0], first)
    stats = oracle.stats()
    assert stats["segments_planned"] == 3 and stats["segments_stored"] == 3 and stats["lookups"] == 10
    assert stats["planner_batches"] == 1


def test_materialising_the_table_plans_every_distinct_pose_once():
    inst = make_instance(4, 6, 3, 1)
    counting = CountingPlanner(make_planner("turn-line", inst))
    oracle = RouteOracle(inst, counting)
    table = build_action_table(inst, counting, use_cache=False, oracle=oracle)
    M, N = 6, 4
    assert counting.calls == 1 and counting.rows == table.n_segments
    assert oracle.stats()["segments_stored"] == M * (M - 1) * (M - 2) + N * (M * M + M * (M - 1) + M)
    assert oracle.n_possible == oracle.stats()["segments_stored"] == possible_segments(N, M, 3)
    assert oracle.stats()["share_of_possible"] == 1.0
    build_action_table(inst, counting, use_cache=False, oracle=oracle)  # everything known: no planning
    assert counting.calls == 1


@pytest.mark.parametrize("m_max", [1, 2, 3, 4])
def test_possible_segments_count_the_triples_of_all_tours(m_max):
    N, M = 2, 5
    triples, valid = sequence_triples(enumerate_sequences(M, m_max), M)
    codes = {tuple(t) for t in triples[valid].tolist()}
    shared = sum(1 for t in codes if max(t) < M)
    assert possible_segments(N, M, m_max) == shared + N * (len(codes) - shared)


def test_seeding_from_a_cached_table_makes_the_oracle_free(tmp_path):
    inst = make_instance(3, 5, 3, 4)
    planner = make_planner("turn-line", inst)
    build_action_table(inst, planner, cache_dir=tmp_path)
    table = build_action_table(inst, planner, cache_dir=tmp_path)
    assert table.cached
    counting = CountingPlanner(planner)
    oracle = RouteOracle.from_table(inst, counting, table)
    np.testing.assert_array_equal(np.stack([oracle.tour_energies(r, table.seqs) for r in range(3)]), table.energy_j)
    oracle.best_routes([0, 1, 2], np.full(5, 50.0), k=3)
    oracle.cheapest_orders(1, np.array([[0, 1, 2], [4, 3, -1]]))
    assert counting.calls == 0 and oracle.stats()["segments_planned"] == 0
    other = make_instance(3, 5, 3, 5)
    other = other.model_copy(update={"sensors": [s.model_copy(update={"id": f"S{i}"}) for i, s in enumerate(other.sensors)]})
    with pytest.raises(ValueError, match="another instance"):
        RouteOracle.from_table(other, planner, table)


@pytest.mark.parametrize("planner_name", ["continuous", "turn-line"])
def test_tour_lower_bounds_plan_nothing_never_exceed_and_are_exact_once_planned(planner_name):
    inst = make_instance(3, 7, 3, 4)
    counting = CountingPlanner(make_planner(planner_name, inst))
    oracle = RouteOracle(inst, counting)
    rng = np.random.default_rng(0)
    seqs = np.full((40, 3), -1, dtype=np.int64)
    for i in range(len(seqs)):
        k = int(rng.integers(1, 4))
        seqs[i, :k] = rng.choice(7, size=k, replace=False)
    robot = rng.integers(0, 3, size=len(seqs)).astype(np.int64)
    oracle.trusted_tour_energies(robot[:10], seqs[:10])         # some tours planned, the rest not
    calls = counting.calls
    lower, exact = oracle.trusted_tour_lower_bounds(robot, seqs)
    assert counting.calls == calls                               # nothing planned
    assert exact[:10].all() and not exact[10:].all()
    energy = oracle.trusted_tour_energies(robot, seqs)
    assert np.all(lower <= energy)
    np.testing.assert_array_equal(lower[exact], energy[exact])   # bit for bit where planned
    assert np.all(lower[~exact] < energy[~exact])
    lower2, exact2 = oracle.trusted_tour_lower_bounds(robot, seqs)
    assert exact2.all()
    np.testing.assert_array_equal(lower2, energy)


def _numpy_triples(seqs, M):
    """:func:`sequence_triples` in numpy (the form the compiled one replaced), kept as the reference."""
    seqs = np.asarray(seqs, dtype=np.int64)
    n, m_max = seqs.shape
    H, NONE = M, M + 1
    k = (seqs >= 0).sum(axis=1)
    nodes = np.full((n, m_max + 3), NONE, dtype=np.int64)
    nodes[:, 0] = H
    nodes[:, 1:m_max + 1] = np.where(seqs >= 0, seqs, NONE)
    nodes[np.arange(n), k + 1] = H
    j = np.arange(m_max + 1)
    triples = np.stack([nodes[:, j], nodes[:, j + 1], nodes[:, j + 2]], axis=-1)
    valid = (j[None, :] <= k[:, None]) & (k[:, None] > 0)
    triples[~valid] = NONE
    return triples, valid


def _numpy_keys(robot, a, b, c, M):
    """:meth:`SegmentMemo.keys`' kinds and indices in numpy (the replaced form), the reference."""
    H = M
    kind = np.where(a == H, 1, np.where(b == H, 3, np.where(c == H, 2, 0)))
    idx = np.where(kind == 0, (a * M + b) * M + c,
                   np.where(kind == 1, (robot * M + b) * (M + 1) + c,
                            np.where(kind == 2, (robot * M + a) * M + b, robot * M + a)))
    return kind, idx


def test_compiled_triples_keys_and_lookups_are_the_numpy_forms():
    """The compiled segment triples, memo keys and dense lookups give exactly what the numpy forms gave:
    every shape of sequence (empty, full, padded) over several widths, every kind of triple, stored and
    unstored entries, and tables not made yet (``nan``)."""
    rng = np.random.default_rng(11)
    for M, width in ((5, 3), (9, 5), (12, 8)):
        seqs = np.full((300, width), -1, dtype=np.int64)
        for r in range(300):
            k = int(rng.integers(0, width + 1))
            seqs[r, :k] = rng.choice(M, size=k, replace=False)
        got, want = sequence_triples(seqs, M), _numpy_triples(seqs, M)
        assert np.array_equal(got[0], want[0]) and np.array_equal(got[1], want[1])
        N = 4
        memo = SegmentMemo(N, M)
        triples, valid = got
        codes = triples[valid]
        robot = rng.integers(0, N, size=len(codes))
        kind, idx = memo.keys(robot, codes[:, 0], codes[:, 1], codes[:, 2])
        wk, wi = _numpy_keys(robot, codes[:, 0], codes[:, 1], codes[:, 2], M)
        assert np.array_equal(kind, wk) and np.array_equal(idx, wi)
        assert set(kind.tolist()) == {0, 1, 2, 3}
        assert np.isnan(memo.get(kind, idx)).all()                       # no table made yet
        first, _ = memo.distinct(kind, idx)
        some = first[rng.random(len(first)) < 0.5]
        some = some[kind[some] != 2]                                    # the "last" table stays unmade
        memo.set(kind[some], idx[some], rng.random(len(some)))
        stored = {(int(k), int(i)): v for k, i, v in zip(kind[some], idx[some], memo.get(kind[some], idx[some]))}
        out = memo.get(kind, idx)
        for q, (k, i) in enumerate(zip(kind.tolist(), idx.tolist())):
            assert out[q] == stored[(k, i)] if (k, i) in stored else np.isnan(out[q])
        loop = np.empty(len(idx))                                        # the per-kind path, table by table
        for k, table in enumerate(memo.tables):
            sel = kind == k
            loop[sel] = table.get(idx[sel])
        np.testing.assert_array_equal(out, loop)
