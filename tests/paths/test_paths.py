"""The turn-then-line segment planner and the paper's heading rule."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from mes_bench.energy import DEFAULT_ENERGY
from mes_bench.energy.analytic import line_profile
from mes_bench.paths import Arc, Line, Pose, TurnLinePlanner
from mes_bench.tours import tour_segments

R = 0.5
PLANNER = TurnLinePlanner(DEFAULT_ENERGY, R)


def test_goal_straight_ahead_is_a_line():
    plan = PLANNER.plan(Pose(0, 0, 0), Pose(5, 0, 0))
    assert len(plan.pieces) == 1 and isinstance(plan.pieces[0], Line)
    assert plan.length_m == pytest.approx(5.0)
    assert plan.energy_j == pytest.approx(line_profile(DEFAULT_ENERGY, 5.0).energy_j)


def test_goal_behind_turns_half_a_circle_at_least():
    plan = PLANNER.plan(Pose(0, 0, 0), Pose(-5, 0, 0))
    arc = plan.pieces[0]
    assert isinstance(arc, Arc) and abs(arc.sweep) > math.pi / 2
    assert plan.length_m > 5.0


def test_goal_inside_the_left_circle_turns_right():
    # (0, 0.4) lies inside the left turning circle (centre (0, 0.5), radius 0.5)
    plan = PLANNER.plan(Pose(0, 0, 0), Pose(0.0, 0.4, 0))
    assert plan.pieces[0].sweep < 0  # right turn, the long way round
    assert np.allclose(plan.points()[-1], [0.0, 0.4], atol=1e-9)


@settings(max_examples=200, deadline=None)
@given(x=st.floats(-20, 20), y=st.floats(-20, 20), th=st.floats(-math.pi, math.pi),
       gx=st.floats(-20, 20), gy=st.floats(-20, 20))
def test_path_reaches_the_goal_from_the_start_heading(x, y, th, gx, gy):
    if math.hypot(gx - x, gy - y) < 1e-3:
        return
    plan = PLANNER.plan(Pose(x, y, th), Pose(gx, gy, 0.0))
    pts = plan.points()
    assert np.allclose(pts[0], [x, y], atol=1e-9)
    assert np.allclose(pts[-1], [gx, gy], atol=1e-7)
    # leaves along the start heading (no reverse, no turning on the spot)
    first = plan.pieces[0]
    assert first.start.theta == pytest.approx(th)
    assert plan.length_m >= math.hypot(gx - x, gy - y) - 1e-9
    # the batch interface gives the same numbers
    e, length, _ = PLANNER.batch(np.array([[x, y, th]]), np.array([[gx, gy, 0.0]]))
    assert e[0] == pytest.approx(plan.energy_j, rel=1e-12)
    assert length[0] == pytest.approx(plan.length_m, rel=1e-9, abs=1e-12)


def test_planner_rejects_coincident_points():
    with pytest.raises(ValueError, match="coincides"):
        PLANNER.plan(Pose(1, 1, 0), Pose(1, 1, 0))


def test_heading_rule():
    home = Pose(0.0, 0.0, 0.3)
    sensors = np.array([[4.0, 0.0], [4.0, 3.0], [0.0, 3.0]])
    segs = tour_segments(home, sensors, [0, 1, 2])
    assert len(segs) == 4
    (s0, g0), (s1, g1), (s2, g2), (s3, g3) = segs
    assert s0 == home
    assert g0[:2] == (4.0, 0.0) and g0.theta == pytest.approx(math.pi / 2)  # toward T2
    assert s1 == g0 and g1.theta == pytest.approx(math.pi)  # toward T3
    assert g2[:2] == (0.0, 3.0) and g2.theta == pytest.approx(-math.pi / 2)  # last: toward home
    assert s3 == g2 and g3[:2] == (0.0, 0.0) and g3.theta == pytest.approx(-math.pi / 2)  # straight home
    assert tour_segments(home, sensors, []) == []
    with pytest.raises(ValueError):
        tour_segments(home, sensors, [0, 0])


def test_last_segment_is_a_straight_line():
    sensors = np.array([[3.0, 4.0]])
    segs = tour_segments(Pose(0, 0, 2.0), sensors, [0])
    start, goal = segs[-1]
    plan = PLANNER.plan(start, goal)
    assert len(plan.pieces) == 1 and isinstance(plan.pieces[0], Line)
    assert plan.length_m == pytest.approx(5.0)
