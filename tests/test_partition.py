"""Communication groups, generalized Voronoi regions, rebalancing, sub-instances, merge.

Distances are checked against this file's own geometry (monotone-chain hull, point-to-
segment distance, inside test by cross products), not shapely's.
"""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from mes_bench.instance import parse_instance
from mes_bench.partition import (
    Partition,
    Move,
    PlanError,
    clique_cover,
    clique_cover_lower_bound,
    communication_graph,
    connected_groups,
    merge_plans,
    plan_issues,
    rebalance,
    split,
)
from mes_bench.plotting.partition import partition_figure

GRID_M = 1.5  # layouts are drawn on a grid of this spacing: collinear robots and exact ties happen


def make_instance(robots, sensors, m_max, comm_range=None, name="t"):
    data = {
        "schema_version": 1,
        "name": name,
        "robots": [{"id": f"A{i}", "x": float(x), "y": float(y), "theta": 0.3 * i % 6}
                   for i, (x, y) in enumerate(robots)],
        "sensors": [{"id": f"T{j}", "x": float(x), "y": float(y)} for j, (x, y) in enumerate(sensors)],
        "m_max": m_max,
    }
    if comm_range is not None:
        data["comm_range"] = float(comm_range)
    return parse_instance(data)


# -- independent geometry -----------------------------------------------------------------

def own_hull(points):
    """Andrew's monotone chain: counter-clockwise hull vertices, collinear points dropped."""
    pts = sorted(set(map(tuple, points)))
    if len(pts) <= 2:
        return pts

    def cross(o, a, b):
        return (a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0])

    lower, upper = [], []
    for p in pts:
        while len(lower) >= 2 and cross(lower[-2], lower[-1], p) <= 0:
            lower.pop()
        lower.append(p)
    for p in reversed(pts):
        while len(upper) >= 2 and cross(upper[-2], upper[-1], p) <= 0:
            upper.pop()
        upper.append(p)
    return lower[:-1] + upper[:-1]


def segment_distance(p, a, b):
    ax, ay = a
    dx, dy = b[0] - ax, b[1] - ay
    length2 = dx * dx + dy * dy
    t = 0.0 if length2 == 0 else min(1.0, max(0.0, ((p[0] - ax) * dx + (p[1] - ay) * dy) / length2))
    return math.hypot(p[0] - ax - t * dx, p[1] - ay - t * dy)


def hull_distance(p, hull):
    """Distance from ``p`` to the convex polygon (or segment, or point) ``hull``."""
    if len(hull) == 1:
        return math.hypot(p[0] - hull[0][0], p[1] - hull[0][1])
    edges = list(zip(hull, hull[1:] + hull[:1])) if len(hull) > 2 else [(hull[0], hull[1])]
    if len(hull) > 2 and all((b[0] - a[0]) * (p[1] - a[1]) - (b[1] - a[1]) * (p[0] - a[0]) >= 0
                             for a, b in edges):
        return 0.0
    return min(segment_distance(p, a, b) for a, b in edges)


def own_distances(instance, partition):
    """``(M, G)`` sensor-to-hull distances from this file's geometry."""
    rxy = instance.robot_poses()[:, :2]
    hulls = [own_hull(rxy[list(g.robots)]) for g in partition.groups]
    return np.array([[hull_distance(tuple(s), h) for h in hulls] for s in instance.sensor_xy()])


# -- strategies ----------------------------------------------------------------------------

@st.composite
def layouts(draw, min_sensors=1, max_robots=9, max_sensors=16):
    """Robots and sensors on distinct grid points, a range (or None) and a feasible m_max."""
    n_r = draw(st.integers(1, max_robots))
    n_s = draw(st.integers(min_sensors, max_sensors))
    cells = draw(st.lists(st.tuples(st.integers(0, 24), st.integers(0, 24)), min_size=n_r + n_s,
                          max_size=n_r + n_s, unique=True))
    pts = [(GRID_M * x, GRID_M * y) for x, y in cells]
    comm_range = draw(st.one_of(st.none(), st.floats(0.5, 45.0)))
    m_max = draw(st.integers(math.ceil(n_s / n_r), n_s))
    return make_instance(pts[:n_r], pts[n_r:], m_max, comm_range)


