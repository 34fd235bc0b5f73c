"""The pose-velocity lattice planner: geometry, energies, optimality of A*, determinism."""

from __future__ import annotations

import math

import numpy as np
import pytest

from mes_bench.energy import DEFAULT_ENERGY, EnergyModel
from mes_bench.energy.analytic import line_profile
from mes_bench.energy.path import arc_speed_bound
from mes_bench.energy.piece import piece_free_time
from mes_bench.paths.geometry import Arc, Line, Pose, wrap_angle
from mes_bench.paths.dubins import dubins_length
from mes_bench.paths.lattice import LatticePlanner, heading_counts, lower_bound_terms

R, A_LAT = 0.5, 1.0
PLANNER = LatticePlanner(DEFAULT_ENERGY, R, A_LAT)
#: Lattices small enough for plain Dijkstra to finish in a fraction of a second.
COARSE = {"grid_m": 0.5, "n_headings": 12, "n_speeds": 2, "region_margin_m": 1.0}
COARSE20 = {**COARSE, "n_headings": 20, "n_speeds": 3}
#: v* = sqrt(c4 / c2) < v_max: the other branch of kappa.
STIFF = EnergyModel(c1=0.1, c2=3.0, c3=1.0, c4=1.0, v_max=5.0)

STARTS = [Pose(0.0, 0.0, 0.0), Pose(1.5, -2.0, 2.2)]
#: Goals in the start frame (forward, left, heading change): straight, 90-degree turn over
#: 6 m, U-turn, gentle offset, sharp right, behind, reversed at a point ahead.
SEGMENTS = [(8.0, 0.0, 0.0), (4.24, 4.24, math.pi / 2), (0.0, 3.0, math.pi), (5.0, 3.0, 0.3),
            (3.0, -2.0, -2.0), (-3.0, 1.0, math.pi), (6.0, 0.0, 2.4)]


def ahead(start: Pose, forward: float, left: float, turn: float) -> Pose:
    """The pose ``forward`` m ahead and ``left`` m to the left of ``start``, turned by ``turn``."""
    c, s = math.cos(start.theta), math.sin(start.theta)
    return Pose(start.x + c * forward - s * left, start.y + s * forward + c * left, start.theta + turn)


def kappa(model: EnergyModel) -> float:
    """``min over 0 < v <= v_max of c2 v + c4 / v`` in closed form."""
    if model.c2 > 0 and math.sqrt(model.c4 / model.c2) <= model.v_max:
        return 2 * math.sqrt(model.c2 * model.c4)
    return model.c2 * model.v_max + model.c4 / model.v_max


@pytest.mark.parametrize("start", STARTS)
@pytest.mark.parametrize("distance", [0.3, 3.1, 8.0])
def test_straight_ahead_goal_is_one_line_with_the_closed_form_energy(start, distance):
    goal = ahead(start, distance, 0.0, 0.0)
    plan = PLANNER.plan(start, goal)
    ref = line_profile(DEFAULT_ENERGY, distance)
    assert len(plan.pieces) == 1 and isinstance(plan.pieces[0], Line)
    assert plan.length_m == pytest.approx(distance, rel=1e-12)
    assert plan.energy_j == pytest.approx(ref.energy_j, rel=1e-9)
    assert plan.duration_s == pytest.approx(ref.duration_s, rel=1e-6)


def check_geometry(plan, start: Pose, goal: Pose) -> None:
    pieces = plan.pieces
    assert pieces[0].start == start
    for prev, nxt in zip(pieces, pieces[1:]):
        end = prev.end
        assert math.hypot(end.x - nxt.start.x, end.y - nxt.start.y) <= 1e-9
        assert abs(wrap_angle(end.theta - nxt.start.theta)) <= 1e-9
    end = plan.arrival
    assert math.hypot(end.x - goal.x, end.y - goal.y) <= 1e-9
    assert abs(wrap_angle(end.theta - goal.theta)) <= 1e-9
    assert all(p.radius >= R * (1 - 1e-12) for p in pieces if isinstance(p, Arc))


