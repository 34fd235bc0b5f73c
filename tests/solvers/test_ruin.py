"""Ruin and recreate on the heading-free bounds (``solvers/_ruin.py``) and coalition-br's ``presolve = "ruin"``."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest

from mes_bench.registry import get_solver
from mes_bench.solving.contract import Budget
from mes_bench.solving.stop import Deadline
from mes_bench.solvers import _ruin
from mes_bench.testing import small_problem

#: the kernel's turn arguments without turns (the bounds alone)
_NO_TURNS = (_ruin.no_turns(), False)


def _random_bounds(rng, N, M):
    """Bounds of random points (a convex function of distance, like ``E_line``) and a random acceptable plan."""
    homes, xy = rng.uniform(0, 10, (N, 2)), rng.uniform(0, 10, (M, 2))
    f = lambda d: 3.0 * d + 0.4 * d ** 1.5 + 1.0  # noqa: E731
    D = f(np.hypot(*(xy[:, None] - xy[None]).transpose(2, 0, 1)))
    np.fill_diagonal(D, np.inf)
    H = f(np.hypot(*(homes[:, None] - xy[None]).transpose(2, 0, 1)))
    return D, H


def _reference_strings(work, near, u, c, kmax, lmax, cbar, rcap):
    """SISR's string removal from seed ``c`` written again over lists (:func:`~mes_bench.solvers._ruin._strings`):
    the removed sensors in removal order; ``work`` loses them."""
    busy = [t for t in work if t]
    ls = min(float(lmax), sum(map(len, busy)) / max(len(busy), 1))
    ks = min(max(1 + int(u[1] * (4.0 * cbar / (1.0 + ls) - 1.0)), 1), kmax)
    removed, ruined = [], []
    for s in near[c]:
        if len(ruined) >= ks or len(removed) >= rcap:
            break
        r = next((r for r, t in enumerate(work) if s in t), None)
        if r is None or r in ruined:
            continue
        t, j = work[r], len(ruined)
        lt = min(1 + int(u[4 + 2 * j] * min(float(len(t)), ls)), len(t), rcap - len(removed))
        p = t.index(s)
        windows = list(range(max(0, p - lt + 1), min(p, len(t) - lt) + 1))  # the windows of lt holding s
        a = windows[min(int(u[5 + 2 * j] * len(windows)), len(windows) - 1)]
        removed += t[a:a + lt]
        work[r] = t[:a] + t[a + lt:]
        ruined.append(r)
    return removed


def _reference(D, H, K, near, tours, lens, U, temps, qmin, qmax, pen=None, granular=None, within=None, strings=None,
               regret=None):
    """The kernel's steps written again in plain Python over lists (same rules, same tie breaks);
    ``pen(r, c)``: a tour's cost with its budget (battery budgets), ``None``: the plain sums;
    ``granular = (cnear, hnear)``: a sensor is offered to its near sensors' owners and near homes' robots
    first (every robot where none of them has room); ``within`` (budgets, with ``pen``): soft budgets, the best
    plan only among those within every budget and a new such best always taken (returns also the steps after
    which the current plan was within them); ``strings = (kmax, lmax, cbar, mix)``: a step whose ``U[it, 3]`` is
    below ``mix`` removes strings (:func:`_reference_strings`), the sort keys after the strings' draws; ``regret``:
    a step whose next column is below it puts the sensors back by regret-2 (:func:`_reference_regret`), the sort
    keys one column later."""
    N = len(lens)
    ko = 3 if strings is None else 4 + 2 * strings[0]
    kr, ko = ko, ko + (regret is not None)
    cur = [list(tours[r, :lens[r]]) for r in range(N)]
    priced = pen or (lambda r, c: c)

    def cost(r, t):  # summed in the kernel's order (a near-tie of two plans' costs must round alike)
        if not t:
            return 0.0
        c = H[r, t[0]] + H[r, t[-1]]
        for a, b in zip(t, t[1:]):
            c += D[a, b]
        return c

    total = sum(priced(r, cost(r, t)) for r, t in enumerate(cur))
    best, best_total = [list(t) for t in cur], total
    inside = (lambda costs: True) if within is None else (lambda costs: all(c <= b for c, b in zip(costs, within)))
    ok, tally = inside([cost(r, t) for r, t in enumerate(cur)]), 0
    for it in range(len(U)):
        work = [list(t) for t in cur]
        wc = [cost(r, t) for r, t in enumerate(work)]
        c = min(int(U[it, 0] * near.shape[0]), near.shape[0] - 1)
        if strings is None or U[it, 3] >= strings[3]:
            q = qmin + min(int(U[it, 1] * (qmax - qmin + 1)), qmax - qmin)
            removed = [int(near[c, k]) for k in range(q)]
            for s in removed:
                r = next(r for r, t in enumerate(work) if s in t)
                work[r].remove(s)
                wc[r] = cost(r, work[r])
        else:
            removed = [int(s) for s in _reference_strings(work, near, U[it], c, *strings[:3], U.shape[1] - ko)]
            q = len(removed)
            wc = [cost(r, t) for r, t in enumerate(work)]
        if regret is not None and U[it, kr] < regret:
            _reference_regret(D, H, K, work, wc, removed, U[it, ko:ko + q], cost, pen, granular)
        for k in (() if regret is not None and U[it, kr] < regret else np.argsort(U[it, ko:ko + q], kind="stable")):
            s = removed[k]
            bd, br, bp = math.inf, -1, -1
            offered = list(range(N))
            if granular is not None:
                cnear, hnear = granular
                owners = [next((r for r, t in enumerate(work) if x in t), -1) for x in cnear[s]]
                offered = list(dict.fromkeys(r for r in [*owners, *hnear[s]] if r >= 0))
                if not any(len(work[r]) < K for r in offered):
                    offered = list(range(N))
            for r in offered:
                t = work[r]
                if len(t) >= K:
                    continue
                if pen is not None:  # the robot's cheapest position, then its penalised marginal cost
                    ext = [None] + t + [None]
                    rd, rp = math.inf, -1
                    for p in range(len(t) + 1):
                        a, b = ext[p], ext[p + 1]
                        d = ((H[r, s] if a is None else D[a, s]) + (H[r, s] if b is None else D[s, b])
                             - (0.0 if not t else (H[r, b] if a is None else H[r, a] if b is None else D[a, b])))
                        if d < rd:
                            rd, rp = d, p
                    d = pen(r, wc[r] + rd) - pen(r, wc[r])
                    if d < bd:
                        bd, br, bp = d, r, rp
                    continue
                ext = [None] + t + [None]  # None: home
                for p in range(len(t) + 1):
                    a, b = ext[p], ext[p + 1]
                    da = H[r, s] if a is None else D[a, s]
                    db = H[r, s] if b is None else D[s, b]
                    dab = 0.0 if a is None and b is None else (H[r, b] if a is None else H[r, a] if b is None else D[a, b])
                    d = da + db - dab
                    if d < bd:
                        bd, br, bp = d, r, p
            work[br].insert(bp, s)
            wc[br] = cost(br, work[br]) if pen is not None else wc[br] + bd
        new = sum(priced(r, c) for r, c in enumerate(wc))
        if new < total - temps[it] * np.log(max(U[it, 2], 1e-300)) or (
                within is not None and inside(wc) and new < best_total):
            cur = work
            total = sum(priced(r, cost(r, t)) for r, t in enumerate(cur))
            ok = inside([cost(r, t) for r, t in enumerate(cur)])
            if ok and total < best_total:
                best, best_total = [list(t) for t in cur], total
        tally += ok
    return (best, best_total) if within is None else (best, best_total, tally)


def _reference_regret(D, H, K, work, wc, removed, keys, cost, pen, granular):
    """Regret-2 written again over lists, each bid afresh (:func:`~mes_bench.solvers._ruin._regret` keeps them):
    ``work`` and its costs ``wc`` take the removed sensors back, the one whose second-cheapest robot costs most
    above its cheapest first (fewer than two robots with room: first; ties by ``keys``), each to its cheapest
    insertion among the robots it is offered (every robot where none has room)."""
    N = len(work)

    def offered(s):
        if granular is None or granular[0].shape[1] + granular[1].shape[1] == 0:
            return list(range(N))
        cnear, hnear = granular
        owners = [next((r for r, t in enumerate(work) if x in t), -1) for x in cnear[s]]
        return list(dict.fromkeys(r for r in [*owners, *hnear[s]] if r >= 0))

    def bid(r, s):  # the robot's cheapest position and what it costs (penalised with budgets)
        t = work[r]
        if len(t) >= K:
            return math.inf, -1
        ext = [None] + t + [None]
        bd, bp = math.inf, -1
        for p in range(len(t) + 1):
            a, b = ext[p], ext[p + 1]
            da = H[r, s] if a is None else D[a, s]
            db = H[r, s] if b is None else D[s, b]
            dab = 0.0 if a is None and b is None else (H[r, b] if a is None else H[r, a] if b is None else D[a, b])
            d = da + db - dab if t else 2.0 * H[r, s]
            if d < bd:
                bd, bp = d, p
        if pen is not None:
            bd = pen(r, wc[r] + bd) - pen(r, wc[r])
        return bd, bp

    left = list(range(len(removed)))
    while left:
        def rank(k):
            bids = sorted(bid(r, removed[k])[0] for r in offered(removed[k]))
            b1, b2 = (bids + [math.inf, math.inf])[:2]
            return (math.inf if b2 == math.inf else b2 - b1, -keys[k])

        k = max(left, key=rank)
        left.remove(k)
        s = removed[k]
        rows = [(bid(r, s), r) for r in offered(s)]
        if not any(math.isfinite(b[0]) for b, _ in rows):
            rows = [(bid(r, s), r) for r in range(N)]
        (bd, bp), br = min(rows, key=lambda x: x[0][0])
        work[br].insert(bp, s)
        wc[br] = cost(br, work[br]) if pen is not None else wc[br] + bd


def _kernel_case(rng, min_sensors: int = 3):
    """A random start for the kernel: sizes, bounds, a plan and its bookkeeping, the uniforms of 300 steps."""
    N, M, K = int(rng.integers(2, 6)), int(rng.integers(min_sensors, 14)), int(rng.integers(2, 5))
    K = max(K, -(-M // N))
    D, H = _random_bounds(rng, N, M)
    owner = rng.permutation(np.repeat(np.arange(N), K))[:M]
    tours = np.full((N, K), -1, dtype=np.int64)
    lens = np.zeros(N, dtype=np.int64)
    for r in range(N):
        t = np.flatnonzero(owner == r)
        tours[r, :len(t)], lens[r] = t, len(t)
    qmin, qmax = 1, min(M, 4)
    Dn = D.copy()
    np.fill_diagonal(Dn, -1.0)
    near = np.argsort(Dn, axis=1, kind="stable")[:, :qmax]
    steps = 300
    U = rng.random((steps, 3 + qmax))
    rc = _ruin.tour_costs(D, H, tours, lens)
    temps = 0.3 * rc.sum() / M * (0.01 ** (np.arange(steps) / (steps - 1)))
    return N, M, K, D, H, owner, tours, lens, qmin, qmax, near, U, rc, temps


@pytest.mark.parametrize("seed", range(6))
def test_kernel_follows_the_plain_python_steps(seed):
    N, M, K, D, H, owner, tours, lens, qmin, qmax, near, U, rc, temps = _kernel_case(np.random.default_rng(seed))
    want, want_total = _reference(D, H, K, near, tours, lens, U, temps, qmin, qmax)
    bt, bl, bc = tours.copy(), lens.copy(), np.array([rc.sum()])
    t, ln, c, o = tours.copy(), lens.copy(), rc.copy(), owner.astype(np.int64).copy()
    _ruin.ruin_recreate(D, H, *_NO_TURNS, K, near, *_ruin.granular_lists(D, H, K, 0), t, ln, c, o, bt, bl, bc, U, temps, qmin, qmax, np.full(N, np.inf), 0.0, 0.0,
                        False)
    assert [list(bt[r, :bl[r]]) for r in range(N)] == want
    assert bc[0] == pytest.approx(want_total, rel=1e-12)
    assert bc[0] == pytest.approx(_ruin.tour_costs(D, H, bt, bl).sum(), rel=1e-12)
    # the current plan's bookkeeping: owners and costs agree with its tours
    assert all(o[s] == r for r in range(N) for s in t[r, :ln[r]])
    np.testing.assert_allclose(c, _ruin.tour_costs(D, H, t, ln), rtol=1e-12)


def _check_plan(sets, N, M, K):
    assert len(sets) == N
    assert sorted(s for t in sets for s in t) == list(range(M))
    assert all(len(t) <= K for t in sets)


def test_ruin_and_recreate_improves_an_acceptable_plan_and_is_reproducible():
    rng = np.random.default_rng(11)
    N, M, K = 6, 20, 4
    D, H = _random_bounds(rng, N, M)
    start = [list(range(r, M, N)) for r in range(N)]
    a, ia = _ruin.ruin_and_recreate(D, H, K, start, np.random.default_rng(3), 5000, t0=0.2, t1=0.002, qmin=2, qmax=6)
    b, ib = _ruin.ruin_and_recreate(D, H, K, start, np.random.default_rng(3), 5000, t0=0.2, t1=0.002, qmin=2, qmax=6)
    _check_plan(a, N, M, K)
    assert a == b and ia == ib
    assert ia["ruin_steps"] == 5000
    assert ia["ruin_best_bound"] < ia["ruin_start_bound"]
    # the reported bound is the returned sets' cost in some order: never below their cheapest order
    cheapest = sum(min(_ruin.tour_costs(D, H[[r]], np.array([p]), np.array([len(p)]))[0]
                       for p in itertools.permutations(t)) if t else 0.0 for r, t in enumerate(a))
    assert cheapest <= ia["ruin_best_bound"] + 1e-9


def test_ruin_and_recreate_finds_the_bound_optimum_of_a_tiny_instance():
    rng = np.random.default_rng(5)
    N, M, K = 3, 6, 3
    D, H = _random_bounds(rng, N, M)

    def best_cost(r, t):
        return min(_ruin.tour_costs(D, H[[r]], np.array([p]), np.array([len(p)]))[0] for p in itertools.permutations(t)) \
            if t else 0.0

    opt = math.inf
    for owner in itertools.product(range(N), repeat=M):
        sets = [[s for s in range(M) if owner[s] == r] for r in range(N)]
        if all(len(t) <= K for t in sets):
            opt = min(opt, sum(best_cost(r, t) for r, t in enumerate(sets)))
    start = [[0, 1], [2, 3], [4, 5]]
    sets, info = _ruin.ruin_and_recreate(D, H, K, start, np.random.default_rng(0), 3000, t0=0.5, t1=0.005,
                                         qmin=1, qmax=4)
    _check_plan(sets, N, M, K)
    assert info["ruin_best_bound"] >= opt - 1e-9
    assert sum(best_cost(r, list(t)) for r, t in enumerate(sets)) == pytest.approx(opt, rel=1e-9)


def test_ruin_and_recreate_stops_at_its_deadline():
    rng = np.random.default_rng(2)
    D, H = _random_bounds(rng, 8, 40)
    start = [list(range(r, 40, 8)) for r in range(8)]
    # expired on entry: no step, the start comes back
    sets, info = _ruin.ruin_and_recreate(D, H, 5, start, rng, 10 ** 7, t0=0.2, t1=0.002, qmin=3, qmax=8,
                                         chains=4, deadline=Deadline(0.0))
    assert (info["ruin_steps"], info["ruin_chains"]) == (0, 0)
    assert sets == [tuple(sorted(t)) for t in start]
    # a short clock: a small first chunk, then chunks sized to the time left; further chains not begun
    import time

    t = time.perf_counter()
    sets, info = _ruin.ruin_and_recreate(D, H, 5, start, rng, 10 ** 7, t0=0.2, t1=0.002, qmin=3, qmax=8,
                                         chains=4, deadline=Deadline(0.05))
    took = time.perf_counter() - t
    _check_plan(sets, 8, 40, 5)
    assert 0 < info["ruin_steps"] < 10 ** 7 and info["ruin_chains"] == 1
    assert took < 0.05 + 0.5  # 10^7 steps would take tens of seconds


def test_start_order_and_temperature_unit_do_not_depend_on_numbering():
    rng = np.random.default_rng(4)
    N, M, K = 4, 12, 4
    D, H = _random_bounds(rng, N, M)
    sets = [[0, 5, 9], [1, 2, 3, 4], [6, 7], [8, 10, 11]]
    for r, t in enumerate(sets):
        order = _ruin.insertion_order(D, H, r, t)
        assert sorted(order) == sorted(t)
        assert _ruin.insertion_order(D, H, r, list(reversed(t))) == order
    # the start bound is the plan in that order
    _, info = _ruin.ruin_and_recreate(D, H, K, sets, np.random.default_rng(0), 10, t0=0.5, t1=0.01, qmin=1, qmax=3)
    tours = np.full((N, K), -1, dtype=np.int64)
    lens = np.array([len(t) for t in sets])
    for r, t in enumerate(sets):
        tours[r, :len(t)] = _ruin.insertion_order(D, H, r, t)
    assert info["ruin_start_bound"] == pytest.approx(_ruin.tour_costs(D, H, tours, lens).sum(), rel=1e-12)
    # the temperature unit: the mean cheapest single-sensor tour, the same under any renumbering
    perm = rng.permutation(M)
    assert _ruin.temperature_scale(H[:, perm]) == pytest.approx(_ruin.temperature_scale(H), rel=1e-12)
    assert _ruin.temperature_scale(H) == pytest.approx(np.mean([2 * H[:, s].min() for s in range(M)]), rel=1e-12)


def test_chains_are_independent_runs_from_the_start_and_the_best_is_kept():
    rng = np.random.default_rng(21)
    N, M, K = 5, 18, 4
    D, H = _random_bounds(rng, N, M)
    start = [list(range(r, M, N)) for r in range(N)]
    kw = dict(t0=0.5, t1=0.01, qmin=2, qmax=6)
    _, three = _ruin.ruin_and_recreate(D, H, K, start, np.random.default_rng(8), 900, chains=3, **kw)
    # the same generator drawn chain by chain: each chain is a one-chain run of the generator's next draws
    g = np.random.default_rng(8)
    ones = [_ruin.ruin_and_recreate(D, H, K, start, g, 900, **kw)[1] for _ in range(3)]
    assert three["ruin_steps"] == 2700 and three["ruin_chains"] == 3
    assert three["ruin_best_bound"] == min(o["ruin_best_bound"] for o in ones)
    assert three["ruin_accepted"] == sum(o["ruin_accepted"] for o in ones)


@pytest.mark.slow
@pytest.mark.parametrize("shape,seed", [((3, 6, 3), 1), ((4, 8, 2), 2), ((5, 9, 3), 3)])
def test_presolve_ruin_gives_acceptable_plans_never_below_the_optimum(shape, seed):
    problem = small_problem(*shape, seed, table=False)
    table_problem = small_problem(*shape, seed)
    opt = get_solver("milp").solve(table_problem, seed=0, budget=Budget(time_limit_s=60)).energy_j
    sol = get_solver("coalition-br", presolve="ruin", restarts=0, actions="oracle").solve(
        problem, seed=4, budget=Budget(time_limit_s=30))
    assert sol.acceptable
    assert sol.energy_j >= opt - 1e-9 * opt
    opts = get_solver("coalition-rr").options
    assert sol.info["ruin_steps"] == opts["ruin_steps"] * opts["ruin_chains"] * problem.n_sensors
    assert sol.info["ruin_chains"] == opts["ruin_chains"]
    again = get_solver("coalition-br", presolve="ruin", restarts=0, actions="oracle").solve(
        problem, seed=4, budget=Budget(time_limit_s=30))
    assert again.tours == sol.tours


def test_presolve_ruin_starts_from_the_nearest_sets_on_the_oracles_bounds():
    from mes_bench.problem import nearest_sets

    problem = small_problem(4, 8, 2, 2, table=False)
    D, H = problem.oracle.set_costs.pair_bounds()
    sol = get_solver("coalition-rr").solve(problem, seed=1, budget=Budget(time_limit_s=30))
    start = nearest_sets(problem)
    tours = np.full((4, 2), -1, dtype=np.int64)
    lens = np.array([len(t) for t in start])
    for r, t in enumerate(start):
        tours[r, :len(t)] = _ruin.insertion_order(D, H, r, t)
    assert sol.info["presolve"] is True
    assert sol.info["ruin_start_bound"] == pytest.approx(_ruin.tour_costs(D, H, tours, lens).sum(), rel=1e-12)


def test_presolve_ruin_needs_the_oracle():
    from mes_bench.problem import Problem

    table_problem = small_problem(3, 6, 3, 1)
    bare = Problem(table_problem.table, "bare")
    reason = get_solver("coalition-br", presolve="ruin", actions="table").skip(bare)
    assert reason is not None and "presolve=ruin" in reason


@pytest.mark.parametrize("options", [{"ruin_steps": -1}, {"ruin_steps": 1.5}, {"ruin_t0": 0.001, "ruin_t1": 0.01},
                                     {"ruin_t1": 0}, {"ruin_q": (0, 3)}, {"ruin_q": (4, 2)}, {"ruin_q": 5},
                                     {"ruin_share": 0}, {"ruin_share": 1.5}, {"ruin_chains": 0},
                                     {"ruin_t0": True, "ruin_t1": True}, {"ruin_share": True}, {"restarts": 0, "start": "random"},
                                     {"ruin_granular": -1}, {"ruin_granular": 1.5}, {"ruin_granular": True},
                                     {"ruin_costs": "exact"}, {"ruin_budgets": "hard"}, {"ruin_budgets": True},
                                     {"ruin_removal": "strand"}, {"ruin_removal": None},
                                     {"ruin_recreate": "regret3"}, {"ruin_recreate": 1}])
def test_bad_ruin_options_raise(options):
    with pytest.raises(ValueError):
        get_solver("coalition-br", **options)


def test_numpy_numbers_are_accepted_as_ruin_options():
    solver = get_solver("coalition-br", presolve="ruin", ruin_t0=np.float32(0.5), ruin_t1=np.float64(0.01),
                        ruin_share=np.float32(0.5))
    assert solver.options["ruin_t0"] == np.float32(0.5)


@pytest.mark.parametrize("seed", range(6))
def test_the_kernel_with_battery_budgets_follows_the_plain_python_steps(seed):
    """Budgets (the Penalty rule on the bounds, a budget at the median tour so that it binds): the same
    steps as the plain-Python reference, and the reported cost is the best plan's penalised cost."""
    from mes_bench.routes.budgets import Penalty

    N, M, K, D, H, owner, tours, lens, qmin, qmax, near, U, rc, temps = _kernel_case(
        np.random.default_rng(70 + seed), min_sensors=4)
    pen = Penalty(np.full(N, float(np.median(rc[rc > 0])) if (rc > 0).any() else 1.0), 5.0 * rc.max())
    want, want_total = _reference(D, H, K, near, tours, lens, U, temps, qmin, qmax,
                                  pen=lambda r, c: float(pen(c, r)))
    start = float(pen(rc, np.arange(N)).sum())
    bt, bl, bc = tours.copy(), lens.copy(), np.array([start])
    t, ln, c, o = tours.copy(), lens.copy(), rc.copy(), owner.astype(np.int64).copy()
    _ruin.ruin_recreate(D, H, *_NO_TURNS, K, near, *_ruin.granular_lists(D, H, K, 0), t, ln, c, o, bt, bl, bc, U, temps, qmin, qmax, pen.budget, pen.charge,
                        pen.weight, True)
    assert [list(bt[r, :bl[r]]) for r in range(N)] == want
    assert bc[0] == pytest.approx(want_total, rel=1e-12)
    assert bc[0] == pytest.approx(pen(_ruin.tour_costs(D, H, bt, bl), np.arange(N)).sum(), rel=1e-12)


