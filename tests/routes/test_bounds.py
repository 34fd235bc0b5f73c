"""Admissibility of the segment and pair bounds: never above the planners' energies."""

from __future__ import annotations

import math

import numpy as np
import pytest

from mes_bench.actions import build_action_table
from mes_bench.energy.analytic import line_energy
from mes_bench.energy.model import DEFAULT_ENERGY
from mes_bench.paths import make_planner
from mes_bench.paths.continuous import ContinuousPlanner
from mes_bench.paths.lattice import LatticePlanner
from mes_bench.paths.turn_line import TurnLinePlanner
from mes_bench.routes import RouteOracle
from mes_bench.routes.bounds import GRID_STEP, SegmentBounds, resolve_mode
from tests.helpers import make_instance

R_MIN, A_LAT = 0.5, 1.0


def random_poses(n: int, seed: int, d_min: float = 0.3, d_max: float = 20.0):
    """Random segments: a third with the start heading toward the goal (as between sensors)."""
    rng = np.random.default_rng(seed)
    d = rng.uniform(d_min, d_max, n)
    phi = rng.uniform(-math.pi, math.pi, n)
    starts = np.column_stack([rng.uniform(-5, 5, n), rng.uniform(-5, 5, n), rng.uniform(-math.pi, math.pi, n)])
    goals = np.column_stack([starts[:, 0] + d * np.cos(phi), starts[:, 1] + d * np.sin(phi),
                             rng.uniform(-math.pi, math.pi, n)])
    toward = rng.random(n) < 1 / 3
    starts[toward, 2] = phi[toward]
    straight = rng.random(n) < 0.05  # goal heading along the line: the bound is the exact energy
    starts[straight, 2] = goals[straight, 2] = phi[straight]
    return starts, goals


def _bounds(mode: str) -> SegmentBounds:
    return SegmentBounds(DEFAULT_ENERGY, np.zeros((1, 3)), np.zeros((1, 2)), R_MIN, mode)


def test_line_energy_increases_with_length():
    """Step 3 of the proof, checked numerically on a fine grid (and beyond the speed bound)."""
    L = np.concatenate([np.geomspace(1e-4, 1.0, 2000), np.linspace(1.0, 200.0, 4000)])
    E = line_energy(DEFAULT_ENERGY, L)[0]
    assert np.all(np.diff(E) >= 0)


def test_continuous_planner_never_below_the_bound():
    starts, goals = random_poses(3000, seed=1)
    planner = ContinuousPlanner(DEFAULT_ENERGY, R_MIN, A_LAT)
    energy, length, _ = planner.batch(starts, goals)
    bounds = _bounds("dubins")
    dubins = bounds.lengths(starts, goals)
    euclid = np.hypot(*(goals[:, :2] - starts[:, :2]).T)
    assert np.all(dubins >= euclid * (1 - 1e-12))
    assert np.all(length >= dubins * (1 - 1e-12))
    lb = bounds.segments(starts, goals)
    assert np.all(lb <= energy)
    assert np.all(_bounds("euclid").segments(starts, goals) <= lb * (1 + 1e-12))
    assert np.median(lb / energy) > 0.8  # and the bound is not trivial


def test_turn_line_bound_is_its_own_energy():
    starts, goals = random_poses(5000, seed=2)
    energy = TurnLinePlanner(DEFAULT_ENERGY, R_MIN).batch(starts, goals)[0]
    lb = _bounds("turn-line").segments(starts, goals)
    assert np.all(lb <= energy) and np.all(lb >= energy * (1 - GRID_STEP - 1e-8))


def test_lattice_planner_never_below_the_bound():
    starts, goals = random_poses(10, seed=3, d_min=2.0, d_max=7.0)
    planner = LatticePlanner(DEFAULT_ENERGY, R_MIN, A_LAT)
    energy, length, _ = planner.batch(starts, goals)
    bounds = _bounds("dubins")
    assert np.all(length >= bounds.lengths(starts, goals) * (1 - 1e-9))
    assert np.all(bounds.segments(starts, goals) <= energy)


@pytest.mark.parametrize("planner_name, mode", [("continuous", "dubins"), ("turn-line", "turn-line")])
def test_oracle_bounds_below_every_segment_of_a_table(planner_name, mode):
    inst = make_instance(3, 6, 3, 21)
    planner = make_planner(planner_name, inst)
    table = build_action_table(inst, planner, use_cache=False)
    oracle = RouteOracle(inst, planner)
    assert resolve_mode(planner) == mode == oracle.stats()["bound"]
    t = table.segment_triples.astype(np.int64)
    robot = np.arange(3)[:, None]
    lb = oracle.segment_bound(robot, t[None, :, 0], t[None, :, 1], t[None, :, 2])
    assert lb.shape == table.segment_energy_j.shape
    assert np.all(lb <= table.segment_energy_j) and np.all(lb > 0)
    assert oracle.stats()["segments_planned"] == 0  # bounds plan nothing
    p_ss, p_home = oracle.bounds.pairs()
    # heading-free pair bounds are below the segment bounds of every segment between the same points
    H = inst.n_sensors
    src = np.where(t[:, 0] == H, -1, t[:, 0])
    dst = np.where(t[:, 1] == H, -1, t[:, 1])
    for r in range(3):
        pair = np.where(src < 0, p_home[r, np.maximum(dst, 0)],
                        np.where(dst < 0, p_home[r, np.maximum(src, 0)], p_ss[np.maximum(src, 0), np.maximum(dst, 0)]))
        assert np.all(pair <= lb[r] * (1 + 1e-12))


def test_unknown_planner_falls_back_to_the_euclidean_bound_and_casadi_gets_slack():
    class Other:
        name = "other"

        def cache_key(self):
            return {"engine": "casadi"}

    inst = make_instance(2, 4, 2, 0)
    oracle = RouteOracle(inst, Other())
    assert oracle.bounds.mode == "euclid" and oracle.bounds.scale == 1 - 1e-3
    with pytest.raises(ValueError, match="unknown bound"):
        RouteOracle(inst, make_planner("turn-line", inst), bound="tight")


def test_memoised_bounds_equal_fresh_ones_in_any_order():
    """The oracle memoises segment bounds: repeated, shuffled and mixed-kind queries read the same values."""
    from mes_bench.routes.segments import segment_poses

    inst = make_instance(3, 6, 3, 5)
    oracle = RouteOracle(inst, make_planner("continuous", inst))
    M, H, NONE = 6, 6, 7
    rng = np.random.default_rng(0)
    trip = []
    for _ in range(300):
        s, t, u = (int(x) for x in rng.choice(M, size=3, replace=False))
        trip.append([(s, t, u), (H, s, t), (H, s, H), (s, t, H), (s, H, NONE)][int(rng.integers(5))])
    trip = np.array(trip)
    robot = rng.integers(0, 3, len(trip))
    first = oracle.segment_bound(robot, *trip.T)
    computed = oracle.stats()["bounds"]
    assert computed <= len(np.unique(np.column_stack([robot, trip]), axis=0))
    perm = rng.permutation(len(trip))
    again = oracle.segment_bound(robot[perm], *trip[perm].T)
    assert oracle.stats()["bounds"] == computed  # nothing recomputed
    np.testing.assert_array_equal(again, first[perm])
    starts, goals = segment_poses(robot, *trip.T, oracle.homes, oracle.sensor_xy)
    np.testing.assert_array_equal(first, oracle.bounds.segments(starts, goals))
