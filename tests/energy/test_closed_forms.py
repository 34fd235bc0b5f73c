"""The compiled closed forms (the package's one implementation, :mod:`mes_bench.energy._kernels`)
through their numpy entry points, against the independent numpy reference
(``tests/reference_energy.py``), to round-off."""

from __future__ import annotations

import numpy as np
import pytest

from mes_bench.energy import DEFAULT_ENERGY, EnergyModel, analytic, piece, profile
from tests import reference_energy as R

MODELS = {"default": DEFAULT_ENERGY, "parabolic": EnergyModel(c1=2.0, c2=0.0, c3=1.0, c4=3.0, v_max=1.5),
          "stiff": EnergyModel(c1=0.05, c2=8.0, c3=0.5, c4=1.0, v_max=0.8)}


def close(a, b, rtol):
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    assert a.shape == b.shape
    both = np.isfinite(a) & np.isfinite(b)
    assert np.array_equal(np.isnan(a), np.isnan(b)) and np.array_equal(np.isinf(a), np.isinf(b))
    assert np.all(np.abs(a[both] - b[both]) <= rtol * np.maximum(np.abs(b[both]), 1.0))


@pytest.mark.parametrize("name", ["sinhc", "coshc2", "sinhc3", "acosh1p_over_sqrt2y", "artanh_over_x"])
def test_series_guarded_functions_equal_the_reference(name):
    x = np.concatenate([[0.0, 0.0], np.logspace(-8, 1.2, 3000), -np.logspace(-8, 1.2, 298)])
    if name == "acosh1p_over_sqrt2y":
        x = np.abs(x)
    if name == "artanh_over_x":
        x = np.clip(x, -0.999, 0.999)
    got, ref = getattr(profile, name)(x.reshape(3, -1)), getattr(R, name)(x).reshape(3, -1)
    # just above the series cut-off (|x| = 1e-2) the exact forms cancel ((cosh x - 1) / x^2 loses
    # about eps / x^2 = 2e-12): there the two libms' round-off differs by up to a few 1e-12
    close(got, ref, 1e-10)
    assert getattr(profile, name)(0.0).shape == ()  # shaped like the input


@pytest.mark.parametrize("name", ["_phi", "_g", "_g_prime", "_G", "_beta"])
def test_the_line_closed_forms_equal_the_reference(name):
    h = np.concatenate([[0.0], np.logspace(-8, 2.5, 3000)])
    close(getattr(analytic, name)(h), getattr(R, name)(h), 1e-10)  # cancellation near h = 1e-2, as above


def test_basis_and_the_phase_evaluations_equal_the_reference():
    rng = np.random.default_rng(3)
    for w in (0.0, 0.3, 2.0, 9.0):
        t = rng.uniform(0.0, 6.0, 500)
        for got, ref in zip(profile.basis(w, t), R.basis(w, t)):
            close(got, ref, 1e-11)
        v0, B, C = rng.normal(size=(3, 500))
        for got, ref in zip(profile.anchored_eval(w, v0, B, C, t), R.anchored_eval(w, v0, B, C, t)):
            close(got, ref, 1e-10)
        if w > 0:
            K, P, Q = rng.normal(size=(3, 500))
            T = rng.uniform(1.0, 8.0, 500)
            tt = T * rng.uniform(0, 1, 500)
            for got, ref in zip(profile.symmetric_eval(w, K, P, Q, T, tt), R.symmetric_eval(w, K, P, Q, T, tt)):
                close(got, ref, 1e-11)


@pytest.mark.parametrize("name", list(MODELS))
def test_extremals_ranges_and_ramps_equal_the_reference(name):
    model = MODELS[name]
    rng = np.random.default_rng(11)
    n = 4000
    L = rng.uniform(0.05, 8.0, n)
    v0, vf = rng.uniform(0, model.v_max, (2, n))
    T = L / model.v_max * rng.uniform(1.05, 6.0, n)
    mine, ref = piece._extremal(model, L, v0, vf, T), R._extremal(model, L, v0, vf, T)
    assert np.array_equal(mine["form"], ref["form"])
    for key in ("p0", "p1", "p2", "E", "a0", "aT", "K"):
        close(mine[key], ref[key], 1e-8)
    close(mine["H"], ref["H"], 1e-7)
    for got, want in zip(piece._extremal_range(mine), R._extremal_range(ref)):
        close(got, want, 1e-8)
    u = np.full(n, model.v_max)
    h = rng.uniform(-3.0, 0.0, n) + model.c4 - model.c2 * model.v_max ** 2
    got, want = piece._ramp(model, v0, u, h), R._ramp(model, v0, u, h)
    assert np.array_equal(got[4], want[4])
    for a, b in zip(got[:4], want[:4]):
        close(np.where(want[4], a, 0.0), np.where(want[4], b, 0.0), 1e-9)


def test_fixed_time_energy_and_the_newton_root_equal_the_reference():
    L = np.logspace(-3, 2, 400)
    T = L * 3.0
    close(analytic.fixed_time_energy(DEFAULT_ENERGY, L, T), R.fixed_time_energy(DEFAULT_ENERGY, L, T), 1e-10)
    q = np.concatenate([[0.0, -1.0], np.logspace(-8, 3, 500)])
    with np.errstate(invalid="ignore"):  # the reference's start point takes sqrt(3 q) before masking q <= 0
        ref = R._solve_h(q)
    close(analytic._solve_h(q), ref, 1e-10)