@pytest.mark.parametrize("seed", range(6))
def test_the_kernel_with_soft_budgets_follows_the_plain_python_steps(seed):
    """Soft budgets (no charge, a light weight, so that the chain walks over them): the same steps as the
    plain-Python reference, the best plan within every budget though the current one was not always, and the
    tally of steps ending within them the reference's."""
    from mes_bench.routes.budgets import Penalty

    N, M, K, D, H, owner, tours, lens, qmin, qmax, near, U, rc, temps = _kernel_case(
        np.random.default_rng(90 + seed), min_sensors=4)
    # each robot's budget its start tour's cost: the start is within every budget, and a dearer tour breaks one
    pen = Penalty(rc * (1.0 + 1e-9), 0.0, 1e-3)  # (a margin for the sums' rounding)
    want, want_total, want_tally = _reference(D, H, K, near, tours, lens, U, temps, qmin, qmax,
                                              pen=lambda r, c: float(pen(c, r)), within=pen.budget)
    bt, bl, bc = tours.copy(), lens.copy(), np.array([float(pen(rc, np.arange(N)).sum())])
    t, ln, c, o = tours.copy(), lens.copy(), rc.copy(), owner.astype(np.int64).copy()
    tally = np.zeros(1, dtype=np.int64)
    _ruin.ruin_recreate(D, H, *_NO_TURNS, K, near, *_ruin.granular_lists(D, H, K, 0), t, ln, c, o, bt, bl, bc, U,
                        temps, qmin, qmax, pen.budget, pen.charge, pen.weight, True, True, tally)
    assert [list(bt[r, :bl[r]]) for r in range(N)] == want
    assert bc[0] == pytest.approx(want_total, rel=1e-12)
    assert int(tally[0]) == want_tally
    assert want_tally < len(U)  # the case walks over a budget
    assert np.all(_ruin.tour_costs(D, H, bt, bl) <= pen.budget)


