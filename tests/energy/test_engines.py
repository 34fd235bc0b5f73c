"""The numerical energy engines (CasADi/Ipopt, cvxpy QP) against the closed forms.

Both numerical engines optimise over piecewise-linear speeds with every term integrated
exactly, so each returns the energy of a feasible profile of the continuous problem: it
can never be below the true optimum. Every comparison therefore checks two things: the
closed form is not beaten (it is the optimum, up to solver tolerance) and the numerical
engine comes within the stated tolerance above it (it converged, and the closed form is
not too low).
"""

from __future__ import annotations

import math
import subprocess
import sys

import numpy as np
import pytest

from mes_bench.energy import DEFAULT_ENERGY, EnergyModel
from mes_bench.energy.casadi_engine import solve_path_casadi
from mes_bench.energy.convex import line_qp
from mes_bench.energy.analytic import line_energy
from mes_bench.energy.engines import ENGINES, solve, solve_line
from mes_bench.energy.path import arc_speed_bound, path_free_time, path_profile
from mes_bench.energy.piece import piece_profile
from tests.helpers import REPO

MODELS = {
    "default": DEFAULT_ENERGY,
    "soft": EnergyModel(c1=1.0, c2=0.5, c3=1.0, c4=2.0, v_max=1.0),
    "no-c2": EnergyModel(c1=2.0, c2=0.0, c3=1.0, c4=2.0, v_max=0.8),
    "stiff": EnergyModel(c1=0.1, c2=3.0, c3=1.0, c4=1.0, v_max=5.0),
}
LENGTHS = [0.05, 0.5, 3.0, 30.0]
ENDS = {"rest": (0.0, 0.0), "moving": (0.5, 0.2)}  # v0, vf as fractions of v_max
TIMES = ["free", "fast", "slow"]

# Solver tolerance below the closed form: a numerical optimum may sit this far under the
# exact one only through constraint violations of order Ipopt's / Clarabel's tolerances.
SOLVER_SLACK = 1e-6


def natural_speed(model: EnergyModel) -> float:
    """``min(v_max, sqrt(c4 / c2))``: the constant speed of least energy per metre, capped."""
    return min(model.v_max, math.sqrt(model.c4 / model.c2)) if model.c2 > 0 else model.v_max


def line_case(name: str, L: float, ends: str, timing: str):
    """Model, boundary speeds and duration (``None``: free) of one line case.

    ``fast`` is halfway between ``L / v_max`` and the free optimum's duration, or only 10%
    above ``L / v_max`` if that is sooner (the bound is then often active); ``slow`` is
    1.3 times the free optimum's duration.
    """
    model = MODELS[name]
    v0, vf = (f * model.v_max for f in ENDS[ends])
    if timing == "free":
        return model, v0, vf, None
    T_free = solve_line(model, L, v0=v0, vf=vf).duration_s
    if timing == "fast":
        return model, v0, vf, L / model.v_max + min(0.1 * L / model.v_max, 0.5 * (T_free - L / model.v_max))
    return model, v0, vf, 1.3 * T_free


def assert_close_above(numerical: float, exact: float, rel: float) -> None:
    """``exact <= numerical <= exact (1 + rel)``, with :data:`SOLVER_SLACK` below."""
    assert numerical >= exact * (1 - SOLVER_SLACK), f"numerical {numerical!r} beats the optimum {exact!r}"
    assert numerical <= exact * (1 + rel), f"numerical {numerical!r} vs exact {exact!r}: {numerical / exact - 1:.3g}"


LINE_CASES = [(n, L, e, t) for n in MODELS for L in LENGTHS for e in ENDS for t in TIMES]


def test_line_cases_cover_both_bound_regimes():
    """Every model is exercised with the speed bound active and inactive."""
    for name in MODELS:
        active = set()
        for _, L, ends, timing in (c for c in LINE_CASES if c[0] == name):
            model, v0, vf, T = line_case(name, L, ends, timing)
            prof = solve_line(model, L, duration_s=T, v0=v0, vf=vf)
            active.add(bool(prof.peak_speed >= model.v_max * (1 - 1e-9)))
        assert active == {True, False}, name