# -- groups ---------------------------------------------------------------------------------

@settings(max_examples=80, deadline=None)
@given(layouts())
def test_groups_are_cliques_covering_every_robot_once(instance):
    partition = split(instance, boundary_cells=None)
    groups = [g.robots for g in partition.groups]
    assert sorted(i for g in groups for i in g) == list(range(instance.n_robots))
    assert all(list(g) == sorted(g) for g in groups)
    assert [g[0] for g in groups] == sorted(g[0] for g in groups)
    xy = instance.robot_poses()[:, :2]
    limit = math.inf if instance.comm_range is None else instance.comm_range
    for g in groups:
        for i, j in itertools.combinations(g, 2):
            assert math.hypot(*(xy[i] - xy[j])) <= limit
    assert [g.index for g in partition.groups] == list(range(len(groups)))


@settings(max_examples=60, deadline=None)
@given(layouts(max_robots=7, max_sensors=1))
def test_cover_size_between_its_lower_bound_and_the_greedy_bound(instance):
    """Brute-force minimum clique cover on up to 7 robots: bound <= minimum <= ours <= Delta + 1."""
    graph = communication_graph(instance)
    cover = clique_cover(graph)
    n = instance.n_robots
    linked = {frozenset(e) for e in graph.edges}

    def coverable(k):  # can the robots be put into k cliques?
        def place(i, groups):
            if i == n:
                return True
            for g in groups:
                if all(frozenset((i, j)) in linked for j in g):
                    g.append(i)
                    if place(i + 1, groups):
                        return True
                    g.pop()
            if len(groups) < k:
                groups.append([i])
                if place(i + 1, groups):
                    return True
                groups.pop()
            return False
        return place(0, [])

    minimum = next(k for k in range(1, n + 1) if coverable(k))
    complement_degree = max(n - 1 - graph.degree(v) for v in graph)
    assert clique_cover_lower_bound(graph) <= minimum <= len(cover) <= complement_degree + 1


@settings(max_examples=40, deadline=None)
@given(layouts(max_sensors=1))
def test_communication_graph_links_exactly_the_robots_within_range(instance):
    xy = instance.robot_poses()[:, :2]
    limit = math.inf if instance.comm_range is None else instance.comm_range
    expected = {(i, j) for i, j in itertools.combinations(range(instance.n_robots), 2)
                if math.hypot(*(xy[i] - xy[j])) <= limit}
    graph = communication_graph(instance)
    assert {tuple(sorted(e)) for e in graph.edges} == expected
    assert [graph.nodes[i]["id"] for i in graph] == instance.robot_ids


def test_no_comm_range_gives_one_group():
    inst = make_instance([(0, 0), (50, 0), (0, 80)], [(10, 10), (40, 40)], 1)
    partition = split(inst)
    assert [g.robots for g in partition.groups] == [(0, 1, 2)]
    assert partition.groups[0].sensors == (0, 1)
    assert partition.moves == () and partition.boundaries == ()


def test_a_range_below_every_distance_gives_singletons():
    inst = make_instance([(3, 0), (0, 0), (0, 5), (9, 9)], [(1, 1), (8, 8)], 1, comm_range=2.9)
    assert [g.robots for g in split(inst).groups] == [(0,), (1,), (2,), (3,)]


def test_the_range_is_inclusive():
    inst = make_instance([(0, 0), (3, 4)], [(1, 1)], 1, comm_range=5.0)
    assert [g.robots for g in split(inst).groups] == [(0, 1)]


def test_cover_is_exact_on_two_separated_clusters():
    inst = make_instance([(0, 0), (1, 0), (0, 1), (20, 0), (21, 1), (20, 1)], [(5, 5)], 1, comm_range=2.0)
    partition = split(inst)
    assert [g.robots for g in partition.groups] == [(0, 1, 2), (3, 4, 5)]
    assert partition.cover_lower_bound == 2


# -- Voronoi regions and rebalancing ----------------------------------------------------------

