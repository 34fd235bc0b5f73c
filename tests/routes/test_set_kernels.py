"""The compiled set kernels give what SetCosts' Python path gives, bit for bit, and hand back what they miss."""

from __future__ import annotations

import numpy as np
import pytest

from mes_bench.generate import generate_instance
from mes_bench.instance import parse_instance
from mes_bench.paths import make_planner
from mes_bench.routes import RouteOracle, set_kernels
from mes_bench.routes.sets import SetCosts


def test_row_sum_is_numpys_sum():
    """Every length over the sequential, blocked and remainder cases, on values of mixed scales (where the
    order of the additions shows in the last bits)."""
    rng = np.random.default_rng(3)
    for n in range(0, 30):
        rows = rng.random((200, n)) * rng.choice([1.0, 1e3, 1e-3, 1e6], size=(200, n))
        want = rows.sum(axis=1)
        for row, w in zip(rows, want):
            assert set_kernels.row_sum(np.ascontiguousarray(row), n) == w


def _instance(n_robots, n_sensors, m_max, seed, dwell):
    inst = generate_instance(n_robots, n_sensors, m_max, seed)
    if not dwell:
        return inst
    data = inst.model_dump(mode="json", exclude_none=True)
    data["schema_version"] = 2
    rng = np.random.default_rng(seed)
    for s in data["sensors"]:
        s["dwell_s"] = float(rng.uniform(0.0, 30.0))
    return parse_instance(data)


def _oracle(inst, dense: bool):
    oracle = RouteOracle(inst, make_planner("turn-line", inst))
    if not dense:  # the Python path only: no memo offers its dense tables
        oracle.memo.dense = oracle.bound_memo.dense = lambda: None
    return oracle


@pytest.mark.parametrize("shape,dwell", [((3, 8, 4), False), ((2, 9, 8), False), ((3, 8, 3), True)])
def test_dense_paths_give_the_python_paths_values_and_orders(shape, dwell, monkeypatch):
    """Sets of every size up to six (so tours of m_max + 1 = 9 positions, summed pairwise by numpy, at
    m_max 8), with stops or without, on a memo warmed by part of the sets: the kernels settle the sets
    whose segments are held and hand back the others, and every ordering bound, exact energy, cheapest
    ordering and work counter equals the Python path's on a fresh oracle of the same instance."""
    inst = _instance(*shape, seed=5, dwell=dwell)
    N, M, K = shape
    rng = np.random.default_rng(1)
    keys = list(dict.fromkeys(
        (int(rng.integers(N)), tuple(sorted(rng.choice(M, size=int(rng.integers(1, min(K, 6) + 1)),
                                                       replace=False).tolist())))
        for _ in range(60)))
    warm, cold = keys[::2], keys[1::2]
    settled = []
    real = set_kernels.cheapest

    def spy(*args):
        real(*args)
        settled.append(int(args[-2].sum()))  # ok: the sets the kernel settled

    monkeypatch.setattr(set_kernels, "cheapest", spy)
    oracles = _oracle(inst, True), _oracle(inst, False)
    for oracle in oracles:
        SetCosts(oracle).energy(warm)  # plans the segments the warm sets need
    fast, slow = (SetCosts(oracle) for oracle in oracles)  # set memos empty, segment memos warm
    settled.clear()
    both = warm + cold + [(r, t[:-1]) for r, t in cold if len(t) > 1]  # held, missing, and subsets of the missing
    for sc in (fast, slow):
        lbd = sc.ordering_bound(both)
        energy = sc.energy(both)
        assert np.all(lbd <= energy)
    assert 0 < sum(settled) < len(both)  # some settled from the memo, some handed back
    np.testing.assert_array_equal(fast.ordering_bound(both), slow.ordering_bound(both))
    np.testing.assert_array_equal(fast.energy(both), slow.energy(both))
    assert [fast.order(k) for k in both] == [slow.order(k) for k in both]
    for key in both:
        np.testing.assert_array_equal(fast._perm_lb[key], slow._perm_lb[key])
    assert fast.counters == slow.counters
    assert fast.oracle.stats()["lookups"] == slow.oracle.stats()["lookups"]


def test_a_set_larger_than_m_max_goes_the_python_way():
    """A tour the Python loop would sum over more than m_max + 1 positions is not the kernel's to settle."""
    inst = generate_instance(3, 6, 2, 0)
    fast, slow = SetCosts(_oracle(inst, True)), SetCosts(_oracle(inst, False))
    keys = [(0, (1, 2)), (1, (0, 3, 4)), (0, (2,))]
    for sc in (fast, slow):
        sc.energy(keys)
    np.testing.assert_array_equal(fast.energy(keys), slow.energy(keys))
    assert fast._cheapest_dense(keys) == keys  # handed back whole


def test_the_warmups_compile_what_a_solve_calls():
    """A compile inside a timed solve costs seconds on a fresh install: the warm-ups cover the argument
    types the solvers pass (read-only permutation tables as `orders.permutations` caches them, memo keys)."""
    from mes_bench.routes import segments
    from mes_bench.routes.orders import permutations
    from mes_bench.routes.sets import warmup_kernels

    warmup_kernels()
    before = {f: len(f.signatures) for f in (set_kernels.perm_bounds, set_kernels.cheapest, segments._key_kind,
                                            segments._key_index, segments._get_dense)}
    assert all(n >= 1 for n in before.values())
    perms = permutations(2)
    assert not perms.flags.writeable
    i64 = np.int64
    tables = [np.zeros(1), np.zeros(1, dtype=np.bool_)] * 4 + [np.zeros(4, dtype=np.bool_)]
    set_kernels.perm_bounds(np.zeros(1, dtype=i64), np.zeros((1, 2), dtype=i64), perms, 2, *tables, np.zeros((1, 2)),
                            np.zeros(1, dtype=np.bool_))
    assert len(set_kernels.perm_bounds.signatures) == before[set_kernels.perm_bounds]