# Observed over this grid: CasADi 4e-8..7.7e-5 above the closed form (free time at most
# 5.7e-5), the QP 2.5e-9..8.4e-5 above it (free time at most 1.9e-5); neither ever below.
@pytest.mark.slow
@pytest.mark.parametrize("name, L, ends, timing", LINE_CASES, ids=[f"{n}-{L}m-{e}-{t}" for n, L, e, t in LINE_CASES])
def test_line_closed_form_matches_casadi_and_qp(name, L, ends, timing):
    model, v0, vf, T = line_case(name, L, ends, timing)
    exact = solve_line(model, L, duration_s=T, v0=v0, vf=vf)
    casadi = solve_line(model, L, duration_s=T, v0=v0, vf=vf, engine="casadi")
    qp = solve_line(model, L, duration_s=T, v0=v0, vf=vf, engine="cvxpy")
    assert_close_above(casadi.energy_j, exact.energy_j, 1e-3)
    assert_close_above(qp.energy_j, exact.energy_j, 1e-3)
    for prof in (casadi, qp):
        assert prof.v[0] == pytest.approx(v0, abs=1e-8) and prof.v[-1] == pytest.approx(vf, abs=1e-8)
        assert prof.duration_s == pytest.approx(exact.duration_s, rel=1e-2 if T is None else 1e-9)


def test_qp_fixed_time_without_idle_power():
    """``c4 = 0`` has no free-time optimum, but fixed-time problems are ordinary."""
    model = EnergyModel(c1=1.0, c2=0.5, c3=2.0, c4=0.0, v_max=1.0)
    exact = solve_line(model, 3.0, duration_s=6.0, v0=0.3)
    assert_close_above(solve_line(model, 3.0, duration_s=6.0, v0=0.3, engine="cvxpy").energy_j, exact.energy_j, 1e-3)
    assert_close_above(solve_line(model, 3.0, duration_s=6.0, v0=0.3, engine="casadi").energy_j, exact.energy_j, 1e-3)


def test_stop_and_go_casadi_agrees_with_qp():
    """A short line entered fast with a long fixed time: the speed falls to 0 and waits.

    The closed forms (one extremal, or ramps and a cruise at the bound) have no profile
    touching ``v = 0`` mid-piece, so here the two numerical engines check each other.
    """
    model = DEFAULT_ENERGY
    L, v0, vf = 0.05, 0.6, 0.24
    T = 3.0 * solve_line(model, L, v0=v0, vf=vf).duration_s
    casadi = solve_path_casadi(model, [L], [model.v_max], duration_s=T, v0=v0, vf=vf)
    qp = line_qp(model, L, duration_s=T, v0=v0, vf=vf)
    assert casadi.energy_j == pytest.approx(qp.energy_j, rel=1e-3)  # observed 5e-5
    assert casadi.v.min() < 1e-3 * v0 and qp.v.min() < 1e-3 * v0  # it does stop


def random_path(model: EnergyModel, kinds: str, rng: np.random.Generator):
    """Lengths and bounds of a path of arcs (``a``) and lines (``l``).

    Arc radii 0.3..1.5 m with a lateral-acceleration limit that puts every arc bound at
    0.39..0.87 of the model's natural speed (so the arcs slow the robot down); arcs
    0.2..3 m long, lines 0.3..15 m.
    """
    a_lat = 0.5 * natural_speed(model) ** 2  # m/s^2, for radii in metres
    lengths, bounds = [], []
    for kind in kinds:
        if kind == "a":
            lengths.append(rng.uniform(0.2, 3.0))
            bounds.append(float(arc_speed_bound(rng.uniform(0.3, 1.5), model.v_max, a_lat)))
        else:
            lengths.append(rng.uniform(0.3, 15.0))
            bounds.append(model.v_max)
    return lengths, bounds


PATH_KINDS = ["ala", "ala", "a", "la", "al", "lala"]
PATH_CASES = [(n, k, seed) for n in MODELS for seed, k in enumerate(PATH_KINDS)]


# Observed: CasADi 2.7e-6..4.2e-5 above path_profile on these paths (a sweep of 200 random
# paths of 1..5 pieces: at most 6.7e-5, never below); junction speeds agree within
# 1.1e-5 v_max, piece end times within 6.7e-5 of the duration.
@pytest.mark.parametrize("name, kinds, seed", PATH_CASES, ids=[f"{n}-{k}-{s}" for n, k, s in PATH_CASES])
def test_casadi_matches_path_profile(name, kinds, seed):
    model = MODELS[name]
    lengths, bounds = random_path(model, kinds, np.random.default_rng(seed))
    exact = path_profile(model, lengths, bounds)
    casadi = solve_path_casadi(model, lengths, bounds)
    assert_close_above(casadi.energy_j, exact.energy_j, 5e-3)
    assert casadi.duration_s == pytest.approx(exact.duration_s, rel=1e-2)
    # no piece is merged or dropped by path_profile here, so piece by piece:
    np.testing.assert_allclose(casadi.boundaries, exact.boundaries, rtol=0, atol=1e-3 * exact.duration_s)
    junctions = [p[3] for p in path_free_time(model, [lengths], [bounds])["pieces"][0][:-1]]
    at = np.searchsorted(casadi.t, casadi.boundaries[:-1])
    np.testing.assert_allclose(casadi.v[at], junctions, rtol=0, atol=1e-3 * model.v_max)