@pytest.mark.parametrize("seed", range(8))
@pytest.mark.parametrize("granular,mix", [(0, 1.0), (3, 1.0), (3, 0.5)])
def test_the_kernel_with_string_removal_follows_the_plain_python_steps(seed, granular, mix):
    """Strings (SISR) in place of the radial ruin, on every step or on about half of them: the same steps as
    the plain-Python reference."""
    N, M, K, D, H, owner, tours, lens, qmin, qmax, near, U, rc, temps = _kernel_case(
        np.random.default_rng(130 + seed), min_sensors=4)
    qmin, qmax = 1, int(np.random.default_rng(seed).integers(2, 5))
    kmax, lmax, cbar, rcap, width = _ruin.sisr_sizes(qmin, qmax, K, M)
    near = _ruin.nearest_first(D, width)
    U = np.random.default_rng(seed).random((300, 4 + 2 * kmax + rcap))
    cnear, hnear = _ruin.granular_lists(D, H, K, granular)
    want, want_total = _reference(D, H, K, near, tours, lens, U, temps, qmin, qmax,
                                  granular=(cnear, hnear) if granular else None, strings=(kmax, lmax, cbar, mix))
    bt, bl, bc = tours.copy(), lens.copy(), np.array([rc.sum()])
    t, ln, c, o = tours.copy(), lens.copy(), rc.copy(), owner.astype(np.int64).copy()
    accepted = _ruin.ruin_recreate(D, H, *_NO_TURNS, K, near, cnear, hnear, t, ln, c, o, bt, bl, bc, U, temps, qmin,
                                   qmax, np.full(N, np.inf), 0.0, 0.0, False, False, None, kmax, lmax, cbar, mix)
    assert 0 < accepted < len(U)
    assert [list(bt[r, :bl[r]]) for r in range(N)] == want
    assert bc[0] == pytest.approx(want_total, rel=1e-12)
    assert all(o[s] == r for r in range(N) for s in t[r, :ln[r]])
    np.testing.assert_allclose(c, _ruin.tour_costs(D, H, t, ln), rtol=1e-12)


