"""Closed forms for one primitive with boundary speeds: checks against independent computations."""

from __future__ import annotations

import numpy as np
import pytest

from mes_bench.energy import DEFAULT_ENERGY, EnergyModel
from mes_bench.energy.analytic import line_energy
from mes_bench.energy.engines import solve_line
from mes_bench.energy.piece import piece_fixed_time, piece_free_time, piece_profile

MODELS = {
    "default": DEFAULT_ENERGY,
    "soft": EnergyModel(c1=1.0, c2=0.5, c3=1.0, c4=2.0, v_max=1.0),
    "no-c2": EnergyModel(c1=2.0, c2=0.0, c3=1.0, c4=2.0, v_max=0.8),
    "stiff": EnergyModel(c1=0.1, c2=3.0, c3=1.0, c4=1.0, v_max=5.0),
}


def random_pieces(model, n, seed, short=False):
    rng = np.random.default_rng(seed)
    lo, hi = (0.005, 0.3) if short else (0.005, 25.0)
    L = np.exp(rng.uniform(np.log(lo), np.log(hi), n))
    u = rng.uniform(0.3, 1.0, n) * model.v_max
    return L, rng.uniform(0, 1, n) * u, rng.uniform(0, 1, n) * u, u


@pytest.mark.parametrize("name", list(MODELS))
def test_rest_to_rest_matches_the_rest_to_rest_closed_form(name):
    model = MODELS[name]
    L = np.geomspace(0.01, 80, 200)
    r = piece_free_time(model, L, 0.0, 0.0, model.v_max)
    E, T = line_energy(model, L)
    np.testing.assert_allclose(r["energy"], E, rtol=1e-9)
    np.testing.assert_allclose(r["duration"], T, rtol=1e-7)


@pytest.mark.slow
@pytest.mark.parametrize("name", list(MODELS))
@pytest.mark.parametrize("short", [False, True])
def test_free_time_is_the_best_over_every_fixed_duration(name, short):
    """A dense scan of fixed-T optima (their own closed forms) never beats the free-time answer."""
    model = MODELS[name]
    L, v0, vf, u = random_pieces(model, 60, seed=7 + short, short=short)
    free = piece_free_time(model, L, v0, vf, u)
    assert np.all(np.isfinite(free["energy"]))
    for i in range(len(L)):
        T = np.exp(np.linspace(np.log(L[i] / u[i] * 1.0001), np.log(L[i] / u[i] * 200 + 10), 1000))
        scan = piece_fixed_time(model, L[i], v0[i], vf[i], u[i], T)["energy"]
        assert np.min(scan) >= free["energy"][i] * (1 - 1e-6), (L[i], v0[i], vf[i], u[i])
        # and the free-time answer is itself a fixed-T optimum at its own duration
        at = piece_fixed_time(model, L[i], v0[i], vf[i], u[i], free["duration"][i])["energy"][0]
        assert at == pytest.approx(free["energy"][i], rel=1e-6)


@pytest.mark.parametrize("name", list(MODELS))
def test_profiles_integrate_to_their_energy_and_respect_the_bounds(name):
    model = MODELS[name]
    L, v0, vf, u = random_pieces(model, 25, seed=3)
    for i in range(len(L)):
        prof = piece_profile(model, L[i], v0[i], vf[i], u[i])
        energy, dist = prof.integrate(model, 200001)
        assert energy == pytest.approx(prof.energy_j, rel=2e-5)
        assert dist == pytest.approx(L[i], rel=2e-5)
        t, v, _ = prof.sample(4001)
        assert v[0] == pytest.approx(v0[i], abs=1e-6) and v[-1] == pytest.approx(vf[i], abs=1e-6)
        assert v.min() >= -1e-7 and v.max() <= u[i] * (1 + 1e-6)