@pytest.mark.parametrize("start", STARTS)
@pytest.mark.parametrize("segment", SEGMENTS)
def test_plan_is_continuous_reaches_the_goal_pose_and_respects_the_bounds(start, segment):
    goal = ahead(start, *segment)
    plan = PLANNER.plan(start, goal)
    check_geometry(plan, start, goal)
    model = DEFAULT_ENERGY
    dist = math.hypot(goal.x - start.x, goal.y - start.y)
    assert plan.length_m >= float(dubins_length(start.x, start.y, start.theta, goal, R)) - 1e-9 >= dist - 1e-9
    assert math.isfinite(plan.energy_j)
    assert plan.energy_j >= (model.c3 + kappa(model)) * plan.length_m * (1 - 1e-9)
    # the profile matches the pieces: durations, distance, energy, speed bounds
    prof = plan.profile
    assert len(prof.boundaries) == len(plan.pieces) and prof.boundaries[-1] == pytest.approx(plan.duration_s)
    t, v, _ = prof.sample(20001)
    energy, distance = prof.integrate(model, 20001)
    assert distance == pytest.approx(plan.length_m, rel=1e-4)
    assert energy == pytest.approx(plan.energy_j, rel=1e-4)
    assert v.min() >= -1e-9 and v.max() <= model.v_max * (1 + 1e-9)
    t_start = 0.0
    for piece, t_end in zip(plan.pieces, prof.boundaries):
        if isinstance(piece, Arc):
            inside = (t > t_start) & (t < t_end)
            assert np.all(v[inside] <= arc_speed_bound(piece.radius, model.v_max, A_LAT) * (1 + 1e-7))
        t_start = t_end


@pytest.mark.parametrize("segment", SEGMENTS[1:4])
def test_search_edges_are_priced_by_the_primitive_energies(segment):
    start = STARTS[1]
    res = PLANNER.search(start, ahead(start, *segment))
    assert sum(r.energy_j for r in res.runs) == pytest.approx(res.energy_j, rel=1e-9)
    for prev, nxt in zip(res.runs, res.runs[1:]):
        assert prev.v_out == nxt.v_in
    assert res.runs[0].v_in == 0.0 and res.runs[-1].v_out == 0.0
    for r in res.runs:
        assert max(r.v_in, r.v_out) <= r.bound * (1 + 1e-12)
        expect = piece_free_time(DEFAULT_ENERGY, r.piece.length, r.v_in, r.v_out, r.bound)["energy"][0]
        assert r.energy_j == pytest.approx(expect, rel=1e-9)
    assert 0 < res.expanded <= res.n_states


def test_batch_matches_plan():
    starts = np.array([STARTS[1]] * 3)
    goals = np.array([ahead(STARTS[1], *seg) for seg in SEGMENTS[:3]])
    energy, length, duration = PLANNER.batch(starts, goals)
    for i in range(3):
        plan = PLANNER.plan(Pose(*starts[i]), Pose(*goals[i]))
        assert energy[i] == plan.energy_j
        assert length[i] == pytest.approx(plan.length_m, rel=1e-12)
        assert duration[i] == pytest.approx(plan.duration_s, rel=1e-12)


@pytest.mark.parametrize(("model", "options"), [(DEFAULT_ENERGY, COARSE), (STIFF, COARSE), (DEFAULT_ENERGY, COARSE20)],
                         ids=["default-12", "stiff-12", "default-20"])
@pytest.mark.parametrize("goal", [(3.0, 0.0, 0.0), (2.0, 2.0, math.pi / 2), (2.2, -0.7, -2.0),
                                  (-1.5, 0.8, math.pi), (2.6, 0.3, math.pi), (0.5, -0.5, -1.6)])
