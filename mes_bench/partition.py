"""Split the team into communication groups and the sensors into their Voronoi regions.

The seed paper's decomposition (section "Problem statement", Fig. 1): robots that can talk
to each other form groups whose communication graph is fully connected; each group is
represented by the convex hull of its robots' start positions; each group is responsible
for the sensors of its region of the generalized Voronoi diagram of those hulls,

    V_g = {q : d(q, H_g) <= d(q, H_h) for every group h},  d(q, H) = min_{p in H} |q - p|.

Every group then plans on its own, smaller instance and the team's plan is the union of
the groups' plans. The steps, each a function here:

1. :func:`communication_graph`: robots within ``comm_range`` metres of each other
   (inclusive) are linked; without ``comm_range`` every pair is linked.
2. :func:`team_groups`: the groups, under one of two readings of the paper's "robots whose
   communication graph is fully connected" (:data:`GROUPINGS`):

   * ``clique`` (the default): every two robots of a group are linked, so a group talks
     directly; :func:`clique_cover` finds such groups (DSATUR colouring of the complement
     graph; see its docstring for the guarantee), and :func:`clique_cover_lower_bound` is a
     certificate of how far the cover can be from the minimum;
   * ``component``: a group is a connected component of the graph (its robots can relay
     messages), :func:`connected_groups`; fewer, larger groups than cliques, and the same
     ones wherever every component is a clique.
3. :func:`convex_hull`: a group's hull, a shapely ``Point``, ``LineString`` or ``Polygon``.
4. :func:`hull_distances` and :func:`nearest_group`: each sensor goes to the group whose
   hull is nearest (exact point-to-geometry distance; ties to the lowest group index).
5. :func:`rebalance`: sensors leave overfull regions (more sensors than ``robots x m_max``)
   for groups with spare capacity, nearest pair first, so that every sensor is visited.
6. :func:`voronoi_boundaries`: the diagram's boundaries inside a box around the instance,
   as polylines for drawing (raster plus linear interpolation; see its docstring).
7. :func:`split` does all of it and builds one valid sub-:class:`Instance` per group that
   has sensors; :func:`combine_plans` / :func:`merge_plans` join the groups' plans back into the team's
   plan and check it; :func:`mes_bench.plotting.partition.partition_figure` draws the
   result like the paper's Fig. 1.

Indices (robots, sensors, groups) are 0-based positions in the instance's lists; groups are
numbered in increasing order of their smallest robot index. Every step is deterministic.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass

import networkx as nx
import numpy as np
import shapely
from shapely.geometry import MultiPoint
from shapely.geometry.base import BaseGeometry

from mes_bench.instance import Instance, parse_instance

#: Default number of raster cells along the longer side of the bounding box on which the
#: Voronoi boundaries are traced (:func:`voronoi_boundaries`).
DEFAULT_BOUNDARY_CELLS = 300
#: The bounding box extends this fraction of the instance's larger extent (at least
#: :data:`MIN_MARGIN_M`) beyond the outermost robot or sensor on every side.
MARGIN_FRACTION = 0.1
#: Smallest bounding-box margin, metres.
MIN_MARGIN_M = 1.0
#: The readings of "a group's communication graph is fully connected" (:func:`team_groups`).
GROUPINGS = ("clique", "component")


class PlanError(ValueError):
    """A team plan that does not visit every sensor exactly once, or is malformed.

    Parameters
    ----------
    issues
        One line per problem found (all of them, not only the first).
    """

    def __init__(self, issues: list[str]):
        self.issues = list(issues)
        super().__init__("; ".join(self.issues))


@dataclass(frozen=True)
class Move:
    """A sensor moved out of its Voronoi region by :func:`rebalance`.

    Attributes
    ----------
    sensor
        Sensor index.
    from_group, to_group
        The group whose hull is nearest (an overfull one) and the group that takes it.
    distance_m
        Distance from the sensor to ``to_group``'s hull (m).
    nearest_distance_m
        Distance from the sensor to ``from_group``'s hull (m), at most ``distance_m``.
    """

    sensor: int
    from_group: int
    to_group: int
    distance_m: float
    nearest_distance_m: float


@dataclass(frozen=True, eq=False)
class Boundary:
    """A piece of the generalized Voronoi boundary between two groups.

    Attributes
    ----------
    groups
        The two groups ``(g, h)``, ``g < h``, whose regions it separates.
    xy
        ``(k, 2)`` polyline (m), ``k >= 2``.
    """

    groups: tuple[int, int]
    xy: np.ndarray


@dataclass(frozen=True)
class Group:
    """One communication group and its region of responsibility.

    Attributes
    ----------
    index
        Position in :attr:`Partition.groups`.
    robots, robot_ids
        The group's robots (indices into the parent instance, increasing) and their ids.
    sensors, sensor_ids
        Its sensors after rebalancing (indices into the parent instance, increasing).
    hull
        Convex hull of the robots' start positions: ``Point`` (one robot, or robots at one
        point), ``LineString`` (collinear robots) or ``Polygon``.
    capacity
        ``len(robots) x m_max`` of the parent instance: the most sensors it can visit.
    instance
        The sub-instance (those robots and sensors, the parent's energy, vehicle and
        ``comm_range``, ``m_max = min(parent m_max, len(sensors))``), or ``None`` when the
        group has no sensor (its plan is empty).
    """

    index: int
    robots: tuple[int, ...]
    robot_ids: tuple[str, ...]
    sensors: tuple[int, ...]
    sensor_ids: tuple[str, ...]
    hull: BaseGeometry
    capacity: int
    instance: Instance | None


@dataclass(frozen=True, eq=False)
class Partition:
    """The result of :func:`split`.

    Attributes
    ----------
    groups
        The groups, sorted by their smallest robot index.
    links
        Communication links ``(i, j)``, ``i < j`` (robot indices), sorted.
    nearest
        Per sensor, the group whose hull is nearest (its generalized Voronoi region).
    assignment
        Per sensor, its group after rebalancing.
    moves
        The rebalancing moves in the order they were made.
    cover_lower_bound
        No clique cover of the communication graph has fewer groups than this
        (:func:`clique_cover_lower_bound`).
    reading
        How the groups were formed (:data:`GROUPINGS`): ``clique`` or ``component``.
    bbox
        ``(xmin, ymin, xmax, ymax)`` (m) of the region the boundaries are traced in.
    boundaries
        The generalized Voronoi boundaries inside ``bbox`` (empty if not computed).
    """

    groups: tuple[Group, ...]
    links: tuple[tuple[int, int], ...]
    nearest: tuple[int, ...]
    assignment: tuple[int, ...]
    moves: tuple[Move, ...]
    cover_lower_bound: int
    bbox: tuple[float, float, float, float]
    boundaries: tuple[Boundary, ...]
    reading: str = "clique"

    def to_dict(self) -> dict:
        """A JSON-ready form (hulls as WKT; the groups' sub-instances are left out): what a run
        stores so that its report can draw and describe the split without splitting again."""
        return {
            "groups": [{"index": g.index, "robots": list(g.robots), "robot_ids": list(g.robot_ids),
                        "sensors": list(g.sensors), "sensor_ids": list(g.sensor_ids),
                        "hull": shapely.to_wkt(g.hull, rounding_precision=-1), "capacity": g.capacity}
                       for g in self.groups],
            "links": [list(x) for x in self.links], "nearest": list(self.nearest),
            "assignment": list(self.assignment),
            "moves": [{"sensor": m.sensor, "from_group": m.from_group, "to_group": m.to_group,
                       "distance_m": m.distance_m, "nearest_distance_m": m.nearest_distance_m} for m in self.moves],
            "cover_lower_bound": self.cover_lower_bound, "reading": self.reading, "bbox": list(self.bbox),
            "boundaries": [{"groups": list(b.groups), "xy": np.asarray(b.xy, dtype=float).tolist()}
                           for b in self.boundaries],
        }

    @classmethod
    def from_dict(cls, data: Mapping, instance: Instance | None = None) -> "Partition":
        """The inverse of :meth:`to_dict`; with ``instance`` (the split one) the groups' sub-instances
        are rebuilt, else they are ``None``."""
        groups = tuple(Group(
            index=int(g["index"]), robots=tuple(int(i) for i in g["robots"]), robot_ids=tuple(g["robot_ids"]),
            sensors=tuple(int(j) for j in g["sensors"]), sensor_ids=tuple(g["sensor_ids"]),
            hull=shapely.from_wkt(g["hull"]), capacity=int(g["capacity"]),
            instance=(_sub_instance(instance, int(g["index"]), g["robots"], g["sensors"])
                      if instance is not None and g["sensors"] else None)) for g in data["groups"])
        return cls(groups=groups, links=tuple((int(i), int(j)) for i, j in data["links"]),
                   nearest=tuple(int(x) for x in data["nearest"]), assignment=tuple(int(x) for x in data["assignment"]),
                   moves=tuple(Move(int(m["sensor"]), int(m["from_group"]), int(m["to_group"]), float(m["distance_m"]),
                                    float(m["nearest_distance_m"])) for m in data["moves"]),
                   cover_lower_bound=int(data["cover_lower_bound"]), bbox=tuple(float(x) for x in data["bbox"]),
                   boundaries=tuple(Boundary((int(b["groups"][0]), int(b["groups"][1])), np.asarray(b["xy"], dtype=float))
                                    for b in data["boundaries"]),
                   reading=str(data.get("reading", "clique")))


# ---------------------------------------------------------------------------------------
# 1-2. Communication graph and clique cover


def communication_graph(instance: Instance) -> nx.Graph:
    """Robots (nodes ``0..N-1``) linked when their start positions are within range.

    Parameters
    ----------
    instance
        Its ``comm_range`` (m) is the link range, inclusive; ``None`` links every pair.

    Returns
    -------
    networkx.Graph
        Nodes in robot order with attribute ``id``; edges with attribute ``distance_m``.
    """
    xy = instance.robot_poses()[:, :2]
    dist = np.hypot(xy[:, None, 0] - xy[None, :, 0], xy[:, None, 1] - xy[None, :, 1])
    linked = np.ones_like(dist, dtype=bool) if instance.comm_range is None else dist <= instance.comm_range
    graph = nx.Graph()
    graph.add_nodes_from((i, {"id": r.id}) for i, r in enumerate(instance.robots))
    ii, jj = np.nonzero(np.triu(linked, k=1))
    graph.add_edges_from((int(i), int(j), {"distance_m": float(dist[i, j])}) for i, j in zip(ii, jj))
    return graph


def _adjacency(graph: nx.Graph) -> np.ndarray:
    """Boolean adjacency matrix over nodes ``0..n-1`` (a ``ValueError`` otherwise)."""
    n = graph.number_of_nodes()
    if set(graph.nodes) != set(range(n)):
        raise ValueError("graph nodes must be 0..n-1")
    adj = np.zeros((n, n), dtype=bool)
    for i, j in graph.edges:
        adj[i, j] = adj[j, i] = True
    np.fill_diagonal(adj, False)
    return adj


def clique_cover(graph: nx.Graph) -> list[tuple[int, ...]]:
    """Split the nodes into cliques: DSATUR colouring of the complement graph.

    A set of robots is a clique of the communication graph exactly when it is an independent
    set of the complement graph, so the colour classes of any proper colouring of the
    complement are a clique cover, and a minimum cover is a minimum colouring (NP-hard).
    We colour the complement with DSATUR (Brelaz 1979), implemented here on the adjacency
    matrix so the result follows the documented rule below and not a library's internals:

    * repeatedly take the uncovered robot whose *saturation* is largest: the number of
      distinct existing groups it cannot join (they hold a robot out of its range); ties to
      the robot with the fewest communication links, then to the lowest index;
    * put it in the lowest-numbered group all of whose robots are in its range, or open a
      new group.

    Guarantees: the result is a partition of the nodes into cliques (each robot joins only
    a group it is linked to entirely); like every greedy colouring it uses at most
    ``max degree of the complement + 1`` groups; DSATUR is exact when the complement is
    bipartite (e.g. two cliques of mutually out-of-range robots). No approximation ratio
    holds in general; measured on 100 uniform random layouts (30-100 robots, ranges
    giving 6-17 groups), it met :func:`clique_cover_lower_bound` (so it was a minimum
    cover) on 58, exceeded it by one group on 35 and by two on 7. Largest-first greedy
    colouring of the complement needed more groups on 31 of them and never fewer;
    repeatedly removing a maximum clique (exact search, exponential in the worst case)
    needed more on 59 and never fewer. ``O(n^2)`` time and memory.

    Parameters
    ----------
    graph
        Undirected graph on nodes ``0..n-1``.

    Returns
    -------
    list of tuple of int
        The cliques, each sorted, sorted by their smallest node.
    """
    adj = _adjacency(graph)
    n = len(adj)
    conflict = ~adj
    np.fill_diagonal(conflict, False)
    comm_degree = adj.sum(axis=1)
    group_of = np.full(n, -1)
    blocked = np.zeros((n, n), dtype=bool)  # blocked[v, g]: v cannot join group g
    saturation = np.zeros(n, dtype=int)  # blocked[v].sum(), kept up to date
    n_groups = 0
    for _ in range(n):
        open_saturation = np.where(group_of < 0, saturation, -1)
        candidates = np.flatnonzero(open_saturation == open_saturation.max())
        v = candidates[np.argmin(comm_degree[candidates])]  # first minimum: lowest index
        free = np.flatnonzero(~blocked[v, :n_groups])
        g = int(free[0]) if len(free) else n_groups
        n_groups = max(n_groups, g + 1)
        group_of[v] = g
        newly = conflict[v] & ~blocked[:, g]
        blocked[newly, g] = True
        saturation[newly] += 1
    cliques = [tuple(int(i) for i in np.flatnonzero(group_of == g)) for g in range(n_groups)]
    return sorted(cliques)


def connected_groups(graph: nx.Graph) -> list[tuple[int, ...]]:
    """The connected components of the communication graph, each sorted, sorted by their smallest node:
    the ``component`` reading of a group (robots that can reach each other, directly or by relay)."""
    return sorted(tuple(sorted(int(i) for i in c)) for c in nx.connected_components(graph))


def team_groups(graph: nx.Graph, reading: str = "clique") -> list[tuple[int, ...]]:
    """The communication groups under ``reading`` (:data:`GROUPINGS`): :func:`clique_cover` or
    :func:`connected_groups`."""
    if reading == "clique":
        return clique_cover(graph)
    if reading == "component":
        return connected_groups(graph)
    raise ValueError(f"unknown grouping {reading!r}; known: {', '.join(GROUPINGS)}")


def clique_cover_lower_bound(graph: nx.Graph) -> int:
    """Size of a greedy independent set: no clique cover has fewer cliques.

    Two robots out of each other's range never share a clique, so the size of any set of
    pairwise unlinked robots bounds the minimum clique cover from below. The set is built
    greedily: repeatedly take the remaining robot with the fewest remaining links (ties to
    the lowest index) and drop its neighbours.

    Parameters
    ----------
    graph
        Undirected graph on nodes ``0..n-1``.

    Returns
    -------
    int
        The size of the independent set found.
    """
    adj = _adjacency(graph)
    alive = np.ones(len(adj), dtype=bool)
    degree = adj.sum(axis=1)  # links to robots still alive
    size = 0
    while alive.any():
        v = int(np.argmin(np.where(alive, degree, len(adj) + 1)))
        dropped = adj[v] & alive
        dropped[v] = True
        alive[dropped] = False
        degree -= adj[dropped].sum(axis=0)
        size += 1
    return size


# ---------------------------------------------------------------------------------------
# 3-5. Hulls, Voronoi regions, capacity


def convex_hull(points: np.ndarray) -> BaseGeometry:
    """Convex hull of ``(k, 2)`` points (m): a ``Point``, ``LineString`` or ``Polygon``."""
    return MultiPoint(np.asarray(points, dtype=float)).convex_hull


def hull_distances(points: np.ndarray, hulls: Sequence[BaseGeometry]) -> np.ndarray:
    """Exact Euclidean distance (m) from each point to each hull (0 inside a polygon).

    Parameters
    ----------
    points
        ``(M, 2)`` positions.
    hulls
        ``G`` shapely geometries.

    Returns
    -------
    numpy.ndarray
        ``(M, G)`` distances.
    """
    pts = shapely.points(np.asarray(points, dtype=float))
    geoms = np.array(hulls, dtype=object)
    return np.asarray(shapely.distance(pts[:, None], geoms[None, :]), dtype=float)


def nearest_group(distances: np.ndarray) -> np.ndarray:
    """Per row, the column of the smallest distance; exact ties go to the lowest column.

    This is each sensor's generalized Voronoi region (closed regions; a sensor on a
    boundary belongs to the lower-indexed group).
    """
    return np.argmin(distances, axis=1)


def rebalance(distances: np.ndarray, nearest: np.ndarray,
              capacities: Sequence[int]) -> tuple[np.ndarray, list[Move]]:
    """Move sensors out of overfull regions so that every group can visit its sensors.

    Rule: while some group holds more sensors than its capacity, take, over every sensor
    of every overfull group and every group with spare capacity, the pair of smallest
    sensor-to-hull distance (ties: lowest sensor index, then lowest group index) and move
    that sensor to that group.

    Consequences: only overfull groups lose sensors, and each loses exactly its excess; a
    group receives only while it has spare capacity, so it never becomes overfull and no
    sensor moves twice; the number of moves is the total excess, the fewest possible; the
    candidate pairs only ever shrink, so the move distances are non-decreasing.

    Parameters
    ----------
    distances
        ``(M, G)`` sensor-to-hull distances (m).
    nearest
        ``(M,)`` each sensor's starting group (its Voronoi region).
    capacities
        ``G`` most sensors each group can visit (robots x m_max).

    Returns
    -------
    assignment : numpy.ndarray
        ``(M,)`` each sensor's group.
    moves : list of Move
        In the order made.

    Raises
    ------
    ValueError
        If the capacities add up to fewer than ``M``: no plan visits every sensor.
    """
    distances = np.asarray(distances, dtype=float)
    capacity = np.asarray(capacities, dtype=int)
    assignment = np.array(nearest, dtype=int)
    m, n_groups = distances.shape
    if capacity.sum() < m:
        raise ValueError(f"the groups can visit {int(capacity.sum())} sensors in all, fewer than the {m} "
                         "sensors: no plan visits every sensor")
    load = np.bincount(assignment, minlength=n_groups)
    moves: list[Move] = []
    while (load > capacity).any():
        movable = (load > capacity)[assignment]
        spare = load < capacity
        cost = np.where(movable[:, None] & spare[None, :], distances, np.inf)
        s, g = np.unravel_index(int(np.argmin(cost)), cost.shape)  # row-major: sensor, then group
        origin = int(assignment[s])
        moves.append(Move(sensor=int(s), from_group=origin, to_group=int(g),
                          distance_m=float(distances[s, g]), nearest_distance_m=float(distances[s, origin])))
        assignment[s] = g
        load[origin] -= 1
        load[g] += 1
    return assignment, moves


# ---------------------------------------------------------------------------------------
# 6. Boundaries for drawing


def bounding_box(instance: Instance) -> tuple[float, float, float, float]:
    """``(xmin, ymin, xmax, ymax)`` (m) around every robot and sensor, with a margin.

    The margin is :data:`MARGIN_FRACTION` of the larger extent, at least
    :data:`MIN_MARGIN_M`.
    """
    xy = np.vstack([instance.robot_poses()[:, :2], instance.sensor_xy()])
    lo, hi = xy.min(axis=0), xy.max(axis=0)
    margin = max(MARGIN_FRACTION * float((hi - lo).max()), MIN_MARGIN_M)
    return (float(lo[0] - margin), float(lo[1] - margin), float(hi[0] + margin), float(hi[1] + margin))


def _raster_distance(hull: BaseGeometry, xy: np.ndarray) -> np.ndarray:
    """Distance (m) from each of ``(P, 2)`` points to ``hull``, vectorised with numpy.

    The minimum over the hull's boundary segments of the point-to-segment distance, and 0
    inside a polygon: the same quantity as :func:`hull_distances`, an order of magnitude
    faster on a raster of 10^5 points.
    """
    ring = np.asarray(hull.exterior.coords if hull.geom_type == "Polygon" else hull.coords, dtype=float)
    ends = zip(ring, ring) if len(ring) == 1 else zip(ring[:-1], ring[1:])
    best2 = np.full(len(xy), np.inf)
    for (ax, ay), (bx, by) in ends:
        dx, dy = bx - ax, by - ay
        rx, ry = xy[:, 0] - ax, xy[:, 1] - ay
        length2 = dx * dx + dy * dy
        if length2 > 0:
            t = np.clip((rx * dx + ry * dy) / length2, 0.0, 1.0)
            rx -= t * dx
            ry -= t * dy
        np.minimum(best2, rx * rx + ry * ry, out=best2)
    dist = np.sqrt(best2)
    if hull.geom_type == "Polygon":
        dist[shapely.contains_xy(hull, xy[:, 0], xy[:, 1])] = 0.0
    return dist


def voronoi_boundaries(hulls: Sequence[BaseGeometry], bbox: tuple[float, float, float, float],
                       cells: int = DEFAULT_BOUNDARY_CELLS) -> tuple[Boundary, ...]:
    """The generalized Voronoi diagram's boundaries inside ``bbox``, as polylines.

    Method: a regular raster with ``cells`` intervals along the longer side of ``bbox``
    (spacing ``h = longer side / cells``, about the same along the shorter side) holds each
    node's distance to every hull and its nearest hull (the :func:`nearest_group` rule).
    For every pair of groups ``g < h`` whose labels meet on the raster, the boundary is the
    zero contour of ``d(q, H_g) - d(q, H_h)`` traced by marching squares (contourpy) on the
    nodes labelled ``g`` or ``h``; the crossing on each cell edge is linearly interpolated,
    so the polylines lie within about one cell of the true boundary (measured on 150
    random layouts: ``|d(q, H_g) - d(q, H_h)| < 0.7 h`` at every vertex ``q``), and they
    stop up to about one cell short of a point where three regions meet and of the box's
    edge. Where two hulls overlap the overlap belongs to the lower-indexed group, as for
    the sensors.

    Parameters
    ----------
    hulls
        The groups' hulls.
    bbox
        ``(xmin, ymin, xmax, ymax)`` (m).
    cells
        Raster intervals along the longer side of ``bbox`` (>= 2).

    Returns
    -------
    tuple of Boundary
        Sorted by group pair; empty for fewer than two groups.
    """
    import contourpy

    if cells < 2:
        raise ValueError(f"cells must be >= 2, got {cells}")
    if len(hulls) < 2:
        return ()
    xmin, ymin, xmax, ymax = bbox
    spacing = max(xmax - xmin, ymax - ymin) / cells
    xs = np.linspace(xmin, xmax, max(2, round((xmax - xmin) / spacing) + 1))
    ys = np.linspace(ymin, ymax, max(2, round((ymax - ymin) / spacing) + 1))
    gx, gy = np.meshgrid(xs, ys)
    xy = np.column_stack([gx.ravel(), gy.ravel()])
    dist = np.column_stack([_raster_distance(h, xy) for h in hulls]).reshape(len(ys), len(xs), len(hulls))
    label = np.argmin(dist, axis=2)
    pairs: set[tuple[int, int]] = set()
    for a, b in ((label[:, :-1], label[:, 1:]), (label[:-1, :], label[1:, :]),
                 (label[:-1, :-1], label[1:, 1:]), (label[:-1, 1:], label[1:, :-1])):
        differ = a != b
        pairs.update(zip(np.minimum(a, b)[differ].tolist(), np.maximum(a, b)[differ].tolist()))
    out: list[Boundary] = []
    for g, h in sorted(pairs):
        field = np.ma.masked_array(dist[:, :, g] - dist[:, :, h], mask=(label != g) & (label != h))
        generator = contourpy.contour_generator(xs, ys, field, line_type=contourpy.LineType.Separate)
        out.extend(Boundary((g, h), np.asarray(line, dtype=float))
                   for line in generator.lines(0.0) if len(line) >= 2)
    return tuple(out)


# ---------------------------------------------------------------------------------------
# 7. Split and merge


def _sub_instance(instance: Instance, index: int, robots: Sequence[int], sensors: Sequence[int]) -> Instance:
    """A validated instance with only ``robots`` and ``sensors`` of ``instance``."""
    data = instance.model_dump(mode="json", exclude_none=True)
    data["name"] = f"{instance.name or 'instance'}_g{index}"
    data["robots"] = [data["robots"][i] for i in robots]
    data["sensors"] = [data["sensors"][j] for j in sensors]
    data["m_max"] = min(instance.m_max, len(sensors))
    return parse_instance(data, source=f"group {index} of {instance.name or 'instance'}")


def split(instance: Instance, *, groups: str = "clique",
          boundary_cells: int | None = DEFAULT_BOUNDARY_CELLS) -> Partition:
    """Split ``instance`` into communication groups, each with its region's sensors.

    Communication graph, groups (:func:`team_groups`), convex hulls, nearest-hull assignment,
    capacity rebalancing and one sub-instance per group with sensors (see the module docstring).

    Parameters
    ----------
    instance
        A validated instance.
    groups
        The reading of a group (:data:`GROUPINGS`): ``clique`` (default) or ``component``.
    boundary_cells
        Raster resolution for :attr:`Partition.boundaries` (see
        :func:`voronoi_boundaries`); ``None`` skips them (only drawing needs them).

    Returns
    -------
    Partition

    Raises
    ------
    ValueError
        If ``robots x m_max < sensors`` (a validated instance never has this).
    """
    reading = groups
    graph = communication_graph(instance)
    cliques = team_groups(graph, reading)
    xy = instance.robot_poses()[:, :2]
    hulls = [convex_hull(xy[list(c)]) for c in cliques]
    distances = hull_distances(instance.sensor_xy(), hulls)
    nearest = nearest_group(distances)
    assignment, moves = rebalance(distances, nearest, [len(c) * instance.m_max for c in cliques])
    groups = []
    for g, (robots, hull) in enumerate(zip(cliques, hulls)):
        sensors = tuple(int(j) for j in np.flatnonzero(assignment == g))
        groups.append(Group(
            index=g, robots=robots, robot_ids=tuple(instance.robots[i].id for i in robots),
            sensors=sensors, sensor_ids=tuple(instance.sensors[j].id for j in sensors), hull=hull,
            capacity=len(robots) * instance.m_max,
            instance=_sub_instance(instance, g, robots, sensors) if sensors else None))
    bbox = bounding_box(instance)
    boundaries = () if boundary_cells is None else voronoi_boundaries(hulls, bbox, boundary_cells)
    return Partition(groups=tuple(groups), links=tuple(sorted((int(i), int(j)) for i, j in graph.edges)),
                     nearest=tuple(int(g) for g in nearest), assignment=tuple(int(g) for g in assignment),
                     moves=tuple(moves), cover_lower_bound=clique_cover_lower_bound(graph),
                     bbox=bbox, boundaries=boundaries, reading=reading)


def plan_issues(instance: Instance, plan: Mapping[str, Sequence[str]]) -> list[str]:
    """Everything wrong with a team plan: ``[]`` when it visits every sensor exactly once.

    Checks: robot ids and sensor ids exist; no route is longer than ``m_max``; no sensor is
    visited twice (in one route or in two); every sensor is visited.

    Parameters
    ----------
    instance
        The team's instance.
    plan
        Robot id -> sensor ids in visiting order; robots may be absent (no tour).
    """
    issues = []
    robots, sensors = set(instance.robot_ids), set(instance.sensor_ids)
    visits: dict[str, list[str]] = {}
    for robot, route in plan.items():
        if robot not in robots:
            issues.append(f"unknown robot {robot!r}")
        if len(route) > instance.m_max:
            issues.append(f"robot {robot!r} visits {len(route)} sensors, more than m_max {instance.m_max}")
        for sensor in route:
            if sensor not in sensors:
                issues.append(f"robot {robot!r} visits unknown sensor {sensor!r}")
            visits.setdefault(sensor, []).append(robot)
    for sensor in instance.sensor_ids:
        by = visits.get(sensor, [])
        if not by:
            issues.append(f"sensor {sensor!r} is not visited")
        elif len(by) > 1:
            issues.append(f"sensor {sensor!r} is visited {len(by)} times (by {', '.join(by)})")
    return issues


def combine_plans(instance: Instance, plans: Iterable[Mapping[str, Sequence[str]]]) -> tuple[dict[str, list[str]], list[str]]:
    """The union of the groups' plans and everything wrong with it (``[]``: a valid team plan).

    Returns every robot of ``instance``, in its order, -> its route (``[]`` if it has none),
    and the issues: a robot in two plans, unknown ids, a route longer than ``m_max``, a
    sensor visited twice or not at all.
    """
    merged: dict[str, list[str]] = {}
    issues = []
    for k, plan in enumerate(plans):
        for robot, route in plan.items():
            if robot in merged:
                issues.append(f"robot {robot!r} has a route in more than one plan (again in plan {k})")
                merged[robot] = merged[robot] + list(route)
            else:
                merged[robot] = list(route)
    issues += plan_issues(instance, merged)
    order = {rid: merged.get(rid, []) for rid in instance.robot_ids}
    order.update({rid: r for rid, r in merged.items() if rid not in order})
    return order, issues


def merge_plans(instance: Instance, plans: Iterable[Mapping[str, Sequence[str]]]) -> dict[str, list[str]]:
    """The team's plan: the union of the groups' plans, checked (:func:`combine_plans`).

    Raises
    ------
    PlanError
        Listing every issue of :func:`combine_plans`.
    """
    merged, issues = combine_plans(instance, plans)
    if issues:
        raise PlanError(issues)
    return merged
