"""Turn surcharges (``mes_bench/routes/turns.py``): the table's premise, its accuracy against the planner's
energies, and the compiled tour surcharge against a plain-Python sum."""

from __future__ import annotations

import math

import numpy as np
import pytest

from mes_bench.energy.analytic import line_energy
from mes_bench.generate import generate_instance
from mes_bench.paths import make_planner
from mes_bench.routes import RouteOracle
from mes_bench.routes import turns as T


@pytest.fixture(scope="module")
def oracle():
    inst = generate_instance(8, 30, 4, 5)
    return RouteOracle(inst, make_planner("continuous", inst))


def test_the_planner_prices_relative_poses_alone(oracle):
    """The premise: the continuous planner's energy is unchanged by a rotation, translation or mirroring."""
    rng = np.random.default_rng(3)
    n = 40
    L, a = rng.uniform(0.5, 20, n), rng.uniform(-math.pi, math.pi, n)
    base = np.asarray(oracle.planner.batch(np.zeros((n, 3)), np.column_stack([L, np.zeros(n), a]))[0])
    mirror = np.asarray(oracle.planner.batch(np.zeros((n, 3)), np.column_stack([L, np.zeros(n), -a]))[0])
    phi, x0, y0 = rng.uniform(-math.pi, math.pi, n), rng.uniform(-9, 9, n), rng.uniform(-9, 9, n)
    starts = np.column_stack([x0, y0, phi])
    goals = np.column_stack([x0 + L * np.cos(phi), y0 + L * np.sin(phi), phi + a])
    moved = np.asarray(oracle.planner.batch(starts, goals)[0])
    np.testing.assert_allclose(mirror, base, rtol=1e-6)
    np.testing.assert_allclose(moved, base, rtol=1e-6)


def _plain_turn(tab, i, j, k, xy):
    """Surcharge of ``i -> j`` facing ``k``, from coordinates: the table read at the pair's length and turn."""
    L = math.hypot(*(xy[j] - xy[i]))
    a = math.atan2(*(xy[k] - xy[j])[::-1]) - math.atan2(*(xy[j] - xy[i])[::-1])
    a = abs((a + math.pi) % (2 * math.pi) - math.pi)
    return _plain_read(tab, L, a)


def _plain_read(tab, L, a):
    ln = np.log(tab.lengths)
    x = float(np.interp(math.log(max(L, tab.lengths[0])), ln, np.arange(len(ln))))
    y = a / math.pi * (T.GRID_A - 1)
    i, j = min(int(x), T.GRID_L - 2), min(int(y), T.GRID_A - 2)
    fx, fy = x - i, y - j
    t = tab.table
    return (t[i, j] * (1 - fx) * (1 - fy) + t[i + 1, j] * fx * (1 - fy) + t[i, j + 1] * (1 - fx) * fy
            + t[i + 1, j + 1] * fx * fy)


def test_interior_segments_are_priced_within_a_fraction_of_a_percent(oracle):
    """Bound-free check: ``E_line(L) + surcharge`` against the planner's own energies of interior segments
    (heading rule at both ends) between near sensors; the straight line alone is far off."""
    tab = T.turn_table(oracle)
    M = oracle.n_sensors
    xy = oracle.sensor_xy
    d = np.hypot(*(xy[:, None] - xy[None]).transpose(2, 0, 1))
    near = np.argsort(d, axis=1)[:, 1:7]
    rng = np.random.default_rng(1)
    a = rng.integers(0, M, 3000)
    b = near[a, rng.integers(0, 6, len(a))]
    c = near[b, rng.integers(0, 6, len(a))]
    keep = (a != c) & (d[a, b] > 4 * oracle.instance.vehicle.min_turn_radius)
    a, b, c = a[keep], b[keep], c[keep]
    exact = oracle.segment_energy(np.zeros(len(a), dtype=np.int64), a, b, c)
    line = np.asarray(line_energy(oracle.planner.energy, d[a, b])[0])
    sur = np.array([T.turn(*tab.kernel_args()[:3], int(i), int(j), int(k)) for i, j, k in zip(a, b, c)])
    rel = np.abs(line + sur - exact) / exact
    assert np.median(rel) < 2e-4 and rel.max() < 5e-3
    assert np.median(np.abs(line - exact) / exact) > 10 * np.median(rel)


def test_the_table_is_the_planner_less_its_straight_line_and_never_negative(oracle):
    tab = T.turn_table(oracle)
    assert tab.table.shape == (T.GRID_L, T.GRID_A) and tab.planned == T.GRID_L * T.GRID_A
    assert np.all(tab.table >= 0) and np.all(tab.table[:, 0] == 0)
    L = tab.lengths[[3, 20, 35]]
    g = np.asarray(oracle.planner.batch(np.zeros((3, 3)), np.column_stack([L, np.zeros(3), np.full(3, math.pi / 2)]))[0])
    g0 = np.asarray(oracle.planner.batch(np.zeros((3, 3)), np.column_stack([L, np.zeros(3), np.zeros(3)]))[0])
    np.testing.assert_allclose(tab.table[[3, 20, 35], (T.GRID_A - 1) // 2], g - g0, rtol=1e-12, atol=1e-9)
    assert T.turn_table(oracle) is tab  # kept with the oracle


def test_tour_surcharge_is_the_start_turn_and_every_sensors_turn(oracle):
    tab = T.turn_table(oracle)
    M = oracle.n_sensors
    xy = np.vstack([oracle.sensor_xy, oracle.homes[:, :2]])
    rng = np.random.default_rng(8)
    for _ in range(30):
        r = int(rng.integers(oracle.n_robots))
        n = int(rng.integers(0, 6))
        tour = rng.permutation(M)[:n].astype(np.int64)
        got = T.tour_surcharge(*tab.kernel_args(), M, r, tour, n)
        if n == 0:
            assert got == 0.0
            continue
        h = M + r
        nodes = [h, *tour.tolist(), h]
        L = math.hypot(*(xy[tour[0]] - xy[h]))
        a = math.atan2(*(xy[tour[0]] - xy[h])[::-1]) - oracle.homes[r, 2]
        want = _plain_read(tab, L, abs((a + math.pi) % (2 * math.pi) - math.pi))
        want += sum(_plain_turn(tab, nodes[q - 1], nodes[q], nodes[q + 1], xy) for q in range(1, n + 1))
        assert got == pytest.approx(want, rel=1e-9, abs=1e-9)


def test_planners_that_do_not_price_poses_alone_get_no_table():
    inst = generate_instance(3, 6, 3, 1)
    oracle = RouteOracle(inst, make_planner("turn-line", inst))
    assert math.isinf(T.predicted_s(oracle))
    with pytest.raises(ValueError, match="turn surcharges need a planner"):
        T.turn_table(oracle)
