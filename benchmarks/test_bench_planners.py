"""Timings of the planners: single segments (lattice A* against continuous) and batches.

Single segments, from rest to rest at the default energy model, ``min_turn_radius``
0.5 m and ``max_lateral_accel`` 1 m/s^2: straight 8 m; a 90-degree turn over 6 m; a
U-turn into the lane 3 m to the left; arriving reversed at a point 8 m ahead. Each round
plans with a fresh planner (its edge-energy cache empty), as an action-table build does
once per instance; ``extra_info`` records the search's work.

Batches of the continuous planner (``ContinuousPlanner.batch``, what every action table
costs): the 14,840 distinct segments of the 10 x 20 table
(``instances/random/r10x20_m3.json``); 10,000 random sensor-to-sensor segments of
``instances/large/big_50x200.json`` (start heading toward the goal sensor, goal heading
toward a third random sensor); and the fixed cost of a call, batches of 1, 10, 100 and
1,000 of those segments. Every batch test first plans two segments, so the compiled
kernels' loading (or, in a fresh environment, compilation) is not timed; ``extra_info``
records ``ms_per_segment``.
"""

from __future__ import annotations

import math
from functools import cache
from pathlib import Path

import numpy as np
import pytest

from mes_bench.energy import DEFAULT_ENERGY
from mes_bench.instance import load_instance
from mes_bench.paths import make_planner
from mes_bench.paths.continuous import ContinuousPlanner
from mes_bench.paths.geometry import Pose
from mes_bench.paths.lattice import LatticePlanner

#: part of the quick subset (`pytest benchmarks --benchmark-only -m quick`)
pytestmark = pytest.mark.quick

INSTANCES = Path(__file__).resolve().parents[1] / "instances"

SEGMENTS = {
    "straight-8m": Pose(8.0, 0.0, 0.0),
    "turn-90-6m": Pose(6 / math.sqrt(2), 6 / math.sqrt(2), math.pi / 2),
    "u-turn-3m": Pose(0.0, 3.0, math.pi),
    "reverse-8m": Pose(8.0, 0.0, math.pi),
}


@pytest.mark.parametrize("segment", list(SEGMENTS))
def test_lattice_plan(benchmark, segment):
    start, goal = Pose(0.0, 0.0, 0.0), SEGMENTS[segment]

    def plan():
        return LatticePlanner(DEFAULT_ENERGY, 0.5, 1.0).plan(start, goal)

    result = benchmark.pedantic(plan, rounds=3, iterations=1, warmup_rounds=1)
    stats = LatticePlanner(DEFAULT_ENERGY, 0.5, 1.0).search(start, goal)
    benchmark.extra_info.update(energy_j=result.energy_j, n_states=stats.n_states, expanded=stats.expanded,
                                relaxed=stats.relaxed, priced=stats.priced)
    assert math.isfinite(result.energy_j)


@pytest.mark.parametrize("segment", list(SEGMENTS))
def test_continuous_plan(benchmark, segment):
    """The same segments with the continuous planner (the default for action tables)."""
    start, goal = Pose(0.0, 0.0, 0.0), SEGMENTS[segment]
    planner = ContinuousPlanner(DEFAULT_ENERGY, 0.5, 1.0)
    result = benchmark.pedantic(planner.plan, args=(start, goal), rounds=5, iterations=1, warmup_rounds=1)
    lattice = LatticePlanner(DEFAULT_ENERGY, 0.5, 1.0).plan(start, goal)
    benchmark.extra_info.update(energy_j=result.energy_j, lattice_energy_j=lattice.energy_j,
                                ratio_to_lattice=result.energy_j / lattice.energy_j)
    assert math.isfinite(result.energy_j)


class _Capture:
    """A planner stand-in that records the segments an action table asks for (energies 0)."""

    def __init__(self, planner):
        self.planner, self.segments = planner, None

    def __getattr__(self, name):
        return getattr(self.planner, name)

    def batch(self, starts, goals):
        self.segments = (np.array(starts, dtype=float), np.array(goals, dtype=float))
        return np.zeros(len(starts)), np.zeros(len(starts)), np.zeros(len(starts))


@cache
def table_segments():
    """The planner and the distinct segments of the 10 x 20 table (``r10x20_m3``)."""
    from mes_bench.actions import compute_energies, enumerate_sequences

    inst = load_instance(INSTANCES / "random" / "r10x20_m3.json")
    capture = _Capture(make_planner("continuous", inst))
    compute_energies(inst, capture, enumerate_sequences(inst.n_sensors, inst.m_max))
    return capture.planner, capture.segments


@cache
def sensor_segments(n: int = 10_000, seed: int = 0):
    """The planner and ``n`` random sensor-to-sensor segments of ``big_50x200``.

    Start at sensor ``a`` heading toward sensor ``b``; goal at ``b`` heading toward a third
    sensor ``c`` (``a != b != c``), as every tour segment between sensors is posed.
    """
    inst = load_instance(INSTANCES / "large" / "big_50x200.json")
    xy = inst.sensor_xy()
    rng = np.random.default_rng(seed)
    m = len(xy)
    a = rng.integers(0, m, n)
    b = (a + rng.integers(1, m, n)) % m
    c = (b + rng.integers(1, m, n)) % m
    heading = np.arctan2(*(xy[b] - xy[a]).T[::-1])
    onward = np.arctan2(*(xy[c] - xy[b]).T[::-1])
    return make_planner("continuous", inst), (np.column_stack([xy[a], heading]), np.column_stack([xy[b], onward]))


def _time_batch(benchmark, planner, starts, goals, rounds):
    planner.batch(starts[:2], goals[:2])  # load (or compile) the kernels outside the timing
    energy, _, _ = benchmark.pedantic(planner.batch, args=(starts, goals), rounds=rounds, iterations=1)
    benchmark.extra_info.update(segments=len(starts), ms_per_segment=1e3 * benchmark.stats.stats.median / len(starts))
    assert np.all(np.isfinite(energy)) and np.all(energy > 0)


def test_continuous_batch_table_10x20(benchmark):
    """The 14,840 distinct segments of the 10 x 20 table in one call."""
    planner, (starts, goals) = table_segments()
    _time_batch(benchmark, planner, starts, goals, rounds=3)


def test_continuous_batch_sensor_segments(benchmark):
    """10,000 sensor-to-sensor segments of the 50 x 200 instance in one call."""
    planner, (starts, goals) = sensor_segments()
    _time_batch(benchmark, planner, starts, goals, rounds=3)


@pytest.mark.parametrize("n", [1, 10, 100, 1000])
def test_continuous_batch_fixed_cost(benchmark, n):
    """A call of ``n`` sensor-to-sensor segments: the per-call cost shows at small ``n``."""
    planner, (starts, goals) = sensor_segments()
    _time_batch(benchmark, planner, starts[:n], goals[:n], rounds=max(3, 300 // n))