@pytest.mark.parametrize("name", list(MODELS))
def test_casadi_respects_bounds_and_lengths(name):
    model = MODELS[name]
    lengths, bounds = random_path(model, "alal", np.random.default_rng(7))
    lengths.insert(2, 0.0)  # a zero-length piece: dropped, its end time repeats
    bounds.insert(2, 0.1 * model.v_max)
    prof = solve_path_casadi(model, lengths, bounds, intervals=40, v0=0.0, vf=0.5 * bounds[-1])
    assert len(prof.boundaries) == len(lengths) and prof.boundaries[1] == prof.boundaries[2]
    assert prof.boundaries[-1] == pytest.approx(prof.duration_s) and np.all(np.diff(prof.boundaries) >= 0)
    assert len(prof.t) == 40 * 4 + 1 and np.all(np.diff(prof.t) > 0)
    assert prof.v[0] == pytest.approx(0.0, abs=1e-9) and prof.v[-1] == pytest.approx(0.5 * bounds[-1], abs=1e-9)
    starts = (0.0, *prof.boundaries[:-1])
    for L, u, t0, t1 in zip(lengths, bounds, starts, prof.boundaries):
        if L == 0:
            continue
        on = (prof.t >= t0 - 1e-12) & (prof.t <= t1 + 1e-12)
        assert np.all(prof.v[on] >= -1e-7 * u) and np.all(prof.v[on] <= u * (1 + 1e-7))
        # v is piecewise linear on the grid, so the trapezoid rule is its exact integral
        assert np.trapezoid(prof.v[on], prof.t[on]) == pytest.approx(L, rel=1e-7)
    energy, distance = prof.integrate(model)
    assert distance == pytest.approx(sum(lengths), rel=1e-6)
    assert energy == pytest.approx(prof.energy_j, rel=2e-3)  # nodal accelerations are interval means


@pytest.mark.parametrize("name", ["default", "stiff"])
def test_casadi_fixed_total_time_on_a_path(name):
    """At the free optimum's duration the fixed-time path optimum is the free one; later costs more."""
    model = MODELS[name]
    lengths, bounds = random_path(model, "ala", np.random.default_rng(11))
    exact = path_profile(model, lengths, bounds)
    at_free = solve_path_casadi(model, lengths, bounds, duration_s=exact.duration_s)
    slower = solve_path_casadi(model, lengths, bounds, duration_s=1.5 * exact.duration_s)
    assert at_free.duration_s == pytest.approx(exact.duration_s, rel=1e-9)
    assert_close_above(at_free.energy_j, exact.energy_j, 5e-3)
    assert slower.energy_j > at_free.energy_j * (1 + 1e-3)


def test_casadi_is_silent(capfd):
    solve_path_casadi(DEFAULT_ENERGY, [1.0, 4.0], [0.5, 1.2])
    with pytest.raises(ValueError):  # silent when Ipopt fails, too
        solve_path_casadi(DEFAULT_ENERGY, [1.0], [1.2], intervals=2, duration_s=1.25)
    out, err = capfd.readouterr()
    assert out == "" and err == ""


def test_engines_reject_what_has_no_optimum():
    no_idle = EnergyModel(c1=1.0, c2=0.5, c3=1.0, c4=0.0, v_max=1.0)
    with pytest.raises(ValueError, match="c4 = 0"):
        solve_path_casadi(no_idle, [2.0], [1.0])
    with pytest.raises(ValueError, match="c4 = 0"):
        line_qp(no_idle, 2.0)
    model = DEFAULT_ENERGY
    for T in (1.0, 5.0 / model.v_max):  # not above L / u
        with pytest.raises(ValueError, match="infeasible"):
            solve_path_casadi(model, [5.0], [model.v_max], duration_s=T)
        with pytest.raises(ValueError, match="infeasible"):
            line_qp(model, 5.0, duration_s=T)
    with pytest.raises(ValueError, match="exceed"):
        solve_path_casadi(model, [1.0, 1.0], [1.2, 0.5], vf=0.8)
    with pytest.raises(ValueError, match="exceed"):
        line_qp(model, 1.0, v0=2.0)
    # two intervals from rest to rest cover at most u T / 2: Ipopt finds the grid infeasible
    with pytest.raises(ValueError, match="Ipopt did not converge"):
        solve_path_casadi(model, [1.0], [model.v_max], intervals=2, duration_s=1.5 / model.v_max)