@pytest.mark.parametrize("seed", range(6))
@pytest.mark.parametrize("granular,mix,share,budgets", [(0, None, 1.0, False), (3, None, 1.0, False),
                                                        (3, 0.5, 0.5, False), (0, None, 0.5, True),
                                                        (3, 1.0, 1.0, True)])
def test_the_kernel_with_regret_recreate_follows_the_plain_python_steps(seed, granular, mix, share, budgets):
    """Regret-2 in place of the random order, on every step or on about half of them, after the radial or the
    string removal, with or without granular lists and budgets: the same steps as the plain-Python reference,
    which bids afresh where the kernel keeps its bids and bids again only for the robot that gained a sensor."""
    from mes_bench.routes.budgets import Penalty

    N, M, K, D, H, owner, tours, lens, qmin, qmax, near, U, rc, temps = _kernel_case(
        np.random.default_rng(170 + seed), min_sensors=4)
    kmax, lmax, cbar = 0, 0, 0.0
    if mix is not None:
        kmax, lmax, cbar, rcap, width = _ruin.sisr_sizes(qmin, qmax, K, M)
        near = _ruin.nearest_first(D, width)
    U = np.random.default_rng(seed).random((300, _ruin.step_columns(qmin, qmax, K, M, mix or 0.0, share)))
    cnear, hnear = _ruin.granular_lists(D, H, K, granular)
    pen = Penalty(np.full(N, float(np.median(rc[rc > 0]))), 5.0 * rc.max()) if budgets else None
    want, want_total = _reference(D, H, K, near, tours, lens, U, temps, qmin, qmax,
                                  pen=None if pen is None else (lambda r, c: float(pen(c, r))),
                                  granular=(cnear, hnear), strings=None if mix is None else (kmax, lmax, cbar, mix),
                                  regret=share)
    start = float(pen(rc, np.arange(N)).sum()) if budgets else rc.sum()
    bt, bl, bc = tours.copy(), lens.copy(), np.array([start])
    t, ln, c, o = tours.copy(), lens.copy(), rc.copy(), owner.astype(np.int64).copy()
    B, charge, w = (pen.budget, pen.charge, pen.weight) if budgets else (np.full(N, np.inf), 0.0, 0.0)
    accepted = _ruin.ruin_recreate(D, H, *_NO_TURNS, K, near, cnear, hnear, t, ln, c, o, bt, bl, bc, U, temps, qmin,
                                   qmax, B, charge, w, budgets, False, None, kmax, lmax, cbar, mix or 0.0, share)
    assert accepted > 0
    assert [list(bt[r, :bl[r]]) for r in range(N)] == want
    assert bc[0] == pytest.approx(want_total, rel=1e-12)
    assert all(o[s] == r for r in range(N) for s in t[r, :ln[r]])
    assert sorted(int(s) for r in range(N) for s in t[r, :ln[r]]) == list(range(M))


