"""Closed-form energy-optimal profiles, checked against independent computations."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.optimize import minimize_scalar

from mes_bench.energy import DEFAULT_ENERGY, DEFAULT_MOTOR, DCMotorParams, EnergyModel
from mes_bench.energy.analytic import _G, _beta, _g, _phi, fixed_time_energy, line_energy, line_profile

MODELS = {
    "default": DEFAULT_ENERGY,
    "soft": EnergyModel(c1=1.0, c2=0.5, c3=1.0, c4=2.0, v_max=1.0),
    "no-c2": EnergyModel(c1=2.0, c2=0.0, c3=1.0, c4=2.0, v_max=0.8),
    "stiff": EnergyModel(c1=0.1, c2=3.0, c3=1.0, c4=1.0, v_max=5.0),
}


def qp_energy(model: EnergyModel, L: float, T: float, n: int | None = None) -> float:
    """Discretised convex QP: min sum c1 a^2 + c2 v^2 (+ c3 L + c4 T) over sampled speeds.

    The grid resolves the boundary layers of width ``1 / w``: ``n ~ 15 w T`` (300..3000).
    """
    import cvxpy as cp

    if n is None:
        n = int(np.clip(15 * math.sqrt(model.c2 / model.c1) * T, 300, 3000))

    dt = T / n
    v = cp.Variable(n + 1)
    a = (v[1:] - v[:-1]) / dt
    obj = model.c1 * cp.sum_squares(a) * dt + model.c2 * cp.sum_squares(v[1:-1]) * dt
    cons = [v[0] == 0, v[-1] == 0, v >= 0, v <= model.v_max, cp.sum(v) * dt == L]
    prob = cp.Problem(cp.Minimize(obj), cons)
    prob.solve(solver=cp.CLARABEL)
    return float(prob.value) + model.c3 * L + model.c4 * T


@pytest.mark.slow
@pytest.mark.parametrize("name", list(MODELS))
@pytest.mark.parametrize("L", [0.3, 2.0, 12.0])
def test_free_time_closed_form_matches_qp(name, L):
    model = MODELS[name]
    prof = line_profile(model, L)
    res = minimize_scalar(lambda T: qp_energy(model, L, T), method="bounded",
                          bounds=(0.5 * prof.duration_s, 2.0 * prof.duration_s), options={"xatol": 1e-4})
    assert res.fun == pytest.approx(prof.energy_j, rel=1e-4)
    assert res.x == pytest.approx(prof.duration_s, rel=2e-2)  # flat optimum: T is less sharp
    assert res.fun >= prof.energy_j * (1 - 1e-6)  # the closed form is the optimum


@pytest.mark.parametrize("name", ["default", "soft", "stiff"])
def test_fixed_time_formula_matches_qp_when_bound_inactive(name):
    model = MODELS[name]
    L, T = 0.5, 2.0  # slow enough that v stays under v_max
    assert qp_energy(model, L, T, n=600) == pytest.approx(float(fixed_time_energy(model, L, T)), rel=2e-5)


@pytest.mark.parametrize("name", list(MODELS))
@pytest.mark.parametrize("L", [0.05, 1.0, 25.0])
def test_sampled_profile_is_consistent(name, L):
    model = MODELS[name]
    prof = line_profile(model, L)
    t, v, a = prof.sample(20001)
    assert np.trapezoid(v, t) == pytest.approx(L, rel=1e-6)
    assert np.trapezoid(model.power_w(v, a), t) == pytest.approx(prof.energy_j, rel=1e-6)
    assert v[0] == pytest.approx(0, abs=1e-9) and v[-1] == pytest.approx(0, abs=1e-9)
    assert v.min() >= -1e-12 and v.max() <= model.v_max * (1 + 1e-9)
    assert v.max() == pytest.approx(prof.peak_speed, rel=1e-6)
    # free final time: the Hamiltonian vanishes, so a(0) = sqrt(c4 / c1)
    assert a[0] == pytest.approx(math.sqrt(model.c4 / model.c1), rel=1e-6)


def test_bound_activity_switches_at_ramp_length():
    model = MODELS["soft"]
    short, long_ = line_profile(model, 0.5), line_profile(model, 30.0)
    assert not short.bound_active and short.peak_speed < model.v_max
    assert long_.bound_active and long_.peak_speed == model.v_max
    # energy is continuous and increasing across the switch
    L = np.linspace(0.01, 30, 3000)
    E, T = line_energy(model, L)
    assert np.all(np.diff(E) > 0) and np.all(np.diff(T) > 0)
    Lr = long_.ramp_m  # the switch: just below, the unconstrained optimum peaks at v_max
    eps = 1e-7 * Lr
    below, above = line_profile(model, Lr - eps), line_profile(model, Lr + eps)
    assert not below.bound_active and above.bound_active
    assert below.peak_speed == pytest.approx(model.v_max, rel=1e-5)
    assert below.energy_j == pytest.approx(above.energy_j, rel=1e-6)
    assert below.duration_s == pytest.approx(above.duration_s, rel=1e-6)


def test_long_segments_cruise_at_the_bound():
    model = DEFAULT_ENERGY
    e1, e2 = line_energy(model, np.array([100.0, 101.0]))[0]
    per_metre = (model.c2 * model.v_max ** 2 + model.c3 * model.v_max + model.c4) / model.v_max
    assert e2 - e1 == pytest.approx(per_metre, rel=1e-9)


def test_zero_length_and_zero_c4():
    assert line_profile(DEFAULT_ENERGY, 0.0).energy_j == 0.0
    m = EnergyModel(c1=1.0, c2=0.5, c3=2.0, c4=0.0, v_max=1.0)
    p = line_profile(m, 3.0)
    assert p.energy_j == pytest.approx(6.0) and math.isinf(p.duration_s)
    with pytest.raises(ValueError, match="not attained"):
        p.sample()
    with pytest.raises(ValueError):
        line_energy(m, np.array([-1.0]))


@pytest.mark.parametrize("fn", [_phi, _g, _G, _beta])
def test_series_branches_are_continuous(fn):
    h = np.array([1e-2 * (1 - 1e-9), 1e-2 * (1 + 1e-9)])
    lo, hi = fn(h)
    assert lo == pytest.approx(hi, rel=1e-9)


@settings(max_examples=60, deadline=None)
@given(L=st.floats(1e-3, 200.0), c1=st.floats(0.01, 10), c2=st.floats(0.0, 10),
       c4=st.floats(0.05, 50), vmax=st.floats(0.1, 5))
def test_free_time_is_a_minimum_of_energy_over_duration(L, c1, c2, c4, vmax):
    """No duration does better: perturbing T of the unconstrained optimum costs energy."""
    model = EnergyModel(c1=c1, c2=c2, c3=1.0, c4=c4, v_max=vmax)
    prof = line_profile(model, L)
    assert math.isfinite(prof.energy_j) and prof.energy_j > 0
    if not prof.bound_active:
        T = prof.duration_s
        e = fixed_time_energy(model, L, np.array([0.98 * T, T, 1.02 * T]))
        assert e[1] <= e[0] and e[1] <= e[2]
        assert e[1] == pytest.approx(prof.energy_j, rel=1e-9)


def test_dc_motor_constants_reproduce_the_motor_power():
    """Integrate the motor's electrical power directly; compare with the c1..c4 model."""
    m = DEFAULT_MOTOR
    model = EnergyModel.from_dc_motor(m, v_max=2.0)
    T = 7.0
    t = np.linspace(0, T, 200001)
    v = 0.8 * np.sin(np.pi * t / T) ** 2 + 0.3 * np.sin(np.pi * t / T) ** 4 * np.cos(3 * t)  # rest to rest, v >= 0
    assert v.min() >= 0
    a = np.gradient(v, t)
    force = m.mass_kg * a + m.viscous_friction_ns_per_m * v + m.coulomb_friction_n
    current = force * m.wheel_radius_m / (m.n_motors * m.gear_ratio * m.torque_constant_nm_per_a)
    omega = m.gear_ratio * v / m.wheel_radius_m
    power = (m.n_motors * current ** 2 * m.armature_resistance_ohm
             + m.n_motors * m.torque_constant_nm_per_a * omega * current + m.idle_power_w)
    assert np.trapezoid(power, t) == pytest.approx(np.trapezoid(model.power_w(v, a), t), rel=1e-6)