def test_astar_finds_the_dijkstra_optimum(model, options, goal):
    planner = LatticePlanner(model, R, A_LAT, **options)
    start = Pose(0.3, -0.2, 0.4)
    astar = planner.search(start, ahead(start, *goal))
    dijkstra = planner.search(start, ahead(start, *goal), heuristic=False)
    assert astar.energy_j == pytest.approx(dijkstra.energy_j, rel=1e-9)
    assert astar.expanded <= dijkstra.expanded


@pytest.mark.parametrize("model", [DEFAULT_ENERGY, STIFF], ids=["default", "stiff"])
def test_lower_bound_terms(model):
    speeds = np.linspace(0.0, model.v_max, 6)
    coef, phi = lower_bound_terms(model, speeds)
    assert coef == pytest.approx(model.c3 + kappa(model), rel=1e-12)
    assert phi[0] == 0.0 and np.all(np.diff(phi) > 0)
    if model.c2 > 0 and math.sqrt(model.c4 / model.c2) <= model.v_max:
        # sqrt(f(s)) = |sqrt(c2) s - sqrt(c4)|: integrate in closed form
        vs = math.sqrt(model.c4 / model.c2)
        tri = np.where(speeds <= vs, math.sqrt(model.c4) * speeds - math.sqrt(model.c2) * speeds ** 2 / 2,
                       model.c4 / (2 * math.sqrt(model.c2)) + math.sqrt(model.c2) * (speeds - vs) ** 2 / 2)
        assert phi == pytest.approx(2 * math.sqrt(model.c1) * tri, rel=1e-8)
    # the bound holds for the real primitive energies: stopping from v within L
    L = np.geomspace(1e-3, 20.0, 40)
    for v, p in zip(speeds, phi):
        e = piece_free_time(model, L, v, 0.0, model.v_max)["energy"]
        assert np.all(e >= coef * L + p)


def test_dubins_length_known_values_and_lower_bound_on_constructed_paths():
    assert float(dubins_length(0.0, 0.0, 0.0, (5.0, 0.0, 0.0), R)) == pytest.approx(5.0)
    assert float(dubins_length(0.0, 0.0, 0.0, (0.0, 2 * R, math.pi), R)) == pytest.approx(math.pi * R)
    # one arc of radius R: a word with a zero straight piece (p^2 rounds to -9e-16 here)
    arc = Arc(Pose(3.0, -0.5, math.atan2(4, 3)), R, math.pi - math.atan2(4, 3))
    assert float(dubins_length(*arc.start, tuple(arc.end), R)) <= arc.length + 1e-9
    rng = np.random.default_rng(7)
    for _ in range(300):
        pose = Pose(*rng.uniform(-3, 3, 2), rng.uniform(-math.pi, math.pi))
        start, length = pose, 0.0
        for _ in range(int(rng.integers(1, 4))):  # one to three random lines and arcs (half of radius R)
            radius = R if rng.random() < 0.5 else rng.uniform(R, 3 * R)
            piece = (Line(pose, rng.uniform(0, 2)) if rng.random() < 0.4
                     else Arc(pose, radius, rng.uniform(-math.pi, math.pi)))
            pose, length = piece.end, length + piece.length
        d = float(dubins_length(start.x, start.y, start.theta, tuple(pose), R))
        assert math.hypot(pose.x - start.x, pose.y - start.y) - 1e-9 <= d <= length + 1e-9


def test_mirrored_goal_costs_the_same():
    start = STARTS[1]
    left = PLANNER.plan(start, ahead(start, 5.0, 3.0, 0.3))
    right = PLANNER.plan(start, ahead(start, 5.0, -3.0, -0.3))
    assert left.energy_j == pytest.approx(right.energy_j, rel=1e-9)


