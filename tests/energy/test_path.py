"""Multi-piece paths: junction-speed optimisation against an independent optimiser."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.optimize import minimize

from mes_bench.energy import DEFAULT_ENERGY, EnergyModel
from mes_bench.energy.path import arc_speed_bound, path_free_time, path_profile
from mes_bench.energy.piece import piece_free_time

MODELS = [DEFAULT_ENERGY, EnergyModel(c1=1.0, c2=0.5, c3=1.0, c4=2.0, v_max=1.0),
          EnergyModel(c1=0.1, c2=3.0, c3=1.0, c4=1.0, v_max=5.0)]


def arc_line_arc(model, n, seed):
    rng = np.random.default_rng(seed)
    R = rng.uniform(0.5, 4, n)
    ua = arc_speed_bound(R, model.v_max, 1.0)
    L = np.column_stack([R * rng.uniform(0, np.pi, n), rng.uniform(0, 15, n), R * rng.uniform(0, np.pi, n)])
    U = np.column_stack([ua, np.full(n, model.v_max), ua])
    return L, U


def brute(model, L, U):
    """Best of several L-BFGS-B runs over the junction speeds (scipy, numerical gradients)."""
    P = len(L)
    b = [min(U[j], U[j + 1]) for j in range(P - 1)]

    def energy(v):
        s = [0.0, *v, 0.0]
        return sum(piece_free_time(model, L[j], s[j], s[j + 1], U[j])["energy"][0] for j in range(P))

    best = np.inf
    for frac in (0.1, 0.5, 0.99):
        res = minimize(energy, [frac * x for x in b], bounds=[(0, x) for x in b], method="L-BFGS-B",
                       options={"ftol": 1e-14, "gtol": 1e-10})
        best = min(best, res.fun)
    return best


@pytest.mark.parametrize("mi", range(len(MODELS)))
def test_junction_speeds_match_an_independent_optimiser(mi):
    model = MODELS[mi]
    L, U = arc_line_arc(model, 12, seed=mi)
    ours = path_free_time(model, L, U)["energy"]
    for i in range(len(L)):
        ref = brute(model, L[i], U[i])
        assert ours[i] <= ref * (1 + 1e-9)
        assert ours[i] >= ref * (1 - 1e-6)


def test_merging_and_zero_pieces_are_exact():
    m = DEFAULT_ENERGY
    one = path_free_time(m, [[6.0]], [[0.8]])["energy"][0]
    split = path_free_time(m, [[2.0, 0.0, 4.0]], [[0.8, 0.5, 0.8]])["energy"][0]
    assert split == pytest.approx(one, rel=1e-12)
    assert path_free_time(m, [[0.0, 0.0]], [[1.0, 1.0]])["energy"][0] == 0.0


def test_a_slower_arc_costs_energy_and_the_bound_holds():
    m = DEFAULT_ENERGY
    straight = path_free_time(m, [[3.0, 3.0, 3.0]], [[m.v_max] * 3])["energy"][0]
    slowed = path_free_time(m, [[3.0, 3.0, 3.0]], [[m.v_max, 0.4, m.v_max]])["energy"][0]
    assert slowed > straight
    prof = path_profile(m, [3.0, 3.0, 3.0], [m.v_max, 0.4, m.v_max])
    t, v, _ = prof.sample(6001)
    t1, t2 = prof.boundaries[0], prof.boundaries[1]
    assert v[(t > t1 + 1e-9) & (t < t2 - 1e-9)].max() <= 0.4 * (1 + 1e-6)
    energy, dist = prof.integrate(m, 200001)
    assert energy == pytest.approx(prof.energy_j, rel=1e-5) and dist == pytest.approx(9.0, rel=1e-5)


def test_grid_only_is_an_upper_bound_close_to_the_optimum():
    L, U = arc_line_arc(DEFAULT_ENERGY, 200, seed=9)
    full = path_free_time(DEFAULT_ENERGY, L, U)["energy"]
    grid = path_free_time(DEFAULT_ENERGY, L, U, newton_iters=0)["energy"]
    assert np.all(grid >= full * (1 - 1e-12))
    assert np.max(grid / full - 1) < 0.01


def test_a_start_from_the_grid_gives_the_same_result_as_one_call():
    """Newton started from a grid call's junction speeds is exactly the one-call result."""
    m = DEFAULT_ENERGY
    L, U = arc_line_arc(m, 300, seed=7)
    one = path_free_time(m, L, U)
    grid = path_free_time(m, L, U, newton_iters=0)
    two = path_free_time(m, L, U, start=grid["speeds"])
    assert np.array_equal(one["energy"], two["energy"]) and np.array_equal(one["duration"], two["duration"])
    assert np.all(one["energy"] <= grid["energy"] * (1 + 1e-12))  # Newton never makes it worse


def test_each_path_is_solved_on_its_own():
    """A path's result does not depend on the batch it is in (each path iterates by itself)."""
    m = DEFAULT_ENERGY
    L, U = arc_line_arc(m, 60, seed=8)
    together = path_free_time(m, L, U)
    for i in range(0, len(L), 7):
        alone = path_free_time(m, L[i:i + 1], U[i:i + 1])
        assert alone["energy"][0] == together["energy"][i] and alone["duration"][0] == together["duration"][i]
    pieces = together["pieces"]
    for i in range(len(L)):  # the junction speeds are those of the pieces reported
        speeds = [p[3] for p in pieces[i][:-1]]
        assert np.allclose(speeds, together["speeds"][i, :len(speeds)], rtol=0, atol=0)
