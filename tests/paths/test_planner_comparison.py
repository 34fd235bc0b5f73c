"""The continuous planner against the paper's lattice planner (A*) on the same segments."""

from __future__ import annotations

import math

import numpy as np
import pytest

from mes_bench.energy import DEFAULT_ENERGY
from mes_bench.energy.analytic import line_profile
from mes_bench.paths import ContinuousPlanner, Pose
from mes_bench.paths.continuous import LATTICE_TOLERANCE
from mes_bench.paths.lattice import LatticePlanner

CONT = ContinuousPlanner(DEFAULT_ENERGY, 0.5, 1.0)
LAT = LatticePlanner(DEFAULT_ENERGY, 0.5, 1.0)


@pytest.mark.parametrize("heading", [0.0, 0.7, -2.3])
@pytest.mark.parametrize("distance", [1.5, 6.0, 11.0])
def test_planners_agree_on_aligned_poses(heading, distance):
    start = Pose(1.0, -2.0, heading)
    goal = Pose(1.0 + distance * math.cos(heading), -2.0 + distance * math.sin(heading), heading)
    exact = line_profile(DEFAULT_ENERGY, distance).energy_j
    c, lat = CONT.plan(start, goal), LAT.plan(start, goal)
    assert c.energy_j == pytest.approx(exact, rel=1e-9)
    assert lat.energy_j == pytest.approx(exact, rel=1e-6)
    assert len(c.pieces) == len(lat.pieces) == 1


@pytest.mark.slow
def test_continuous_never_worse_than_the_lattice_beyond_its_tolerance():
    rng = np.random.default_rng(2026)
    ratios = []
    for _ in range(12):
        d, ang = rng.uniform(2, 9), rng.uniform(-math.pi, math.pi)
        start = Pose(0.0, 0.0, rng.uniform(-math.pi, math.pi))
        goal = Pose(d * math.cos(ang), d * math.sin(ang), rng.uniform(-math.pi, math.pi))
        ratios.append(CONT.plan(start, goal).energy_j / LAT.plan(start, goal).energy_j)
    assert max(ratios) <= 1 + LATTICE_TOLERANCE, ratios