@pytest.mark.parametrize("name", list(MODELS))
def test_end_accelerations_are_the_energy_gradient(name):
    """dE/dv0 = -2 c1 a(0) and dE/dvf = 2 c1 a(T): the costate of the speed."""
    model = MODELS[name]
    L, v0, vf, u = random_pieces(model, 400, seed=11)
    v0, vf = np.clip(v0, 0.02 * u, 0.98 * u), np.clip(vf, 0.02 * u, 0.98 * u)
    r = piece_free_time(model, L, v0, vf, u)
    d = 1e-6
    g0 = (piece_free_time(model, L, v0 + d, vf, u)["energy"] - piece_free_time(model, L, v0 - d, vf, u)["energy"]) / (2 * d)
    gf = (piece_free_time(model, L, v0, vf + d, u)["energy"] - piece_free_time(model, L, v0, vf - d, u)["energy"]) / (2 * d)
    exact = ~r["fixed"]
    np.testing.assert_allclose(-2 * model.c1 * r["a0"][exact], g0[exact], rtol=1e-5, atol=1e-5)
    np.testing.assert_allclose(2 * model.c1 * r["aT"][exact], gf[exact], rtol=1e-5, atol=1e-5)


def test_infeasible_requests():
    m = DEFAULT_ENERGY
    assert np.isinf(piece_free_time(m, 1.0, 0.9, 0.0, 0.5)["energy"][0])     # enters above its bound
    assert np.isinf(piece_fixed_time(m, 1.0, 0.0, 0.0, 0.5, 1.9)["energy"][0])  # T < L / u
    assert piece_free_time(m, 0.0, 0.4, 0.4, 0.5)["energy"][0] == 0.0
    assert np.isinf(piece_free_time(m, 0.0, 0.4, 0.1, 0.5)["energy"][0])    # no length to change speed
    with pytest.raises(ValueError):
        piece_profile(m, 1.0, 0.9, 0.0, 0.5)
    with pytest.raises(ValueError):
        piece_free_time(m, -1.0, 0.0, 0.0, 1.0)


def test_solve_line_api():
    m = DEFAULT_ENERGY
    free = solve_line(m, 4.0)
    fixed = solve_line(m, 4.0, duration_s=free.duration_s * 1.5)
    assert fixed.energy_j > free.energy_j and fixed.duration_s == pytest.approx(free.duration_s * 1.5)
    moving = solve_line(m, 4.0, v0=0.5, vf=0.5)
    assert moving.energy_j < free.energy_j  # starting and ending in motion saves the ramps
    with pytest.raises(ValueError, match="unknown energy engine"):
        solve_line(m, 1.0, engine="nope")


@pytest.mark.parametrize("name", list(MODELS))
def test_compiled_free_time_agrees_with_the_numpy_fixed_time_closed_form(name, monkeypatch):
    """The compiled free-time optimum, re-priced at its own duration by the numpy fixed-time code.

    The two share no code: the kernel solves ``H(T) = 0`` in scalar compiled code, the
    fixed-time path is the numpy extremal (or ramps). At the free optimum the energies
    agree and, where the bound is not active, the Hamiltonian ``dE/dT`` is zero.
    """
    from mes_bench.energy import piece
    from tests import reference_energy as R

    # the fixed-time path on the numpy reference's closed forms: nothing shared with the kernels
    monkeypatch.setattr(piece, "_extremal", R._extremal)
    monkeypatch.setattr(piece, "_extremal_range", R._extremal_range)
    monkeypatch.setattr(piece, "_ramp", R._ramp)
    _extremal = R._extremal
    model = MODELS[name]
    L, v0, vf, u = random_pieces(model, 3000, seed=5)
    r = piece_free_time(model, L, v0, vf, u)
    ok = np.isfinite(r["energy"])
    assert ok.mean() > 0.99
    fixed = piece_fixed_time(model, L, v0, vf, u, np.where(ok, r["duration"], 1.0))
    # pieces kept from reversing are priced at a duration where E(T) is not stationary, by
    # the short-piece (anchored) closed form, whose 2 x 2 determinant cancels: there the
    # two implementations' round-off differs by up to a few 1e-12 (observed 2.5e-12)
    tight = ok & ~r["fixed"]
    np.testing.assert_allclose(fixed["energy"][tight], r["energy"][tight], rtol=1e-12)
    np.testing.assert_allclose(fixed["energy"][r["fixed"]], r["energy"][r["fixed"]], rtol=1e-10)
    free = ok & ~r["bound"] & ~r["fixed"]
    H = _extremal(model, L[free], v0[free], vf[free], r["duration"][free])["H"]
    assert np.all(np.abs(H) <= 1e-8 * (model.c4 + model.c1 * (r["a0"][free] ** 2)))