def test_default_energy_is_the_documented_motor():
    assert DEFAULT_ENERGY == EnergyModel.from_dc_motor(DEFAULT_MOTOR, 1.2)
    assert DEFAULT_ENERGY.c1 > 0 and DEFAULT_ENERGY.v_max == 1.2


@pytest.mark.parametrize("kw", [dict(c1=0.0), dict(c2=-1.0), dict(v_max=0.0), dict(c4=float("nan"))])
def test_energy_model_rejects_bad_constants(kw):
    base = dict(c1=1.0, c2=1.0, c3=1.0, c4=1.0, v_max=1.0)
    with pytest.raises(ValueError):
        EnergyModel(**{**base, **kw})
    with pytest.raises(ValueError):
        EnergyModel.from_dc_motor(DCMotorParams(**{**DEFAULT_MOTOR.__dict__, "mass_kg": -1.0}), 1.0)


def test_newton_root_stops_at_rounding_noise_in_both_engines(monkeypatch):
    """``h coth h - 1 = q``: where ``g`` loses digits to cancellation (q ~ 1e-4 to 3e-2) the
    relative step test never holds; the root must still be found (residual at the noise
    floor) in a handful of steps, by the numpy reference and by the compiled kernel (the one the
    package runs) alike (the old loop ran all 100 steps there)."""
    from mes_bench.energy import analytic
    from tests import reference_energy as R

    q = np.logspace(-8, 3, 4001)
    calls = []
    real_g = R._g

    def counting_g(h):
        calls.append(1)
        return real_g(h)

    monkeypatch.setattr(R, "_g", counting_g)
    h = R._solve_h(q)
    monkeypatch.undo()
    assert len(calls) <= 30, f"{len(calls)} Newton steps"
    assert np.max(np.abs(R._g(h) - q) / q) < 1e-10
    hk = analytic._solve_h(q)
    assert np.max(np.abs(hk - h) / h) < 1e-10
    assert np.max(np.abs(_g(hk) - q) / q) < 1e-10


