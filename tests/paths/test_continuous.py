"""The continuous planner: Dubins words over radii, priced by optimal velocity profiles."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from mes_bench.energy import DEFAULT_ENERGY
from mes_bench.energy.analytic import line_energy, line_profile
from mes_bench.energy.path import arc_speed_bound, path_free_time
from mes_bench.paths import ContinuousPlanner, Pose
from mes_bench.paths.continuous import WORDS, dubins_words, word_pieces
from mes_bench.paths.dubins import dubins_length

PLANNER = ContinuousPlanner(DEFAULT_ENERGY, 0.5, 1.0)
angles = st.floats(-math.pi, math.pi)
coords = st.floats(-15, 15)


@settings(max_examples=150, deadline=None)
@given(x=coords, y=coords, th=angles, gx=coords, gy=coords, gth=angles, r=st.floats(0.3, 3.0))
def test_every_word_ends_at_the_goal_pose(x, y, th, gx, gy, gth, r):
    W = dubins_words(np.array([[x, y, th]]), np.array([[gx, gy, gth]]), r)[0]
    assert np.isfinite(W[:4]).sum() >= 6  # LSL and RSR always exist
    for k, word in enumerate(WORDS):
        if np.any(np.isnan(W[k])):
            continue
        pieces = word_pieces(Pose(x, y, th), word, r, W[k])
        end = pieces[-1].end if pieces else Pose(x, y, th)
        assert math.hypot(end.x - gx, end.y - gy) < 1e-7
        assert abs(math.remainder(end.theta - gth, 2 * math.pi)) < 1e-7


def test_shortest_word_is_the_dubins_distance():
    """Both consumers of the one set of word formulas agree: the lattice's guarded length is the shortest word."""
    rng = np.random.default_rng(11)
    n = 5000
    for r in (0.3, 0.5, 2.0):
        S = np.column_stack([rng.uniform(-8, 8, (n, 2)), rng.uniform(-math.pi, math.pi, n)])
        goal = (rng.uniform(-8, 8), rng.uniform(-8, 8), rng.uniform(-math.pi, math.pi))
        shortest = np.nanmin(dubins_words(S, np.tile(goal, (n, 1)), r).sum(axis=2), axis=1) * r
        length = dubins_length(S[:, 0], S[:, 1], S[:, 2], goal, r)
        assert np.all(length <= shortest + 1e-12)  # guarded: round-off only shortens
        np.testing.assert_allclose(length, shortest, rtol=0, atol=1e-9)
    from mes_bench.paths import lattice

    assert lattice.dubins_length is dubins_length  # still importable from the lattice module


def test_straight_ahead_is_the_closed_form_line():
    plan = PLANNER.plan(Pose(1, 2, 0.5), Pose(1 + 6 * math.cos(0.5), 2 + 6 * math.sin(0.5), 0.5))
    assert len(plan.pieces) == 1 and type(plan.pieces[0]).__name__ == "Line"
    assert plan.energy_j == pytest.approx(line_profile(DEFAULT_ENERGY, 6.0).energy_j, rel=1e-9)


def random_segments(n, seed):
    rng = np.random.default_rng(seed)
    S = np.column_stack([rng.uniform(0, 20, n), rng.uniform(0, 20, n), rng.uniform(-math.pi, math.pi, n)])
    G = np.column_stack([rng.uniform(0, 20, n), rng.uniform(0, 20, n), rng.uniform(-math.pi, math.pi, n)])
    return S, G


def test_plan_matches_batch_and_reaches_the_goal():
    S, G = random_segments(30, 1)
    energy, length, duration = PLANNER.batch(S, G)
    for i in range(len(S)):
        plan = PLANNER.plan(Pose(*S[i]), Pose(*G[i]))
        assert plan.energy_j == pytest.approx(energy[i], rel=1e-9)
        assert plan.length_m == pytest.approx(length[i], rel=1e-9)
        end = plan.arrival
        assert math.hypot(end.x - G[i, 0], end.y - G[i, 1]) < 1e-7
        assert abs(math.remainder(end.theta - G[i, 2], 2 * math.pi)) < 1e-7
        t, v, a = plan.profile.sample(2001)
        assert v[0] == pytest.approx(0, abs=1e-9) and v[-1] == pytest.approx(0, abs=1e-6)


def test_the_winner_is_the_cheapest_candidate():
    """Against pricing every (radius, word) candidate in full, without any pruning."""
    S, G = random_segments(40, 2)
    energy, _, _ = PLANNER.batch(S, G)
    best = np.full(len(S), np.inf)
    for R in PLANNER.radii:
        W = dubins_words(S, G, R) * R
        ua = float(arc_speed_bound(R, DEFAULT_ENERGY.v_max, 1.0))
        for k, word in enumerate(WORDS):
            ok = np.all(np.isfinite(W[:, k]), axis=1)
            U = np.array([[DEFAULT_ENERGY.v_max if c == "S" else ua for c in word]] * ok.sum())
            e = path_free_time(DEFAULT_ENERGY, W[ok, k], U)["energy"]
            best[ok] = np.minimum(best[ok], e)
    np.testing.assert_allclose(energy, best, rtol=1e-9)
    # and never below the straight-line relaxation over the Euclidean distance
    lb, _ = line_energy(DEFAULT_ENERGY, np.hypot(*(G[:, :2] - S[:, :2]).T))
    assert np.all(energy >= lb * (1 - 1e-12))


def _reference():
    from tests.reference_continuous import REFERENCE

    return np.load(REFERENCE)


def test_energies_match_the_reference_on_random_segments():
    """Within 1e-12 of the energies the numpy-only code (before the compiled kernels) returned."""
    from tests.reference_continuous import random_batch

    ref = _reference()
    key, energy = random_batch()
    assert key == str(ref["random/sha256"]), "the random segments changed: regenerate the reference"
    np.testing.assert_allclose(energy, ref["random/energy"], rtol=1e-12, atol=0)


@pytest.mark.slow
def test_energies_match_the_reference_on_every_table_of_instances():
    """Every ``batch`` call of every action table the reference holds, against it."""
    from tests.reference_continuous import table_batches

    ref = _reference()
    names = sorted({k.split("/", 1)[1].rsplit("/", 1)[0] for k in ref.files if k.startswith("table/")})
    got = table_batches(set(names))
    # instances added since the reference was computed are not compared (the numpy code is
    # gone); every instance and group it holds must still be there
    assert sorted(got) == names, "instances or groups of the reference changed: regenerate it"
    for name in names:
        inputs, energy = got[name]
        stored = ref[f"table/{name}/inputs"]
        assert inputs.shape == stored.shape, f"{name}: the segments changed: regenerate the reference"
        # float32 storage: the poses agree to its precision, not bit for bit (CPUs differ in the last bit)
        assert np.allclose(inputs, stored, rtol=1e-6, atol=1e-5), f"{name}: the segments changed: regenerate the reference"
        np.testing.assert_allclose(energy, ref[f"table/{name}/energy"], rtol=1e-12, atol=0, err_msg=name)


def test_bad_parameters():
    with pytest.raises(ValueError):
        ContinuousPlanner(DEFAULT_ENERGY, 0.0, 1.0)
    with pytest.raises(ValueError):
        ContinuousPlanner(DEFAULT_ENERGY, 0.5, 1.0, radii=[0.2])
    with pytest.raises(ValueError, match="engine"):
        ContinuousPlanner(DEFAULT_ENERGY, 0.5, 1.0, engine="nope")