@settings(max_examples=80, deadline=None)
@given(layouts())
def test_sensors_go_to_their_nearest_hull_and_rebalancing_follows_its_rule(instance):
    partition = split(instance, boundary_cells=None)
    d = own_distances(instance, partition)
    m, n_groups = d.shape
    nearest = np.array(partition.nearest)
    assignment = np.array(partition.assignment)
    # before rebalancing: the nearest hull
    assert np.all(d[np.arange(m), nearest] <= d.min(axis=1) + 1e-9)
    # every sensor in exactly one group, and the groups agree with the assignment
    members = sorted(j for g in partition.groups for j in g.sensors)
    assert members == list(range(m))
    for g in partition.groups:
        assert all(assignment[j] == g.index for j in g.sensors)
    # within capacity
    capacity = np.array([g.capacity for g in partition.groups])
    assert all(g.capacity == len(g.robots) * instance.m_max for g in partition.groups)
    load = np.bincount(assignment, minlength=n_groups)
    assert np.all(load <= capacity)
    # only overfull regions lose sensors, each exactly its excess, into groups that had room
    before = np.bincount(nearest, minlength=n_groups)
    excess = np.maximum(before - capacity, 0)
    moved = {mv.sensor: mv for mv in partition.moves}
    assert len(moved) == len(partition.moves) == excess.sum()
    assert np.array_equal(np.bincount([mv.from_group for mv in partition.moves], minlength=n_groups), excess)
    for j in range(m):
        if j in moved:
            mv = moved[j]
            assert mv.from_group == nearest[j] and mv.to_group == assignment[j] != nearest[j]
            assert before[mv.to_group] < capacity[mv.to_group]
            assert mv.distance_m == pytest.approx(d[j, mv.to_group], abs=1e-9)
            assert mv.nearest_distance_m == pytest.approx(d[j, mv.from_group], abs=1e-9)
        else:
            assert assignment[j] == nearest[j]
    # nearest first: the first move is the closest (overfull sensor, group with room) pair,
    # and the distances never decrease
    if partition.moves:
        candidates = d[np.ix_(before[nearest] > capacity[nearest], before < capacity)]
        assert partition.moves[0].distance_m == pytest.approx(candidates.min(), abs=1e-9)
        distances = [mv.distance_m for mv in partition.moves]
        assert distances == sorted(distances)


def test_ties_go_to_the_lowest_group():
    inst = make_instance([(0, 0), (10, 0)], [(5, 3), (5, -3), (8, 0)], 3, comm_range=1.0)
    partition = split(inst)
    assert partition.nearest == (0, 0, 1)
    assert partition.moves == ()


def test_rebalancing_moves_the_sensor_nearest_to_a_group_with_room():
    inst = make_instance([(0, 0), (20, 0)], [(1, 1), (2, 1), (3, 1), (19, 1)], 2, comm_range=5.0)
    partition = split(inst)
    assert partition.nearest == (0, 0, 0, 1)
    assert partition.assignment == (0, 0, 1, 1)
    assert partition.moves == (Move(sensor=2, from_group=0, to_group=1,
                                    distance_m=math.hypot(17, 1), nearest_distance_m=math.hypot(3, 1)),)


def test_a_team_that_cannot_visit_every_sensor_is_an_error():
    with pytest.raises(ValueError, match="no plan visits every sensor"):
        rebalance(np.zeros((3, 2)), np.zeros(3, dtype=int), [1, 1])
    inst = make_instance([(0, 0)], [(1, 1), (2, 2)], 2)
    with pytest.raises(ValueError, match="no plan visits every sensor"):
        split(inst.model_copy(update={"m_max": 1}))


def chain_and_pair():
    """Drawn by hand: A0 - A1 - A2 a chain 4 m apart (A0 and A2 8 m apart, out of the 5 m range), and
    A3 - A4 a linked pair 30 m away. Cliques: {A0, A1}, {A2}, {A3, A4} (DSATUR takes the robots with
    the fewest links first: A0 opens a group, A1 joins it, A2 cannot); components: {A0, A1, A2}, {A3, A4}."""
    robots = [(0, 0), (4, 0), (8, 0), (38, 0), (38, 4)]
    sensors = [(1, 3), (5, 3), (9, 3), (7, -3), (36, 2), (40, 2)]
    return make_instance(robots, sensors, 2, comm_range=5.0)