@pytest.mark.parametrize("name", [*MODELS, "no-c4"])
def test_compiled_line_energy_matches_the_numpy_closed_form(name):
    """The compiled free-time line optimum (``line_energy_only``, used by the planner and the
    segment bounds, and every array of ``line_energy``'s solution) against the numpy reference
    formulation over ten decades of lengths, both branches of the speed bound and the ``c4 = 0``
    infimum; 1e-11 relative (the two Newton loops stop at rounding noise, which reaches ~1e-12
    where ``h coth h - 1`` cancels)."""
    from mes_bench.energy import analytic
    from mes_bench.energy.analytic import line_energy_only
    from tests import reference_energy as R

    model = MODELS.get(name) or EnergyModel(c1=1.0, c2=0.5, c3=1.0, c4=0.0, v_max=1.0)
    L = np.concatenate([[0.0], np.logspace(-6, 4, 5001)])
    ref = R.line_energy(model, L)[0]
    got = line_energy_only(model, L)
    assert got.shape == ref.shape
    assert np.all(np.abs(got - ref) <= 1e-11 * np.maximum(ref, 1e-300))
    np.testing.assert_array_equal(line_energy(model, L)[0], got)
    mine, theirs = analytic._free_time(model, L), R._free_time(model, L)
    for field in ("duration_s", "peak_speed", "ramp_s", "ramp_m"):
        a, b = getattr(mine, field), getattr(theirs, field)
        finite = np.isfinite(b)
        assert np.array_equal(np.isfinite(a), finite), field
        assert np.all(np.abs(a[finite] - b[finite]) <= 1e-10 * np.maximum(np.abs(b[finite]), 1e-12)), field
    np.testing.assert_array_equal(mine.bound_active, theirs.bound_active)
    with pytest.raises(ValueError, match="finite"):
        line_energy_only(model, np.array([1.0, np.nan]))