def test_regret_puts_first_the_sensor_with_most_to_lose_where_the_random_order_would_not():
    """Two robots of one slot each and two sensors, both nearer robot 0: the random order placing sensor 1 first
    gives it robot 0's slot and sends sensor 0 to robot 1 (24 J); regret places sensor 0 first, whose other robot
    costs most above its best (18 J against sensor 1's 14 J), and pays 20 J."""
    D = np.array([[np.inf, 1.0], [1.0, np.inf]])
    H = np.array([[1.0, 2.0], [10.0, 9.0]])
    near = np.array([[0, 1], [1, 0]], dtype=np.int64)
    cnear, hnear = _ruin.granular_lists(D, H, 1, 0)
    # one step from robot 0 with sensor 1, robot 1 with sensor 0: seed 0, q = 2 (both leave), any plan accepted
    # (a huge temperature); then the recreate's draw (regret only) and the sort keys, sensor 1's first
    plans = {}
    for share, U in ((0.0, [0.0, 0.5, 0.5, 0.9, 0.1]), (1.0, [0.0, 0.5, 0.5, 0.9, 0.9, 0.1])):
        t, ln, o = np.array([[1], [0]], dtype=np.int64), np.ones(2, dtype=np.int64), np.array([1, 0], dtype=np.int64)
        c = _ruin.tour_costs(D, H, t, ln)
        bt, bl, bc = t.copy(), ln.copy(), np.array([c.sum()])
        _ruin.ruin_recreate(D, H, *_NO_TURNS, 1, near, cnear, hnear, t, ln, c, o, bt, bl, bc, np.array([U]),
                            np.array([1e9]), 2, 2, np.full(2, np.inf), 0.0, 0.0, False, False, None, 0, 0, 0.0, 0.0,
                            share)
        plans[share] = ([int(x) for x in t[:, 0]], float(c.sum()))
    assert plans[0.0] == ([1, 0], pytest.approx(24.0))
    assert plans[1.0] == ([0, 1], pytest.approx(20.0))