def test_plans_are_deterministic():
    start, goal = STARTS[1], ahead(STARTS[1], 6.0, 0.0, 2.4)
    a = LatticePlanner(DEFAULT_ENERGY, R, A_LAT).plan(start, goal)
    b = LatticePlanner(DEFAULT_ENERGY, R, A_LAT).plan(start, goal)
    assert a.energy_j == b.energy_j and a.pieces == b.pieces and a.duration_s == b.duration_s


def test_bad_input_raises():
    with pytest.raises(ValueError, match="c4 > 0"):
        LatticePlanner(EnergyModel(c1=1.0, c2=0.5, c3=1.0, c4=0.0, v_max=1.0), R, A_LAT)
    with pytest.raises(ValueError, match="n_headings must be one of"):
        LatticePlanner(DEFAULT_ENERGY, R, A_LAT, n_headings=16)
    with pytest.raises(ValueError, match="nothing to plan"):
        PLANNER.plan(STARTS[1], STARTS[1])
    with pytest.raises(ValueError, match="no lattice path"):  # no room to turn round
        LatticePlanner(DEFAULT_ENERGY, R, A_LAT, region_margin_m=0.0).plan(Pose(0, 0, 0), Pose(-2.0, 0.0, 0.0))
    with pytest.raises(ValueError, match="max_states"):
        LatticePlanner(DEFAULT_ENERGY, R, A_LAT, max_states=1000).plan(Pose(0, 0, 0), Pose(8.0, 0.0, 0.0))


def test_heading_sets():
    assert heading_counts(44) == [4, 12, 20, 28, 36, 44]
    for n in heading_counts(44):
        hd = LatticePlanner(DEFAULT_ENERGY, R, A_LAT, n_headings=n).headings
        assert len(hd) == n and hd.theta[0] == 0.0
        # exact Pythagorean directions, closed under quarter turns and mirroring
        assert np.all(hd.direction[:, 0] ** 2 + hd.direction[:, 1] ** 2 == hd.hypotenuse ** 2)
        dirs = {tuple(d) for d in hd.direction}
        assert dirs == {(-y, x) for x, y in dirs} == {(x, -y) for x, y in dirs}


def test_cache_key_names_every_option():
    options = {"grid_m": 0.5, "n_headings": 12, "n_speeds": 3, "arc_chord_max_m": 2.0, "region_margin_m": 1.5}
    base = LatticePlanner(DEFAULT_ENERGY, R, A_LAT).cache_key()
    assert LatticePlanner(DEFAULT_ENERGY, R, A_LAT).cache_key() == base
    for name, value in options.items():
        key = LatticePlanner(DEFAULT_ENERGY, R, A_LAT, **{name: value}).cache_key()
        assert key != base and key[name] == value
    assert LatticePlanner(DEFAULT_ENERGY, R, 2.0).cache_key() != base
    assert LatticePlanner(DEFAULT_ENERGY, 0.7, A_LAT).cache_key() != base


def test_edge_energies_are_the_piece_energies_and_cached():
    planner = LatticePlanner(DEFAULT_ENERGY, R, A_LAT)
    L, u = np.array([0.4, 2.5, 0.4]), np.array([0.9, 1.2, 0.9])
    E = planner.edge_energies(L, u)
    assert E.shape == (3, 5, 5) and np.array_equal(E[0], E[2])
    vin, vout = np.meshgrid(planner.speeds, planner.speeds, indexing="ij")
    for p in range(3):
        ref = piece_free_time(DEFAULT_ENERGY, L[p], vin.ravel(), vout.ravel(), u[p])["energy"].reshape(5, 5)
        assert np.array_equal(np.isinf(E[p]), np.isinf(ref))
        assert E[p][np.isfinite(ref)] == pytest.approx(ref[np.isfinite(ref)], rel=1e-9)
    assert np.all(np.isinf(E[0][planner.speeds > 0.9, :])) and np.all(np.isinf(E[0][:, planner.speeds > 0.9]))
    assert np.array_equal(planner.edge_energies(L, u), E)