def test_the_component_reading_joins_robots_that_relay():
    inst = chain_and_pair()
    graph = communication_graph(inst)
    assert sorted(graph.edges) == [(0, 1), (1, 2), (3, 4)]
    assert clique_cover(graph) == [(0, 1), (2,), (3, 4)]
    assert connected_groups(graph) == [(0, 1, 2), (3, 4)]
    clique, component = split(inst, boundary_cells=None), split(inst, groups="component", boundary_cells=None)
    assert (clique.reading, component.reading) == ("clique", "component")
    assert [g.robots for g in clique.groups] == [(0, 1), (2,), (3, 4)]
    assert [g.robots for g in component.groups] == [(0, 1, 2), (3, 4)]
    # the chain's four sensors go to its one group, the far pair's two to the other; capacities follow
    assert [g.sensors for g in component.groups] == [(0, 1, 2, 3), (4, 5)]
    assert [g.capacity for g in component.groups] == [6, 4]
    assert component.groups[0].instance.robot_ids == ["A0", "A1", "A2"]
    # the reading survives the run's record
    again = Partition.from_dict(component.to_dict(), inst)
    assert again.reading == "component" and [g.robots for g in again.groups] == [(0, 1, 2), (3, 4)]
    with pytest.raises(ValueError, match="unknown grouping"):
        split(inst, groups="components")


@settings(max_examples=60, deadline=None)
@given(layouts())
def test_components_are_the_unions_of_linked_cliques(instance):
    """Every component is a union of cliques of the cover, no link joins two components, and each
    component is connected (checked by a breadth-first search of our own)."""
    graph = communication_graph(instance)
    comps = connected_groups(graph)
    assert sorted(i for c in comps for i in c) == list(range(instance.n_robots))
    where = {i: k for k, c in enumerate(comps) for i in c}
    assert all(where[i] == where[j] for i, j in graph.edges)
    for c in comps:
        seen, todo = {c[0]}, [c[0]]
        while todo:
            v = todo.pop()
            for w in graph.neighbors(v):
                if w not in seen:
                    seen.add(w)
                    todo.append(w)
        assert seen == set(c)
    for clique in clique_cover(graph):
        assert len({where[i] for i in clique}) == 1
    assert len(comps) <= len(clique_cover(graph))


def test_split_is_deterministic():
    inst = make_instance([(0, 0), (4, 1), (9, 0), (9, 6), (1, 8)],
                         [(2, 2), (6, 3), (8, 8), (3, 6), (5, 5), (0, 4)], 2, comm_range=6.0)
    a, b = split(inst), split(inst)
    assert a.groups == b.groups and a.moves == b.moves and a.assignment == b.assignment
    assert [(x.groups, x.xy.tolist()) for x in a.boundaries] == [(x.groups, x.xy.tolist()) for x in b.boundaries]


# -- sub-instances and merge --------------------------------------------------------------

@settings(max_examples=40, deadline=None)
@given(layouts())
def test_sub_instances_validate_and_carry_their_robots_and_sensors(instance):
    for g in split(instance, boundary_cells=None).groups:
        sub = g.instance
        if not g.sensors:
            assert sub is None
            continue
        assert parse_instance(sub.model_dump(mode="json")) == sub
        assert sub.robots == [instance.robots[i] for i in g.robots]
        assert sub.sensors == [instance.sensors[j] for j in g.sensors]
        assert list(g.robot_ids) == sub.robot_ids and list(g.sensor_ids) == sub.sensor_ids
        assert sub.m_max == min(instance.m_max, len(g.sensors))
        assert (sub.energy, sub.vehicle, sub.comm_range) == (instance.energy, instance.vehicle, instance.comm_range)


def group_plans(partition):
    """A valid plan per group: its sensors dealt out to its robots, m_max at a time."""
    plans = []
    for g in partition.groups:
        if g.instance is None:
            plans.append({})
            continue
        k = g.instance.m_max
        chunks = [list(g.sensor_ids[i:i + k]) for i in range(0, len(g.sensor_ids), k)]
        plans.append(dict(zip(g.robot_ids, chunks)))
    return plans