@pytest.mark.parametrize("seed", range(4))
def test_a_string_removal_takes_windows_of_few_tours_and_never_needs_its_cap(seed):
    """One removal at a time on random plans: each ruined tour loses one contiguous window through a sensor
    the walk met, at most ``ks`` tours are ruined, and the sizes' cap on the removed sensors (``4 cbar``) is
    never what ends a removal."""
    rng = np.random.default_rng(170 + seed)
    for _ in range(200):
        N, M, K = int(rng.integers(2, 12)), int(rng.integers(4, 60)), int(rng.integers(1, 9))
        K = max(K, -(-M // N))
        D, H = _random_bounds(rng, N, M)
        owner = rng.permutation(np.repeat(np.arange(N), K))[:M].astype(np.int64)
        tours = np.full((N, K), -1, dtype=np.int64)
        lens = np.zeros(N, dtype=np.int64)
        for r in range(N):
            x = rng.permutation(np.flatnonzero(owner == r))
            tours[r, :len(x)], lens[r] = x, len(x)
        q0, q1 = sorted(int(v) for v in rng.integers(1, 30, 2))
        kmax, lmax, cbar, rcap, width = _ruin.sisr_sizes(q0, q1, K, M)
        near = _ruin.nearest_first(D, width)
        u = rng.random(4 + 2 * kmax + M)
        c = int(rng.integers(M))
        before = [list(tours[r, :lens[r]]) for r in range(N)]

        def remove(cap):
            t, ln, o, rc = tours.copy(), lens.copy(), owner.copy(), _ruin.tour_costs(D, H, tours, lens)
            removed, was = np.empty(M, np.int64), np.empty(M, np.int64)
            mark, touched = np.zeros(N, np.bool_), np.empty(N, np.int64)
            q, nt = _ruin._strings(D, H, *_NO_TURNS, near, t, ln, rc, o, removed, was, mark, touched,
                                   np.empty((N, K), np.int64), np.empty(N, np.int64), np.empty(N), u, c, kmax,
                                   lmax, cbar, cap)
            return t, ln, o, rc, removed[:q], was[:q], touched[:nt]

        t, ln, o, rc, removed, was, touched = remove(rcap)
        assert list(remove(M)[4]) == list(removed)  # the cap on the removed sensors never cuts a removal short
        busy = [x for x in before if x]
        ls = min(lmax, sum(map(len, busy)) / len(busy))
        assert 1 <= len(touched) <= min(kmax, 1 + int(4 * cbar / (1 + ls) - 1))
        assert sorted(touched) == sorted(set(was)) and was[list(removed).index(c)] == touched[0]  # the seed's tour first
        for r in touched:
            gone = [int(s) for s, w in zip(removed, was) if w == r]
            x = before[r]
            a = x.index(gone[0])
            assert x[a:a + len(gone)] == gone and len(gone) <= min(len(x), ls + 1)
            assert list(t[r, :ln[r]]) == x[:a] + x[a + len(gone):]
        np.testing.assert_allclose(rc, _ruin.tour_costs(D, H, t, ln), rtol=1e-12)
        assert all(o[s] == -1 for s in removed) and sum(ln) == M - len(removed)


def _cheapest(D, H, sets):
    """Each set's cheapest tour cost over every visiting order (the plans come back as sets)."""
    out = []
    for r, t in enumerate(sets):
        best = 0.0 if not t else math.inf
        for p in itertools.permutations(t):
            best = min(best, H[r, p[0]] + H[r, p[-1]] + sum(D[a, b] for a, b in zip(p, p[1:])))
        out.append(best)
    return np.array(out)


def test_soft_budgets_end_within_them_where_the_charge_free_weight_alone_would_not():
    """A budget every short tour keeps and a weight so light that, without the best-within rule, the cheapest
    plan found breaks it: the soft chains' plan is within every budget, the same chains priced with the same
    light weight as a charge-free Penalty end over one."""
    from mes_bench.routes.budgets import Penalty

    rng = np.random.default_rng(5)
    N, M, K = 4, 16, 6
    D, H = _random_bounds(rng, N, M)
    # the start: a good plan of four sensors a robot; its dearest tour is every robot's budget, which the
    # cheapest plan of up to six a robot breaks
    start, _ = _ruin.ruin_and_recreate(D, H, 4, [list(range(r, M, N)) for r in range(N)], np.random.default_rng(0),
                                       20000, t0=0.4, t1=0.002, qmin=2, qmax=6)
    pen = Penalty(np.full(N, _cheapest(D, H, start).max() * 1.0001), 0.0, 1e-3)
    kw = dict(t0=0.4, t1=0.002, qmin=2, qmax=6, penalty=pen)
    soft, info = _ruin.ruin_and_recreate(D, H, K, start, np.random.default_rng(1), 20000, soft=True, **kw)
    assert np.all(_cheapest(D, H, soft) <= pen.budget)
    assert info["ruin_best_bound"] <= info["ruin_start_bound"]
    light, _ = _ruin.ruin_and_recreate(D, H, K, start, np.random.default_rng(1), 20000, **kw)
    assert np.any(_cheapest(D, H, light) > pen.budget)


@pytest.fixture(scope="module")
def turned():
    """A continuous-planner oracle's bounds and turn table (6 robots, 24 sensors, m_max 4)."""
    from mes_bench.generate import generate_instance
    from mes_bench.paths import make_planner
    from mes_bench.routes import RouteOracle
    from mes_bench.routes.turns import turn_table

    inst = generate_instance(6, 24, 4, 9)
    oracle = RouteOracle(inst, make_planner("continuous", inst))
    D, H = oracle.set_costs.pair_bounds()
    return oracle, D, H, turn_table(oracle)


def test_the_turn_aware_insertion_is_the_cheapest_position_by_whole_tour_costs(turned):
    _, D, H, tab = turned
    T = tab.kernel_args()
    rng = np.random.default_rng(5)
    N, M = H.shape
    for _ in range(200):
        r, n = int(rng.integers(N)), int(rng.integers(0, 5))
        perm = rng.permutation(M)
        tour = np.full(6, -1, dtype=np.int64)
        tour[:n] = perm[:n]
        s = int(perm[n])
        d, p = _ruin._cheapest_insertion(D, H, T, True, r, tour, n, s)
        base = _ruin.tour_costs(D, H, tour[None, :], np.array([n]), tab)  # robot 0's row: re-index below
        row = np.full((N, 6), -1, dtype=np.int64)
        row[r] = tour
        lens = np.zeros(N, dtype=np.int64)
        lens[r] = n
        base = _ruin.tour_costs(D, H, row, lens, tab)[r]
        deltas = []
        for q in range(n + 1):
            row[r, :n + 1] = np.insert(tour[:n], q, s)
            lens[r] = n + 1
            deltas.append(_ruin.tour_costs(D, H, row, lens, tab)[r] - base)
        assert d == pytest.approx(min(deltas), rel=1e-9, abs=1e-9)
        assert p == int(np.argmin(deltas))


def test_the_kernel_with_turns_keeps_its_costs_as_the_turn_aware_tour_costs(turned):
    oracle, D, H, tab = turned
    from mes_bench.problem import Problem, nearest_sets

    problem = Problem(None, "t", oracle=oracle)
    start = nearest_sets(problem)
    N, M = H.shape
    K = oracle.m_max
    tours = np.full((N, K), -1, dtype=np.int64)
    lens = np.zeros(N, dtype=np.int64)
    owner = np.full(M, -1, dtype=np.int64)
    for r, t in enumerate(start):
        t = _ruin.insertion_order(D, H, r, t, tab)
        tours[r, :len(t)], lens[r] = t, len(t)
        owner[t] = r
    rc = _ruin.tour_costs(D, H, tours, lens, tab)
    assert rc.sum() > _ruin.tour_costs(D, H, tours, lens).sum()  # turning costs something
    qmax = 5
    Dn = D.copy()
    np.fill_diagonal(Dn, -1.0)
    near = np.ascontiguousarray(np.argsort(Dn, axis=1, kind="stable")[:, :qmax])
    rng = np.random.default_rng(2)
    U = rng.random((400, 3 + qmax))
    temps = 0.05 * rc.sum() / M * (0.01 ** (np.arange(400) / 399))
    bt, bl, bc = tours.copy(), lens.copy(), np.array([rc.sum()])
    t, ln, c, o = tours.copy(), lens.copy(), rc.copy(), owner.copy()
    _ruin.ruin_recreate(D, H, tab.kernel_args(), True, K, near, *_ruin.granular_lists(D, H, K, 0), t, ln, c, o, bt, bl, bc, U, temps, 1, qmax,
                        np.full(N, np.inf), 0.0, 0.0, False)
    assert bc[0] < rc.sum()
    assert bc[0] == pytest.approx(_ruin.tour_costs(D, H, bt, bl, tab).sum(), rel=1e-12)
    np.testing.assert_allclose(c, _ruin.tour_costs(D, H, t, ln, tab), rtol=1e-12)
    assert all(o[s] == r for r in range(N) for s in t[r, :ln[r]])
    assert sorted(int(s) for r in range(N) for s in bt[r, :bl[r]]) == list(range(M))


def test_the_turn_aware_cost_is_nearer_the_exact_energy_than_the_bounds(turned):
    """What the surcharges are for: on the nearest plan, the turn-aware tour costs are within 1% of the
    tours' energies, where the bounds are several per cent below them."""
    oracle, D, H, tab = turned
    from mes_bench.problem import Problem, nearest_sets

    problem = Problem(None, "t", oracle=oracle)
    tours, turned_cost = _ruin.insertion_bounds(problem, D, H, nearest_sets(problem), tab)
    exact = problem.tour_energies(tours).sum()
    _, bound = _ruin.insertion_bounds(problem, D, H, [sorted(t) for t in tours])
    assert abs(turned_cost.sum() / exact - 1) < 0.01
    assert bound.sum() / exact < 0.98
    assert _ruin.bound_ratio(problem, D, H, tab) == pytest.approx(turned_cost.sum() / exact, rel=1e-12)


def test_ruin_costs_auto_uses_turns_with_the_continuous_planner_and_says_why(turned):
    oracle, *_ = turned
    from mes_bench.problem import Problem
    from mes_bench.routes import RouteOracle

    problem = Problem(None, "t", oracle=RouteOracle(oracle.instance, oracle.planner))
    sol = get_solver("coalition-rr", ruin_costs="auto").solve(problem, seed=0, budget=Budget(time_limit_s=20))
    assert sol.info["ruin_costs"] == "turns" and sol.acceptable
    bounds = get_solver("coalition-rr", ruin_costs="bounds").solve(problem, seed=0, budget=Budget(time_limit_s=20))
    assert bounds.info["ruin_costs"] == "bounds" and bounds.info["ruin_costs_why"] == "ruin_costs = bounds"
    # the turn-line planner prices no turns at sensors: auto falls back to the bounds, turns is refused
    line = small_problem(3, 6, 3, 1, table=False)
    sol = get_solver("coalition-rr", ruin_costs="auto").solve(line, seed=0, budget=Budget(time_limit_s=20))
    assert sol.info["ruin_costs"] == "bounds" and "turn-line planner" in sol.info["ruin_costs_why"]
    reason = get_solver("coalition-rr", ruin_costs="turns").skip(line)
    assert reason is not None and "ruin_costs = turns" in reason
    with pytest.raises(ValueError, match="ruin_costs"):
        get_solver("coalition-rr", ruin_costs="exact")


@pytest.mark.parametrize("seed", range(6))
@pytest.mark.parametrize("granular", [1, 3, 6])
def test_the_granular_kernel_follows_the_plain_python_steps(seed, granular):
    N, M, K, D, H, owner, tours, lens, qmin, qmax, near, U, rc, temps = _kernel_case(np.random.default_rng(40 + seed))
    cnear, hnear = _ruin.granular_lists(D, H, K, granular)
    assert cnear.shape == (M, min(granular, M - 1)) and hnear.shape == (M, min(-(-cnear.shape[1] // K), N))
    assert all(s not in cnear[s] for s in range(M))
    want, want_total = _reference(D, H, K, near, tours, lens, U, temps, qmin, qmax, granular=(cnear, hnear))
    bt, bl, bc = tours.copy(), lens.copy(), np.array([rc.sum()])
    t, ln, c, o = tours.copy(), lens.copy(), rc.copy(), owner.astype(np.int64).copy()
    _ruin.ruin_recreate(D, H, *_NO_TURNS, K, near, cnear, hnear, t, ln, c, o, bt, bl, bc, U, temps, qmin, qmax,
                        np.full(N, np.inf), 0.0, 0.0, False)
    assert [list(bt[r, :bl[r]]) for r in range(N)] == want
    assert bc[0] == pytest.approx(want_total, rel=1e-12)
    assert sorted(int(s) for r in range(N) for s in t[r, :ln[r]]) == list(range(M))


def test_ruin_granular_auto_offers_a_sensor_to_two_tours_worth_of_neighbours():
    from mes_bench.solvers.coalition_br.params import GRANULAR_TOURS

    rp = get_solver("coalition-rr").params.ruin
    assert rp.granular is None and GRANULAR_TOURS == 2
    assert rp.granular_for(4) == 8 and rp.granular_for(8) == 16
    assert get_solver("coalition-rr", ruin_granular=0).params.ruin.granular_for(4) == 0
    sol = get_solver("coalition-rr").solve(small_problem(4, 8, 2, 2, table=False), seed=1,
                                           budget=Budget(time_limit_s=30))
    assert sol.acceptable and "tune_ruin.py --costs" in sol.info["parameters_from"]["ruin_granular"]


def test_the_warmup_compiles_the_kernel_the_stage_calls(turned):
    """A timed solve must not compile: after :func:`~mes_bench.solvers._ruin.warmup`, the stage's calls (radial or
    strings, with or without budgets and turns) add no specialisation of the kernel."""
    from mes_bench.routes.budgets import Penalty

    _, D, H, tab = turned
    _ruin.warmup()
    known = len(_ruin.ruin_recreate.signatures)
    rng = np.random.default_rng(5)
    start = [list(range(4 * r, 4 * r + 4)) for r in range(6)]
    for turns, penalty, strings, regret in itertools.product((None, tab), (None, Penalty(np.full(6, 50.0), 1.0, 1.0)),
                                                             (0.0, 0.5, 1.0), (0.0, 0.5)):
        _ruin.ruin_and_recreate(D, H, 4, start, rng, 50, t0=0.4, t1=0.002, qmin=2, qmax=4, penalty=penalty,
                                turns=turns, strings=strings, soft=penalty is not None, regret=regret)
    assert len(_ruin.ruin_recreate.signatures) == known


def test_one_neighbour_sort_serves_the_ruin_and_the_granular_lists():
    """ruin_and_recreate sorts once (:func:`nearest_first`, each sensor first) and hands the sort to
    granular_lists: the same lists as its own sort, ties and coincident sensors included."""
    rng = np.random.default_rng(3)
    M, N, K = 30, 7, 4
    D = rng.integers(0, 5, (M, M)).astype(float)  # many ties, zeros off the diagonal
    D = D + D.T
    np.fill_diagonal(D, np.inf)
    H = rng.integers(1, 9, (N, M)).astype(float)
    order = _ruin.nearest_first(D, 12)
    assert np.array_equal(order[:, 0], np.arange(M))
    for g in (1, 8, 11):
        own = _ruin.granular_lists(D, H, K, g)
        shared = _ruin.granular_lists(D, H, K, g, order)
        assert all(np.array_equal(a, b) and b.flags.c_contiguous for a, b in zip(own, shared))
        others = np.argsort(D, axis=1, kind="stable")[:, :g]  # the diagonal (inf) last: the other sensors in order
        assert np.array_equal(shared[0], others)


def _nearest_start(oracle):
    """The nearest plan of ``turned``'s oracle, as sets."""
    from mes_bench.problem import Problem, nearest_sets

    return nearest_sets(Problem(None, "t", oracle=oracle))


@pytest.mark.parametrize("share", [0.5, 0.99])
@pytest.mark.parametrize("budgets", [False, True])
def test_a_staged_chain_is_the_bounds_chain_then_the_turn_aware_chain_from_its_plan(turned, budgets, share):
    """``turns_from``: the first share of the steps on the bounds alone (their own best plan), then the
    chain's current plan re-priced with the surcharges and the rest of the steps on them (with budgets, the
    turn-aware budgets), the bounds' best plan re-priced competing for the best. Written again here from
    two kernel calls over the same uniforms."""
    from mes_bench.routes.budgets import Penalty

    oracle, D, H, tab = turned
    start, qmax = _nearest_start(oracle), 5
    N, M = H.shape
    K = oracle.m_max
    steps, t0, t1 = 600, 0.4, 0.002
    pen = pen2 = None
    if budgets:
        rc0 = _ruin.tour_costs(D, H, *_rows_of(D, H, K, start, None))
        pen = Penalty(np.full(N, float(np.median(rc0[rc0 > 0]))), 3.0 * rc0.max())
        pen2 = Penalty(pen.budget * 1.05, pen.charge, pen.weight)
    sets, info = _ruin.ruin_and_recreate(D, H, K, start, np.random.default_rng(4), steps, t0=t0, t1=t1, qmin=1,
                                         qmax=qmax, turns=tab, turns_from=share, penalty=pen, turns_penalty=pen2)
    # the same chain from two kernel calls
    tours, lens = _rows_of(D, H, K, start, None)
    owner = np.full(M, -1, dtype=np.int64)
    for r in range(N):
        owner[tours[r, :lens[r]]] = r
    U = np.random.default_rng(4).random((steps, 3 + qmax))
    unit = _ruin.temperature_scale(H)
    temps = unit * t0 * (t1 / t0) ** (np.arange(steps) / (steps - 1))
    near = np.ascontiguousarray(_ruin.nearest_first(D, qmax))
    cn, hn = _ruin.granular_lists(D, H, K, 0)
    B = pen.budget if budgets else np.full(N, np.inf)
    B2 = pen2.budget if budgets else B
    ch, w = (pen.charge, pen.weight) if budgets else (0.0, 0.0)
    c = _ruin.tour_costs(D, H, tours, lens)
    half = math.ceil(share * steps)
    bt, bl, bc = tours.copy(), lens.copy(), np.array([np.inf])
    _ruin.ruin_recreate(D, H, *_NO_TURNS, K, near, cn, hn, tours, lens, c, owner, bt, bl, bc, U[:half], temps[:half],
                        1, qmax, B, ch, w, budgets)
    c = _ruin.tour_costs(D, H, tours, lens, tab)

    def total(tt, ll):
        cost = _ruin.tour_costs(D, H, tt, ll, tab)
        return float(pen2(cost, np.arange(N)).sum()) if budgets else float(cost.sum())

    best_t, best_l, best_c = bt.copy(), bl.copy(), np.array([total(bt, bl)])
    _ruin.ruin_recreate(D, H, tab.kernel_args(), True, K, near, cn, hn, tours, lens, c, owner, best_t, best_l, best_c,
                        U[half:], temps[half:], 1, qmax, B2, ch, w, budgets)
    assert sets == [tuple(sorted(int(s) for s in best_t[r, :best_l[r]])) for r in range(N)]
    assert info["ruin_best_bound"] == pytest.approx(best_c[0], rel=1e-9)
    assert info["ruin_best_bound"] == pytest.approx(total(best_t, best_l), rel=1e-9)  # priced with the turns
    assert info["ruin_best_bound"] <= total(bt, bl) * (1 + 1e-12)  # the bounds' best, re-priced, competed
    assert info["ruin_steps"] == steps


def _rows_of(D, H, K, sets, turns):
    N = H.shape[0]
    tours = np.full((N, K), -1, dtype=np.int64)
    lens = np.zeros(N, dtype=np.int64)
    for r, t in enumerate(sets):
        t = _ruin.insertion_order(D, H, r, t, turns)
        tours[r, :len(t)], lens[r] = t, len(t)
    return tours, lens


class _Expiring:
    """A deadline with a limit that expires after its first ``checks`` checks."""

    limit_s = 1.0

    def __init__(self, checks):
        self.checks = checks

    def expired(self):
        self.checks -= 1
        return self.checks < 0

    def remaining(self):
        return 0.0 if self.checks < 0 else 1.0


def test_a_staged_chain_the_clock_ends_before_the_turns_returns_its_bounds_best(turned):
    oracle, D, H, tab = turned
    start, qmax = _nearest_start(oracle), 5
    tours, lens = _rows_of(D, H, oracle.m_max, start, None)
    first = float(_ruin.tour_costs(D, H, tours, lens).sum())
    sets, info = _ruin.ruin_and_recreate(D, H, oracle.m_max, start, np.random.default_rng(1), 10 ** 6, t0=0.4,
                                         t1=0.002, qmin=1, qmax=qmax, turns=tab, turns_from=0.5,
                                         deadline=_Expiring(2))
    assert info["ruin_steps"] == _ruin.FIRST_CHUNK  # one chunk, all of it on the bounds
    assert math.isfinite(info["ruin_best_bound"]) and info["ruin_best_bound"] < first
    assert sorted(s for t in sets for s in t) == list(range(H.shape[1]))
    assert sets != [tuple(sorted(t)) for t in start]  # the bounds' best plan, not the start


def test_coalition_rr_with_staged_costs_is_acceptable_and_says_so(turned):
    oracle, *_ = turned
    from mes_bench.problem import Problem
    from mes_bench.routes import RouteOracle

    problem = Problem(None, "t", oracle=RouteOracle(oracle.instance, oracle.planner))
    sol = get_solver("coalition-rr", ruin_costs="turns", ruin_turns_from=0.5).solve(
        problem, seed=0, budget=Budget(time_limit_s=20))
    assert sol.acceptable and sol.info["ruin_costs"] == "turns"
    assert sol.info["parameters"]["ruin_turns_from"] == 0.5
    assert sol.info["parameters_from"]["ruin_turns_from"] == "given"
    for bad in (-0.1, 1, 1.5, True, "half"):
        with pytest.raises(ValueError, match="ruin_turns_from"):
            get_solver("coalition-rr", ruin_turns_from=bad)


def test_the_memory_estimate_covers_the_ruin_stage_and_the_turn_table():
    """What the stage allocates grows with the sensor pairs and the turn table's with the node pairs: their
    tracemalloc peaks on a 100 x 360 oracle (the pair bounds, the stops' copy, the neighbour sort, two chunks of
    coalition-rr's default removal; the table's build) stay within the terms :meth:`CoalitionBR.memory_bytes` adds
    for them, and so does the stage's after the bounds on a 27 x 80 oracle, where the chunks of uniforms outweigh
    the pairs."""
    import tracemalloc

    from mes_bench.generate import generate_instance
    from mes_bench.paths import make_planner
    from mes_bench.problem import Problem, nearest_sets
    from mes_bench.routes import RouteOracle
    from mes_bench.routes.turns import table_bytes, turn_table
    from mes_bench.solvers.coalition_br.params import RUIN_REGRET, RUIN_STRINGS
    from mes_bench.solvers.coalition_br.solver import RUIN_PAIR_BYTES
    from mes_bench.solving.sizes import Sizes

    defaults = get_solver("coalition-rr").options
    strings, regret = RUIN_STRINGS[defaults["ruin_removal"]], RUIN_REGRET[defaults["ruin_recreate"]]

    def stage(oracle):
        D, H = oracle.set_costs.pair_bounds()
        D = D + 0.5  # the stage's copy with stops
        start = nearest_sets(Problem(None, "m", oracle=oracle))
        _ruin.ruin_and_recreate(D, H, 4, start, np.random.default_rng(0), 2 * _ruin.CHUNK, t0=0.4, t1=0.002,
                                qmin=5, qmax=15, granular=8, strings=strings, regret=regret)

    def estimate(M, N):  # the stage's terms of the estimate
        return (RUIN_PAIR_BYTES * M * M + _ruin.chunk_bytes(5, 15, 4, M, strings, regret)
                + _ruin.regret_bytes(5, 15, 4, M, N, strings, regret, 8))

    small = generate_instance(6, 24, 4, 1)  # imports and compiled kernels first: not the stage's data
    small = RouteOracle(small, make_planner("continuous", small))
    stage(small)
    turn_table(small)
    for n, m in ((27, 80), (100, 360)):  # the bounds made first: at 80 sensors the chunks' term is the one checked
        few = generate_instance(n, m, 4, 3)
        few = RouteOracle(few, make_planner("continuous", few))
        few.set_costs.pair_bounds()
        tracemalloc.start()
        try:
            base, _ = tracemalloc.get_traced_memory()
            stage(few)
            _, peak = tracemalloc.get_traced_memory()
        finally:
            tracemalloc.stop()
        assert peak - base <= estimate(m, n)
    inst = generate_instance(100, 360, 4, 3)
    oracle = RouteOracle(inst, make_planner("continuous", inst))
    N, M = 100, 360
    tracemalloc.start()
    try:
        base, _ = tracemalloc.get_traced_memory()
        stage(oracle)
        now, ruin_peak = tracemalloc.get_traced_memory()
        ruin_peak -= base
        tracemalloc.reset_peak()
        turn_table(oracle)
        _, turn_peak = tracemalloc.get_traced_memory()
        turn_peak -= now
    finally:
        tracemalloc.stop()
    assert ruin_peak <= estimate(M, N)
    assert ruin_peak >= 0.3 * estimate(M, N)  # the terms are of the size of what is allocated
    # the table's build: its node-pair arrays and the planner's batch of its segments
    assert turn_peak <= table_bytes(N, M)
    assert turn_peak >= 0.5 * table_bytes(N, M)
    from mes_bench.bench.memory import solver_bytes

    sizes = Sizes(N, M, 4)
    rr, bounds, br = (solver_bytes(get_solver(name, **o), sizes, has_table=False, time_limit_s=10.0)
                      for name, o in (("coalition-rr", {}), ("coalition-rr", {"ruin_costs": "bounds"}),
                                      ("coalition-br", {})))
    assert rr - bounds == table_bytes(N, M)
    assert bounds - br == estimate(M, N)  # coalition-br without the ruin stage: the run's rule alone


@pytest.mark.parametrize("race", [2, 3])
def test_raced_chains_are_chains_from_the_start_and_the_best_goes_on(turned, race):
    """``race = k``: ``k`` chains from the start, one after the other, each to ``race_at`` of the schedule
    (its own best plan), then the one with the cheapest plan goes on from where it stopped to the end; the
    best plan is the cheapest of the start, the racers' and the survivor's. Written again here from kernel
    calls over the same uniforms (no clock: the steps are fixed)."""
    oracle, D, H, _ = turned
    start, qmax = _nearest_start(oracle), 5
    N, M = H.shape
    K = oracle.m_max
    steps, t0, t1, share = 400, 0.4, 0.002, 0.3
    sets, info = _ruin.ruin_and_recreate(D, H, K, start, np.random.default_rng(5), steps, t0=t0, t1=t1, qmin=1,
                                         qmax=qmax, race=race, race_at=share)
    rng = np.random.default_rng(5)
    unit = _ruin.temperature_scale(H)
    temps = unit * t0 * (t1 / t0) ** (np.arange(steps) / (steps - 1))
    near = np.ascontiguousarray(_ruin.nearest_first(D, qmax))
    cn, hn = _ruin.granular_lists(D, H, K, 0)
    free = (np.full(N, np.inf), 0.0, 0.0, False)
    tours0, lens0 = _rows_of(D, H, K, start, None)
    owner0 = np.full(M, -1, dtype=np.int64)
    for r in range(N):
        owner0[tours0[r, :lens0[r]]] = r
    cut = math.ceil(share * steps)
    racers = []
    for _ in range(race):
        t, ln, o = tours0.copy(), lens0.copy(), owner0.copy()
        c = _ruin.tour_costs(D, H, t, ln)
        bt, bl, bc = t.copy(), ln.copy(), np.array([np.inf])
        _ruin.ruin_recreate(D, H, *_NO_TURNS, K, near, cn, hn, t, ln, c, o, bt, bl, bc, rng.random((cut, 3 + qmax)),
                            temps[:cut], 1, qmax, *free)
        racers.append((t, ln, c, o, bt, bl, bc))
    t, ln, c, o, bt, bl, bc = min(racers, key=lambda x: x[6][0])
    _ruin.ruin_recreate(D, H, *_NO_TURNS, K, near, cn, hn, t, ln, c, o, bt, bl, bc,
                        rng.random((steps - cut, 3 + qmax)), temps[cut:], 1, qmax, *free)
    best = min([float(_ruin.tour_costs(D, H, tours0, lens0).sum())] + [x[6][0] for x in racers] + [bc[0]])
    assert info["ruin_best_bound"] == pytest.approx(best, rel=1e-12)
    assert info["ruin_raced"] == race and info["ruin_steps"] == race * cut + steps - cut
    if best == bc[0]:
        assert sets == [tuple(sorted(int(s) for s in bt[r, :bl[r]])) for r in range(N)]


def test_coalition_rr_with_raced_chains_is_acceptable_and_its_options_are_checked(turned):
    oracle, *_ = turned
    from mes_bench.problem import Problem
    from mes_bench.routes import RouteOracle

    problem = Problem(None, "t", oracle=RouteOracle(oracle.instance, oracle.planner))
    # no clock: one run, its race not cut (under a clock a later, shorter run's race may be)
    sol = get_solver("coalition-rr", ruin_race=3, ruin_steps=2000).solve(problem, seed=0, budget=Budget())
    assert sol.acceptable and sol.info["ruin_raced"] == 3
    assert sol.info["parameters"]["ruin_race"] == 3 and sol.info["parameters_from"]["ruin_race"] == "given"
    for key, bad in (("ruin_race", 0), ("ruin_race", 1.5), ("ruin_race", True), ("ruin_race_at", 0),
                     ("ruin_race_at", 1), ("ruin_race_at", "half")):
        with pytest.raises(ValueError, match=key):
            get_solver("coalition-rr", **{key: bad})
