"""What the PyVRP and OR-Tools peers share: the routing graphs, integer costs, decoding and repair.

A practitioner hands our problem to a vehicle-routing solver as a multi-depot VRP: robot
``r`` is vehicle ``r``, starting and ending at its own depot (its home), with capacity
``m_max`` sensors. What the VRP cannot hold is our cost: a segment's energy depends on
*three* consecutive nodes (the heading rule of :mod:`mes_bench.tours`). Two cost models:

``line``
    Nodes: the ``N`` depots, then the ``M`` sensors. Arc ``i -> j`` costs the straight-line
    rest-to-rest energy of the Euclidean distance (:func:`mes_bench.energy.analytic.line_energy`
    with the planner's energy model), plus the stop at ``j`` (v2 dwell): a relaxation (no
    turns, no heading) whose tours cost the same either way round, so a returned tour's
    direction is arbitrary.
``arc-state``
    Exact costs. Nodes: the depots, then *arc-states* ``(i -> j)``, "at ``j``, arrived from
    ``i``": ``(H_r -> s)`` for each robot ``r`` and sensor ``s`` (its first sensor), then
    ``(s -> t)`` for each ordered pair of distinct sensors; sensor ``s`` is visited through
    exactly one of its ``N + M - 1`` copies (PyVRP client groups, OR-Tools disjunctions).
    The arc ``(i -> j) -> (j -> k)`` costs ``E(i, j, k)``, the segment ``i -> j`` with the
    heading at ``j`` toward ``k`` (:meth:`~mes_bench.routes.RouteOracle.segment_energy`, one
    batch for every segment needed); the depot arc ``H_r -> (H_r -> s)`` costs 0 (the first
    segment, with the robot's start heading, is paid when its successor is known), and the
    way home ``(i -> j) -> H_r`` costs ``E_r(i, j, H) + E_r(j, H, none)`` (into the last
    sensor heading home, then the straight segment home). A route of such *consistent* arcs
    ``H_r, (H_r -> s_1), (s_1 -> s_2), ..., (s_{k-1} -> s_k), H_r`` costs exactly its tour's
    energy (up to rounding). Size: ``N + N M + M (M - 1)`` nodes (no pairs when ``m_max = 1``).

    *Inconsistent* arcs, into a state whose tail is not where the route is (``(i -> j) ->
    (j' -> k)`` with ``j' != j``, a first state not right after its own depot), are not
    forbidden but cost what leaving ``(i -> j)`` for ``k`` costs plus a penalty ``P``, the
    largest consistent arc: ``cost = E(i, j, k) + P`` (``2 P`` where no consistent route
    needs the entry, e.g. interior segments when ``m_max <= 2``). Then every route costs at
    least the energy of the tour it decodes to (the sensors at the heads, in order): a
    position whose state claims a wrong predecessor is priced from that predecessor, off by
    at most ``P`` from the truth, and pays ``P``. So the optimum of the graph is the optimum
    of our problem, and the peer's objective bounds the energy of what it returns. Forbidding
    those arcs instead left the local searches stuck (measured, docs/peers.md): a move of one
    sensor changes three states at once, and every intermediate step crossed a forbidden arc.

**Integer costs.** Both peers take integer arc costs. Every allowed arc is scaled by
``scale = UNITS / (largest allowed arc)`` and rounded to the nearest integer, so each arc is
off by at most ``1 / (2 scale)`` J. A plan has at most ``M + N`` arcs of nonzero cost, so
the plan optimal under the rounded costs is at most ``(M + N) / scale`` J above the
optimum under the exact ones (:func:`integer_costs` returns that bound; with
:data:`UNITS` ``= 10^7`` it is ``(M + N) 10^-7`` of the largest arc).

**Battery budgets** (v2) are a second capacity on the graph's integer costs, each robot's
budget in the same units (:func:`with_budgets`: PyVRP's ``max_distance``, OR-Tools' energy
dimension). On the ``line`` graph the costs are a relaxation, so a plan within them may still
break a budget in exact energies: :func:`budget_repair` moves sensors off such tours where
another robot has room and budget, and a plan it cannot mend is flagged (not acceptable).

**After the peer.** The returned routes are decoded to tours (the sensor at the head of
each node), repaired where the peer broke a constraint (:func:`repair`: a sensor visited
twice keeps its first visit, an overfull tour drops the sensors whose removal saves the
most, a missing sensor goes where it costs least), each tour priced by the route oracle
forward and reversed in one batch and the cheaper kept (:func:`cheaper_directions`). The
energy of a plan is always the oracle's, never the peer's objective (which is kept in
``info`` for comparison).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field, replace
from importlib import import_module

import numpy as np

from mes_bench.problem import Problem
from mes_bench.solving.base import SolverBase, skip_reason
from mes_bench.solving.contract import Budget, make_solution
from mes_bench.solving.stop import Deadline
from mes_bench.tours import home_code, none_code

COST_MODELS = ("auto", "line", "arc-state")
#: The largest allowed arc is scaled to this many integer units.
UNITS = 10 ** 7
#: Forbidden arcs cost this many times ``(M + N + 1)`` times :data:`UNITS`: more than any plan
#: of allowed arcs.
FORBIDDEN_FACTOR = 4
#: ``auto`` picks ``arc-state`` up to this many arc-state nodes (``N + N M + M (M - 1)``),
#: measured (docs/peers.md): beyond it the peers' search on the larger graph loses more
#: than the exact costs gain at the time limits benchmarked.
AUTO_MAX_NODES = 1200
#: ``auto`` picks ``arc-state`` only if building it (planning the segments the oracle does not
#: know yet, filling the arcs) is predicted to take at most this share of the time left.
AUTO_BUILD_SHARE = 0.25
#: Predicted seconds per arc (entry of the ``n x n`` matrix) to build the arc-state graph and
#: hand it to a peer (layout, costs, integers, the peer's model), measured at 10 x 20 and
#: 10 x 30 on a loaded 2-core machine (about 1e-6 s; docs/peers.md).
BUILD_S_PER_ENTRY = 1e-6
#: ``auto`` picks ``line`` below this time limit (s): measured on instances/random/r5x8_m3 at
#: 0.1 s, arc-state (graph, warm start, search) returned no plan where line returned one; at
#: 1 s on a generated 4 x 12 (m_max 4) instance, probing the planner's speed for the
#: arc-state decision took the whole second in a fresh process (the planner's first call) and
#: left none for the line model.
AUTO_MIN_TIME_S = 2.0
#: Share of the peer's time the line model gets when it warm-starts the arc-state search.
WARM_SHARE = 0.25
#: Time kept back from the peer for decoding, repair and pricing: this share of the budget,
#: at least :data:`MIN_MARGIN_S`, plus the predicted pricing time.
MARGIN_SHARE = 0.05
MIN_MARGIN_S = 0.02
#: Seconds per segment assumed for a planner that declares no ``segment_s`` (the cost-model choice), and
#: for the margin's pricing estimate before the oracle has planned any segment.
DEFAULT_SEGMENT_S = 1e-3

#: The extra that brings the peers (pyproject.toml).
EXTRA = "peers"


def missing_package(module: str, pip_name: str) -> str | None:
    """Why ``module`` cannot be imported (a reason naming the package and the extra), or ``None``."""
    try:
        import_module(module)
    except ImportError as exc:
        return (f"the {pip_name} package is not installed ({exc}); install the `{EXTRA}` extra: "
                f"pip install -e \".[{EXTRA}]\"")
    return None


def arc_state_nodes(n_robots: int, n_sensors: int) -> int:
    """Nodes of the arc-state graph: ``N`` depots, ``N M`` first states, ``M (M - 1)`` pairs."""
    return n_robots + n_robots * n_sensors + n_sensors * (n_sensors - 1)


# -- graphs ------------------------------------------------------------------------------------
@dataclass
class Graph:
    """A routing graph: depots ``0..N-1`` (vehicle ``r`` starts and ends at node ``r``), then clients.

    Attributes
    ----------
    model
        ``"line"`` or ``"arc-state"``.
    cost
        ``(n, n)`` arc costs, J; ``inf`` where an arc is forbidden.
    head
        ``(n,)`` the sensor each node visits (``-1`` for depots).
    robot
        ``(n,)`` the only vehicle allowed at a node (``-1``: any; depot ``r``: ``r``).
    xy
        ``(n, 2)`` a position per node (its head sensor's, the home for a depot): PyVRP wants one.
    groups
        For ``arc-state``: the client nodes of each sensor (exactly one is visited); ``None``
        for ``line`` (every client node is a sensor, visited once).
    n_depots
        ``N``.
    segments
        Segment energies read from the oracle to build it (0 for ``line``).
    planned
        Of those, the ones the planner had to plan (not in the oracle's memo).
    penalty
        ``arc-state``: the penalty ``P`` of an inconsistent arc (J).
    """

    model: str
    cost: np.ndarray
    head: np.ndarray
    robot: np.ndarray
    xy: np.ndarray
    groups: list[np.ndarray] | None
    n_depots: int
    segments: int = 0
    planned: int = 0
    penalty: float = 0.0

    @property
    def n(self) -> int:
        return len(self.head)


def _energy_model(oracle):
    return getattr(oracle.planner, "energy", None) or oracle.instance.energy_model()


def line_graph(oracle) -> Graph:
    """The ``line`` graph: depots at the homes, sensors as clients, straight-line energies."""
    from mes_bench.energy.analytic import line_energy

    N, M = oracle.n_robots, oracle.n_sensors
    xy = np.vstack([oracle.homes[:, :2], oracle.sensor_xy]).astype(float)
    d = np.hypot(xy[:, None, 0] - xy[None, :, 0], xy[:, None, 1] - xy[None, :, 1])
    energy, _ = line_energy(_energy_model(oracle), d.reshape(-1))
    cost = np.where(d.reshape(-1) > 0, energy, 0.0).reshape(d.shape)
    if oracle.dwell_j is not None:  # v2: an arc into a sensor stops there, as the oracle's segments do (so
        cost[:, N:] += oracle.dwell_j[:M][None, :]  # a route's cost bounds its tour's energy, budgets and all)
    cost[:N, :N] = np.inf  # depot to another depot: never an arc of a route
    cost[np.arange(N), np.arange(N)] = 0.0  # an idle vehicle
    head = np.concatenate([np.full(N, -1), np.arange(M)]).astype(np.int64)
    robot = np.concatenate([np.arange(N), np.full(M, -1)]).astype(np.int64)
    return Graph("line", cost, head, robot, xy, None, N)


@dataclass
class ArcStateLayout:
    """Nodes of the arc-state graph and the segments its arcs cost (no energies yet).

    Node codes for heads and tails: sensors ``0..M-1``, robot ``r``'s home ``M + r``. A
    depot's head is its home; a first state ``(H_r -> s)`` has tail ``M + r``, head ``s``;
    a pair ``(s -> t)`` tail ``s``, head ``t``. ``base`` has one column per head sensor
    ``u`` (``0..M-1``) and one per depot (``M + r``): ``base[x, u]`` is what leaving node
    ``x`` for a node with head ``u`` costs, ``base[x, M + r]`` what going home to depot
    ``r`` costs; :attr:`segments` says which segments each entry sums.
    """

    N: int
    M: int
    m_max: int
    head: np.ndarray
    tail: np.ndarray
    robot: np.ndarray
    # entries of base (row, column) and their segments (robot, a, b, c); an entry's value is
    # the sum of its segments' energies; entries without segments are stand-ins (inconsistent)
    entry_row: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.int64))
    entry_col: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.int64))
    seg: np.ndarray = field(default_factory=lambda: np.zeros((0, 4), dtype=np.int64))
    seg_entry: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.int64))

    @property
    def n(self) -> int:
        return len(self.head)

    def first(self, r, s):
        return self.N + np.asarray(r) * self.M + np.asarray(s)

    def pair(self, s, t):
        s, t = np.asarray(s), np.asarray(t)
        return self.N + self.N * self.M + s * (self.M - 1) + np.where(t < s, t, t - 1)


def arc_state_layout(N: int, M: int, m_max: int) -> ArcStateLayout:
    """Nodes of the arc-state graph and the segments of every consistent arc (module docstring).

    Only what a consistent route of at most ``m_max`` sensors can use gets segments: the way
    home of a first state always; from ``m_max = 2`` the pairs, ``(H_r -> s) -> (s -> t)``
    and the way home of a pair; from ``m_max = 3`` ``(s -> t) -> (t -> u)``.
    """
    k = min(m_max, M)
    H, NONE = home_code(M), none_code(M)
    rr, ss = (x.reshape(-1) for x in np.meshgrid(np.arange(N), np.arange(M), indexing="ij"))
    if k >= 2:
        ps, pt = (x.reshape(-1) for x in np.meshgrid(np.arange(M), np.arange(M), indexing="ij"))
        off = ps != pt
        ps, pt = ps[off], pt[off]  # ordered pairs, s-major: the order of ArcStateLayout.pair
    else:
        ps = pt = np.zeros(0, dtype=np.int64)
    head = np.concatenate([M + np.arange(N), ss, pt]).astype(np.int64)
    tail = np.concatenate([np.full(N, -1), M + rr, ps]).astype(np.int64)
    robot = np.concatenate([np.arange(N), rr, np.full(len(ps), -1)]).astype(np.int64)
    lay = ArcStateLayout(N, M, m_max, head, tail, robot)
    rows, cols, segs, seg_entry = [], [], [], []

    def add(row, col, seg_list):
        """Entries base[row, col] (arrays), each the sum of its segments ((robot, a, b, c) arrays)."""
        base = sum(len(x) for x in rows)
        rows.append(np.asarray(row, dtype=np.int64).reshape(-1))
        cols.append(np.broadcast_to(np.asarray(col, dtype=np.int64), rows[-1].shape).copy())
        idx = base + np.arange(len(rows[-1]))
        for robot_, a, b, c in seg_list:
            segs.append(np.column_stack([np.broadcast_to(np.asarray(x, dtype=np.int64), idx.shape)
                                         for x in (robot_, a, b, c)]))
            seg_entry.append(idx)

    # (H_r -> s) home: E_r(H, s, H) + E_r(s, H, none)
    add(lay.first(rr, ss), M + rr, [(rr, H, ss, H), (rr, ss, H, NONE)])
    if k >= 2:
        # (H_r -> s) then head t: E_r(H, s, t)
        fr, fs, ft = (x.reshape(-1) for x in np.meshgrid(np.arange(N), np.arange(M), np.arange(M), indexing="ij"))
        sel = fs != ft
        fr, fs, ft = fr[sel], fs[sel], ft[sel]
        add(lay.first(fr, fs), ft, [(fr, H, fs, ft)])
        # (s -> t) home to depot r: E_r(s, t, H) + E_r(t, H, none)
        br, bp = (x.reshape(-1) for x in np.meshgrid(np.arange(N), np.arange(len(ps)), indexing="ij"))
        bs, bt = ps[bp], pt[bp]
        add(lay.pair(bs, bt), M + br, [(br, bs, bt, H), (br, bt, H, NONE)])
    if k >= 3:
        # (s -> t) then head u: E(s, t, u), u not in {s, t}
        a, b, c = (x.reshape(-1) for x in np.meshgrid(np.arange(M), np.arange(M), np.arange(M), indexing="ij"))
        sel = (a != b) & (b != c) & (a != c)
        a, b, c = a[sel], b[sel], c[sel]
        add(lay.pair(a, b), c, [(np.zeros_like(a), a, b, c)])
    # a depot starts for free, and an idle vehicle costs nothing
    add(np.arange(N), M + np.arange(N), [])
    dr, du = (x.reshape(-1) for x in np.meshgrid(np.arange(N), np.arange(M), indexing="ij"))
    add(dr, du, [])
    lay.entry_row = np.concatenate(rows)
    lay.entry_col = np.concatenate(cols)
    lay.seg = np.concatenate(segs) if segs else np.zeros((0, 4), dtype=np.int64)
    lay.seg_entry = np.concatenate(seg_entry) if seg_entry else np.zeros(0, dtype=np.int64)
    return lay


def unique_segments(lay: ArcStateLayout) -> tuple[np.ndarray, np.ndarray]:
    """The distinct segments of a layout ``(U, 4)`` and, per layout segment, its row among them."""
    if len(lay.seg) == 0:
        return lay.seg, np.zeros(0, dtype=np.int64)
    base = max(lay.N, lay.M + 2)
    key = ((lay.seg[:, 0] * base + lay.seg[:, 1]) * base + lay.seg[:, 2]) * base + lay.seg[:, 3]
    ukey, inverse = np.unique(key, return_inverse=True)
    uniq = np.stack([ukey // base ** 3, (ukey // base ** 2) % base, (ukey // base) % base, ukey % base], axis=1)
    return uniq, inverse.reshape(-1)


def missing_segments(oracle, segs: np.ndarray) -> np.ndarray:
    """Boolean mask: which segments ``(robot, a, b, c)`` the oracle has not planned yet."""
    if len(segs) == 0:
        return np.zeros(0, dtype=bool)
    kind, idx = oracle.memo.keys(segs[:, 0], segs[:, 1], segs[:, 2], segs[:, 3])
    return np.isnan(oracle.memo.get(kind, idx))


def arc_state_costs(lay: ArcStateLayout, seg_energy: np.ndarray, inverse: np.ndarray) -> tuple[np.ndarray, float]:
    """The ``(n, n)`` arc costs of the arc-state graph from its segments' energies, and the penalty.

    ``cost[x, y] = base[x, column of y] + P [tail(y) != head(x)]`` (a depot has no tail);
    ``P`` is the largest consistent arc, and entries no consistent route uses (no segments)
    cost ``2 P`` (module docstring: why every plan then costs at least its energy).
    """
    n, M, N = lay.n, lay.M, lay.N
    value = np.zeros(len(lay.entry_row))
    np.add.at(value, lay.seg_entry, seg_energy[inverse])
    has_seg = np.zeros(len(lay.entry_row), dtype=bool)
    has_seg[lay.seg_entry] = True
    P = float(value.max()) if len(value) else 0.0
    P = P if P > 0 else 1.0
    base = np.full((n, M + N), 2 * P)
    base[lay.entry_row, lay.entry_col] = value  # free entries (depot starts) are 0
    col = np.where(np.arange(n) < N, M + np.arange(n), lay.head)  # depot r: column M + r; state: its head
    cost = base[:, col]
    mismatch = (lay.tail[None, :] != lay.head[:, None]) & (np.arange(n) >= N)[None, :]
    cost += P * mismatch
    return cost, P


def arc_state_graph(oracle, lay: ArcStateLayout, segs: np.ndarray, inverse: np.ndarray) -> Graph:
    """The arc-state graph: every segment's energy from the oracle (one batch), then the arc costs."""
    missing = int(missing_segments(oracle, segs).sum())
    energy = oracle.segment_energy(segs[:, 0], segs[:, 1], segs[:, 2], segs[:, 3]) if len(segs) else np.zeros(0)
    cost, penalty = arc_state_costs(lay, energy, inverse)
    N, M = lay.N, lay.M
    head = np.where(np.arange(lay.n) < N, -1, lay.head)
    pos = np.vstack([oracle.sensor_xy, oracle.homes[:, :2]])
    xy = pos[lay.head]
    groups = [N + np.flatnonzero(head[N:] == s) for s in range(M)]
    graph = Graph("arc-state", cost, head, lay.robot.copy(), xy, groups, N, segments=len(segs), planned=missing)
    graph.penalty = penalty
    return graph


# -- integer costs -----------------------------------------------------------------------------
@dataclass(frozen=True)
class IntegerCosts:
    """``matrix`` (int64) = round(cost x ``scale``), forbidden arcs ``forbidden``; ``bound_j``: the
    most the rounding can cost a plan's optimality (J)."""

    matrix: np.ndarray
    scale: float
    forbidden: int
    bound_j: float
    #: battery budgets (v2) in the same units, one per vehicle (``None``: no budgets; a robot without one:
    #: the largest int64), floored: a route of arcs within it is within the budget on this graph's costs
    budgets: np.ndarray | None = None


def with_budgets(costs: IntegerCosts, batteries_j: np.ndarray) -> IntegerCosts:
    """``costs`` carrying the robots' battery budgets in its units (:attr:`IntegerCosts.budgets`)."""
    b = np.asarray(batteries_j, dtype=float)
    if not np.isfinite(b).any():
        return costs
    top = np.iinfo(np.int64).max
    units = np.where(np.isfinite(b), np.floor(np.where(np.isfinite(b), b, 0.0) * costs.scale), top)
    return replace(costs, budgets=np.minimum(units, top).astype(np.int64))


def integer_costs(graph: Graph, n_robots: int, n_sensors: int) -> IntegerCosts:
    """Scale and round the arc costs (module docstring: the rounding bound)."""
    finite = np.isfinite(graph.cost)
    top = float(graph.cost[finite].max()) if finite.any() else 0.0
    scale = UNITS / top if top > 0 else 1.0
    forbidden = FORBIDDEN_FACTOR * (n_robots + n_sensors + 1) * UNITS
    matrix = np.where(finite, np.rint(np.where(finite, graph.cost, 0.0) * scale), forbidden).astype(np.int64)
    np.fill_diagonal(matrix, 0)  # no route uses a loop; PyVRP wants a zero diagonal
    return IntegerCosts(matrix, scale, int(forbidden), (n_robots + n_sensors) / scale)


# -- plans -------------------------------------------------------------------------------------
def decode(graph: Graph, routes: list[list[int]]) -> list[list[int]]:
    """Tours (sensor indices) of one node route per vehicle (client nodes only, in order)."""
    return [[int(graph.head[v]) for v in route] for route in routes]


def arc_state_route(N: int, M: int, robot: int, tour) -> list[int]:
    """The arc-state nodes of one tour of ``robot``: ``(H_r -> s_1), (s_1 -> s_2), ...``."""
    if len(tour) == 0:
        return []
    nodes = [N + robot * M + int(tour[0])]
    for s, t in zip(tour[:-1], tour[1:]):
        nodes.append(N + N * M + int(s) * (M - 1) + (int(t) if t < s else int(t) - 1))
    return nodes


def route_cost(cost: np.ndarray, robot: int, nodes) -> float:
    """The cost of one route ``robot, nodes..., robot`` under an arc cost matrix."""
    seq = [robot, *nodes, robot]
    return float(sum(cost[a, b] for a, b in zip(seq[:-1], seq[1:])))


def _valid_plan(tours, n_sensors: int, m_max: int) -> bool:
    flat = [s for t in tours for s in t]
    return sorted(flat) == list(range(n_sensors)) and all(len(t) <= m_max for t in tours)


def insertions(tours: list[list[int]], s: int, m_max: int) -> tuple[list[int], list[list[int]]]:
    """Every insertion of sensor ``s`` into a tour with room: ``(robot of each, the tour with s inserted)``."""
    robots, cands = [], []
    for r, t in enumerate(tours):
        if len(t) < m_max:
            for pos in range(len(t) + 1):
                robots.append(r)
                cands.append(t[:pos] + [s] + t[pos:])
    return robots, cands


def repair(oracle, tours: list[list[int]], m_max: int) -> tuple[list[list[int]], dict]:
    """A plan that visits every sensor once within ``m_max`` per robot, from one that may not.

    Returns the repaired tours and what was done (``duplicates``, ``dropped``, ``inserted``:
    counts; all 0 when the plan was already valid). Repairs are priced by the oracle: an
    overfull tour drops, one at a time, the sensor whose removal saves the most; each missing
    sensor is inserted at the cheapest position of a robot with room (lowest sensor first).
    """
    M = oracle.n_sensors
    seen: set[int] = set()
    out: list[list[int]] = []
    dupes = 0
    for t in tours:
        keep = []
        for s in t:
            if s in seen:
                dupes += 1
                continue
            seen.add(s)
            keep.append(s)
        out.append(keep)
    dropped = 0
    for r, t in enumerate(out):
        while len(t) > m_max:
            cands = [t[:i] + t[i + 1:] for i in range(len(t))]
            e = oracle.tour_energies(r, Problem.padded(cands))
            i = int(np.argmin(e))
            seen.discard(t[i])
            t = cands[i]
            dropped += 1
        out[r] = t
    inserted = 0
    for s in [s for s in range(M) if s not in seen]:
        robots, cands = insertions(out, s, m_max)
        if not cands:
            break  # no room left: the plan stays unacceptable (cannot happen for valid instances)
        robots_a = np.asarray(robots, dtype=np.int64)
        base = oracle.tour_energies(np.arange(len(out)), Problem.padded(out))
        delta = oracle.tour_energies(robots_a, Problem.padded(cands)) - base[robots_a]
        j = int(np.argmin(delta))
        out[robots[j]] = cands[j]
        inserted += 1
    return out, {"duplicates": dupes, "dropped": dropped, "inserted": inserted}


def budget_repair(oracle, tours: list[tuple[int, ...]], m_max: int, batteries_j: np.ndarray, deadline=None):
    """A plan within the battery budgets where moving sensors makes one, from one that may break them.

    Each tour over its robot's budget (exact energies, the oracle's) drops, one at a time, the sensor
    whose removal saves the most until it fits; each dropped sensor then goes to the cheapest position
    (over every robot with room) that keeps that robot within its budget, or, where none does, to the
    cheapest position at all (the plan then stays over a budget and is flagged by the caller). Returns
    the tours and ``{"budget_dropped", "budget_unplaced", "budget_stopped"}``. ``deadline`` is checked
    before each move (each prices new tours, planning their segments on a cold oracle: 11 tours over
    budget on ``mule_67x200`` took 1.5 s past a 4 s limit); once it has expired the repair stops and the
    plan it was given is returned as it was (complete, and flagged where it breaks a budget).
    """
    B = np.asarray(batteries_j, dtype=float)
    out = [list(t) for t in tours]
    energy = oracle.tour_energies(np.arange(len(out)), Problem.padded(out))

    def stopped():
        return {"budget_dropped": 0, "budget_unplaced": 0, "budget_stopped": True}

    dropped: list[int] = []
    for r in np.flatnonzero(energy > B):
        t = out[r]
        while t and energy[r] > B[r]:
            if deadline is not None and deadline.expired():
                return [tuple(t) for t in tours], stopped()
            cands = [t[:i] + t[i + 1:] for i in range(len(t))]
            e = oracle.tour_energies(np.full(len(cands), r), Problem.padded(cands))
            i = int(np.argmin(e))
            dropped.append(t[i])
            t, energy[r] = cands[i], float(e[i])
        out[int(r)] = t
    unplaced = 0
    for s in dropped:
        if deadline is not None and deadline.expired():
            return [tuple(t) for t in tours], stopped()
        robots, cands = insertions(out, s, m_max)
        if not cands:
            break
        rob = np.asarray(robots, dtype=np.int64)
        e = oracle.tour_energies(rob, Problem.padded(cands))
        fits = e <= B[rob]
        delta = np.where(fits, e - energy[rob], np.inf)
        if not fits.any():
            unplaced += 1
            delta = e - energy[rob]
        j = int(np.argmin(delta))
        out[robots[j]], energy[robots[j]] = cands[j], float(e[j])
    return [tuple(t) for t in out], {"budget_dropped": len(dropped), "budget_unplaced": unplaced,
                                     "budget_stopped": False}


def cheaper_directions(oracle, tours: list[list[int]]) -> tuple[list[tuple[int, ...]], int, np.ndarray]:
    """Each tour priced forward and reversed by the oracle (one batch); the cheaper kept (ties: forward).

    Returns the tours, how many were reversed, and ``(N, 2)`` energies (forward, reversed).
    """
    n = len(tours)
    both = [list(t) for t in tours] + [list(reversed(t)) for t in tours]
    e = oracle.tour_energies(np.concatenate([np.arange(n), np.arange(n)]), Problem.padded(both)).reshape(2, n).T
    rev = e[:, 1] < e[:, 0]
    out = [tuple(reversed(t)) if rev[i] else tuple(t) for i, t in enumerate(tours)]
    return out, int(rev.sum()), e


# -- the shared solver ---------------------------------------------------------------------------
class PeerSolver(SolverBase):
    """A vehicle-routing solver as a peer: build a graph, run the peer, decode, repair, price.

    Subclasses set ``package`` (module, pip name) and implement :meth:`_run`.
    """

    kind = "heuristic"
    needs_table = False
    honours_budgets = True  # a capacity on the graph's costs, then budget_repair on the exact energies
    package: tuple[str, str] = ("", "")

    def __init__(self, **options):
        super().__init__(**options)
        if not isinstance(self.options["warm_start"], bool):
            raise ValueError(f"solver {self.name!r}: warm_start must be true or false, got {self.options['warm_start']!r}")
        if self.options["cost_model"] not in COST_MODELS:
            raise ValueError(f"solver {self.name!r}: cost_model must be one of {', '.join(COST_MODELS)}, "
                             f"got {self.options['cost_model']!r}")

    def skip(self, problem: Problem) -> str | None:
        reason = missing_package(*self.package)
        if reason is not None:
            return f"{self.name}: {reason}"
        if problem.oracle is None:
            return f"{self.name} prices its plans through the route oracle, and this problem has none"
        return None

    # -- hooks -----------------------------------------------------------------------------------
    def _run(self, graph: Graph, costs: IntegerCosts, m_max: int, time_s: float | None, seed: int,
             initial: list[list[int]] | None = None):
        """Run the peer: ``(routes | None, stopped_by, info)``; ``routes`` one list of client nodes
        per vehicle, ``stopped_by`` ``"time_limit"`` or the peer's own criterion; ``initial``:
        routes (client nodes per vehicle) to start from."""
        raise NotImplementedError

    def _count_limited(self) -> bool:
        """Whether the peer stops by itself without a time limit (an iteration or solution cap)."""
        raise NotImplementedError

    def is_anytime(self) -> bool:
        """Without a count cap the search runs until its time limit."""
        return not self._count_limited()

    # -- the cost model --------------------------------------------------------------------------
    def _choose(self, problem: Problem, deadline: Deadline) -> tuple[str, str, object]:
        """``(model, why, prepared)``: the cost model to use and, for arc-state, its layout and
        segments (prepared here so that the segments are planned once).

        ``auto`` takes ``line`` when the time limit is below :data:`AUTO_MIN_TIME_S`, and
        ``arc-state`` when the graph has at most :data:`AUTO_MAX_NODES` nodes and building it
        is predicted to take at most :data:`AUTO_BUILD_SHARE` of the time limit:
        :data:`BUILD_S_PER_ENTRY` per arc plus, for every distinct segment of the graph, the
        seconds per segment the planner declares (``segment_s``, :mod:`mes_bench.paths`;
        :data:`DEFAULT_SEGMENT_S` where it declares none). The choice reads neither the clock nor
        what the oracle already holds, so it is the same on every machine and in every run.
        ``arc-state`` asked for is built when the prediction fits in 90% of the time limit, else
        the solve ends without a plan.
        """
        opt = self.options["cost_model"]
        N, M, k = problem.n_robots, problem.n_sensors, problem.m_max
        nodes = arc_state_nodes(N, M) if k >= 2 else N + N * M
        limit = deadline.limit_s
        if opt == "line":
            return "line", "asked for", None
        if opt == "auto" and limit is not None and limit < AUTO_MIN_TIME_S:
            return "line", f"auto: the time limit is below {AUTO_MIN_TIME_S} s", None
        if opt == "auto" and nodes > AUTO_MAX_NODES:
            return "line", f"auto: the arc-state graph would have {nodes} nodes, more than {AUTO_MAX_NODES}", None
        share = AUTO_BUILD_SHARE if opt == "auto" else 0.9
        arcs_s = BUILD_S_PER_ENTRY * nodes * nodes
        if limit is not None and arcs_s > share * limit:
            text = (f"building the {nodes}-node arc-state graph is predicted to take {arcs_s:.2g} s, more than "
                    f"{share:.0%} of the {limit:.2g} s limit")
            return ("line", f"auto: {text}", None) if opt == "auto" else ("none", text, None)
        lay = arc_state_layout(N, M, k)
        segs, inverse = unique_segments(lay)
        why = "asked for" if opt == "arc-state" else f"auto: {nodes} nodes, at most {AUTO_MAX_NODES}"
        if limit is not None:
            per = float(getattr(problem.oracle.planner, "segment_s", DEFAULT_SEGMENT_S))
            predicted = len(segs) * per + arcs_s
            if predicted > share * limit:
                text = (f"planning the arc-state graph's {len(segs)} segments at the {per:.2g} s each its planner "
                        f"declares, with the arcs, is predicted to take {predicted:.2g} s, more than {share:.0%} "
                        f"of the {limit:.2g} s limit")
                return ("line", f"auto: {text}", None) if opt == "auto" else ("none", text, None)
        return "arc-state", why, (lay, segs, inverse)

    def _pricing_estimate(self, oracle, n_segments: int) -> float:
        """Predicted seconds to price ``n_segments`` segments: the share the oracle does not hold
        yet (``segments_stored / segments_possible``; none when it was seeded from a full table),
        at its measured planning speed (:data:`DEFAULT_SEGMENT_S` before any was planned)."""
        st = oracle.stats()
        per = st["planning_s"] / st["segments_planned"] if st["segments_planned"] else DEFAULT_SEGMENT_S
        unknown = 1.0 - float(st.get("share_of_possible", 0.0))
        return per * n_segments * max(0.0, unknown)

    def _warm_start(self, oracle, graph: Graph, m_max: int, time_s: float | None, seed: int,
                    line_budgets: np.ndarray):
        """The line model's plan as arc-state routes, each tour in its cheaper direction (exact
        costs of the arc-state graph): ``(routes | None, info)``; ``None`` if the line plan is not
        a valid plan (the arc-state search then starts from the peer's own first solution)."""
        t = time.perf_counter()
        line = line_graph(oracle)
        lc = with_budgets(integer_costs(line, oracle.n_robots, oracle.n_sensors), line_budgets)
        share = None if time_s is None else WARM_SHARE * time_s
        routes, stopped, run_info = self._run(line, lc, m_max, share, seed, None)
        info = {"stopped_by": stopped, "seconds": None, **{k: v for k, v in run_info.items() if k != "peer_objective"}}
        valid = routes is not None and _valid_plan(decode(line, routes), oracle.n_sensors, m_max)
        info["valid"] = bool(valid)
        out = None
        if valid:
            out, energy = [], 0.0
            for r, tour in enumerate(decode(line, routes)):
                cands = [arc_state_route(graph.n_depots, oracle.n_sensors, r, t) for t in (tour, tour[::-1])]
                costs_ = [route_cost(graph.cost, r, c) for c in cands]
                j = int(np.argmin(costs_))
                out.append(cands[j])
                energy += costs_[j]
            info["energy_j"] = energy
        info["seconds"] = time.perf_counter() - t
        return out, info

    @staticmethod
    def _line_budgets(problem: Problem) -> np.ndarray:
        """The budgets the peer gets on the ``line`` relaxation's costs: scaled by the instance's
        bound-to-exact ratio (:func:`~mes_bench.solvers._ruin.bound_ratio`: a plan of line costs within the
        budgets as they are broke them in exact energies on every mule instance of the library). On the
        exact ``arc-state`` graph the budgets are taken as they are."""
        if not problem.has_budgets:
            return problem.batteries_j
        from mes_bench.solvers._ruin import bound_ratio

        D, H = problem.oracle.set_costs.pair_bounds()
        return problem.batteries_j * bound_ratio(problem, D, H)

    # -- the solve -------------------------------------------------------------------------------
    def solve(self, problem: Problem, *, seed: int, budget: Budget):
        reason = skip_reason(self, problem)
        if reason is not None:  # called directly, not through the runner (which skips first)
            return make_solution(self, problem, "skipped", None, info={"reason": reason})
        deadline = Deadline(budget.time_limit_s)
        if budget.time_limit_s is None and not self._count_limited():
            return make_solution(self, problem, "skipped", None, info={
                "reason": f"{self.name} stops on its time limit alone, and the run has none: give a time limit, "
                          f"or use {self.name}-capped (an iteration or solution cap)"})
        t0 = time.perf_counter()
        oracle = problem.oracle
        N, M, k = problem.n_robots, problem.n_sensors, problem.m_max
        planned0 = oracle.stats()["segments_planned"]
        model, why, prepared = self._choose(problem, deadline)
        info: dict = {"cost_model": model, "cost_model_option": self.options["cost_model"], "cost_model_why": why,
                      "variant": f"cost model {model}"}  # shown in the report's row
        if model == "none":
            return make_solution(self, problem, "no_solution", build_s=time.perf_counter() - t0, info=info)
        graph = line_graph(oracle) if model == "line" else arc_state_graph(oracle, *prepared)
        warm = model == "arc-state" and self.options["warm_start"]  # the warm start runs on the line graph
        line_budgets = self._line_budgets(problem) if model == "line" or warm else None
        costs = with_budgets(integer_costs(graph, N, M), line_budgets if model == "line" else problem.batteries_j)
        build_s = time.perf_counter() - t0
        info.update({"nodes": graph.n, "segments": graph.segments,
                     "segments_planned_for_graph": oracle.stats()["segments_planned"] - planned0,
                     "rounding_bound_j": costs.bound_j})
        time_s = None
        if budget.time_limit_s is not None:
            margin = max(MIN_MARGIN_S, MARGIN_SHARE * budget.time_limit_s)
            margin += self._pricing_estimate(oracle, 2 * (M + N))
            time_s = deadline.remaining() - margin
            if time_s <= 0.005:
                info["reason"] = (f"no time left for the peer after building the {model} graph "
                                  f"({build_s:.3g} s of {budget.time_limit_s:.3g} s)")
                return make_solution(self, problem, "no_solution", build_s=build_s, info=info)
        initial = None
        if warm:
            initial, info["warm_start"] = self._warm_start(oracle, graph, k, time_s, seed, line_budgets)
        t1 = time.perf_counter()
        left = None if time_s is None else time_s - (t1 - t0 - build_s)
        routes, stopped_by, peer_info = self._run(graph, costs, k, left, seed, initial)
        peer_s = time.perf_counter() - t1
        info.update(peer_info)
        info.update({"peer_s": peer_s, "peer_time_limit_s": left, "stopped_by": stopped_by})
        if routes is None:
            info["reason"] = f"{self.name} returned no solution"
            return make_solution(self, problem, "no_solution", build_s=build_s,
                                 solve_s=time.perf_counter() - t0 - build_s, info=info)
        raw = decode(graph, routes)
        info["peer_objective_j"] = sum(float(costs.matrix[a, b]) for a, b in _route_arcs(routes, graph.n_depots)) \
            / costs.scale
        tours, fixes = repair(oracle, raw, k)
        info["repaired"] = fixes
        info["peer_plan_valid"] = not any(fixes.values())
        tours, n_rev, both = cheaper_directions(oracle, tours)
        info["reversed_tours"] = n_rev
        info["energy_as_returned_j"] = float(both[:, 0].sum()) if info["peer_plan_valid"] else None
        if problem.has_budgets:  # the graph's costs are not the energies (line: a relaxation): re-checked
            tours, bfix = budget_repair(oracle, tours, k, problem.batteries_j, deadline)
            info["repaired"].update(bfix)
            if bfix["budget_dropped"]:
                tours, more, _ = cheaper_directions(oracle, [list(t) for t in tours])
                info["reversed_tours"] += more
        status = "time_limit" if stopped_by == "time_limit" else "done"
        return make_solution(self, problem, status, tours=tours, build_s=build_s,
                             solve_s=time.perf_counter() - t0 - build_s, info=info)


def _route_arcs(routes: list[list[int]], n_depots: int):
    """The arcs ``(from node, to node)`` of one route per vehicle (vehicle ``r`` at depot ``r``)."""
    for r, route in enumerate(routes):
        nodes = [r, *route, r]
        yield from zip(nodes[:-1], nodes[1:])


__all__ = ["AUTO_MAX_NODES", "COST_MODELS", "Graph", "IntegerCosts", "PeerSolver", "UNITS", "arc_state_graph",
           "arc_state_layout", "arc_state_nodes", "cheaper_directions", "decode", "integer_costs", "line_graph",
           "missing_package", "repair"]