@pytest.fixture
def three_groups():
    inst = make_instance([(0, 0), (1, 0), (20, 0), (10, 15)],
                         [(2, 2), (3, -1), (18, 1), (17, -2), (10, 12), (9, 5), (0, 5), (1, 3)], 2,
                         comm_range=3.0)
    return inst, split(inst)


def test_merge_unions_the_group_plans(three_groups):
    inst, partition = three_groups
    plan = merge_plans(inst, group_plans(partition))
    assert list(plan) == inst.robot_ids
    assert plan_issues(inst, plan) == []
    assert sorted(s for route in plan.values() for s in route) == sorted(inst.sensor_ids)


def test_merge_detects_double_visits_and_gaps(three_groups):
    inst, partition = three_groups
    plans = group_plans(partition)
    first = partition.groups[0]
    stolen = first.sensor_ids[0]
    other = partition.groups[1].robot_ids[-1]
    doubled = [dict(p) for p in plans]
    doubled[1][other] = doubled[1].get(other, [])[:1] + [stolen]
    with pytest.raises(PlanError, match=f"sensor '{stolen}' is visited 2 times"):
        merge_plans(inst, doubled)
    missing = [dict(p) for p in plans]
    missing[0][first.robot_ids[0]] = missing[0][first.robot_ids[0]][1:]
    with pytest.raises(PlanError, match="is not visited"):
        merge_plans(inst, missing)
    with pytest.raises(PlanError, match="more than one plan"):
        merge_plans(inst, plans + [{first.robot_ids[0]: []}])
    with pytest.raises(PlanError, match="unknown sensor 'T99'"):
        merge_plans(inst, plans + [{"A0": ["T99"]}])


def test_plan_issues_flags_long_routes():
    inst = make_instance([(0, 0), (5, 5)], [(1, 1), (2, 2), (3, 3)], 2)
    assert plan_issues(inst, {"A0": ["T0", "T1"], "A1": ["T2"]}) == []
    assert plan_issues(inst, {"A0": ["T0", "T1", "T2"]}) == ["robot 'A0' visits 3 sensors, more than m_max 2"]


# -- boundaries and figure -----------------------------------------------------------------

def test_boundary_of_two_points_is_their_bisector():
    inst = make_instance([(0, 0), (10, 0)], [(2, 5), (8, -5)], 1, comm_range=1.0)
    partition = split(inst, boundary_cells=100)
    xmin, ymin, xmax, ymax = partition.bbox
    spacing = max(xmax - xmin, ymax - ymin) / 100
    assert {b.groups for b in partition.boundaries} == {(0, 1)}
    xy = np.vstack([b.xy for b in partition.boundaries])
    assert np.allclose(xy[:, 0], 5.0, atol=0.05 * spacing)
    assert xy[:, 1].min() <= ymin + 1.5 * spacing and xy[:, 1].max() >= ymax - 1.5 * spacing


def test_boundaries_lie_between_their_two_nearest_hulls(three_groups):
    inst, _ = three_groups
    partition = split(inst, boundary_cells=150)
    xmin, ymin, xmax, ymax = partition.bbox
    spacing = max(xmax - xmin, ymax - ymin) / 150
    rxy = inst.robot_poses()[:, :2]
    hulls = [own_hull(rxy[list(g.robots)]) for g in partition.groups]
    assert {b.groups for b in partition.boundaries} == {(0, 1), (0, 2), (1, 2)}
    for b in partition.boundaries:
        g, h = b.groups
        for q in b.xy:
            assert xmin <= q[0] <= xmax and ymin <= q[1] <= ymax
            d = [hull_distance(tuple(q), hull) for hull in hulls]
            assert abs(d[g] - d[h]) <= 2 * spacing
            assert min(d) >= min(d[g], d[h]) - 2 * spacing


def test_figure_is_a_non_empty_png(tmp_path, three_groups):
    import matplotlib.image

    inst, partition = three_groups
    out = partition_figure(inst, partition, tmp_path / "sub" / "partition.png")
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    pixels = matplotlib.image.imread(out)[..., :3]
    assert len(np.unique(pixels.reshape(-1, 3), axis=0)) > 20