def test_zero_length_paths():
    prof = solve_path_casadi(DEFAULT_ENERGY, [0.0, 0.0], [1.2, 0.5])
    assert prof.energy_j == 0.0 and prof.duration_s == 0.0 and prof.boundaries == (0.0, 0.0)
    with pytest.raises(ValueError, match="zero length"):
        solve_path_casadi(DEFAULT_ENERGY, [0.0], [1.2], v0=0.3)


# -- the engine table and its dispatch ------------------------------------------------------


def test_dispatch_calls_the_engine_the_table_names():
    model = DEFAULT_ENERGY
    path = ([0.4, 3.0, 0.6], [0.7, model.v_max, 0.7])
    assert solve(model, *path).energy_j == path_profile(model, *path).energy_j
    assert solve_line(model, 2.0).energy_j == line_energy(model, 2.0)[0][0]
    assert solve_line(model, 2.0, v0=0.3, engine="analytic").energy_j == piece_profile(model, 2.0, 0.3, 0.0,
                                                                                        model.v_max).energy_j
    assert solve_line(model, 2.0, engine="cvxpy").energy_j == line_qp(model, 2.0).energy_j
    assert solve(model, *path, engine="casadi").energy_j == solve_path_casadi(model, *path).energy_j


@pytest.mark.parametrize("engine, pieces, kw, message", [
    ("analytic", 3, {"duration_s": 20.0}, "free time only; not with a fixed duration"),
    ("analytic", 2, {"v0": 0.3}, "not with non-zero boundary speeds"),
    ("cvxpy", 2, {}, "one straight piece, not 2"),
    ("nope", 1, {}, "unknown energy engine 'nope'; known: analytic, casadi, cvxpy"),
])
def test_dispatch_refuses_what_the_table_does_not_support(engine, pieces, kw, message):
    with pytest.raises(ValueError, match=message):
        solve(DEFAULT_ENERGY, [1.0] * pieces, [1.0] * pieces, engine=engine, **kw)
    if engine in ENGINES:  # and the table says so
        eng = ENGINES[engine]
        assert eng.refusal(pieces, kw.get("duration_s"), kw.get("v0", 0.0), 0.0) is not None
        assert eng.refusal(1, None, 0.0, 0.0) is None  # one piece rest to rest: every engine


def test_planners_read_the_engine_table():
    from mes_bench.paths import ENGINES as PLANNER_ENGINES
    from mes_bench.paths import PLANNERS, make_planner
    from tests.helpers import make_instance

    assert PLANNER_ENGINES == tuple(n for n, e in ENGINES.items() if e.many_pieces is not None)
    assert "cvxpy" not in PLANNER_ENGINES  # one piece only: cannot price a segment
    inst = make_instance(2, 3, 2, 0)
    for name in PLANNERS:
        for engine in ENGINES:
            if engine in PLANNER_ENGINES and (name == "continuous" or engine == "analytic"):
                planner = make_planner(name, inst, engine)
                assert engine in planner.engines and set(planner.engines) <= set(PLANNER_ENGINES)
            else:
                with pytest.raises(ValueError, match=engine):
                    make_planner(name, inst, engine)


def test_the_model_is_plain_data_and_heavy_solvers_load_lazily():
    """``energy.model`` imports no engine; planners and engines load CasADi, cvxpy and numba only to solve."""
    code = ("import sys, mes_bench.energy.model; "
            "assert not [m for m in sys.modules if m.startswith('mes_bench.energy.') and m != 'mes_bench.energy.model'], "
            "sorted(m for m in sys.modules if m.startswith('mes_bench')); "
            "import mes_bench.paths, mes_bench.energy.engines; "
            "heavy = [m for m in ('casadi', 'cvxpy', 'numba') if m in sys.modules]; assert not heavy, heavy")
    subprocess.run([sys.executable, "-c", code], check=True, cwd=REPO)
