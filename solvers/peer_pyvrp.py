"""PyVRP as a peer: our problem as a multi-depot VRP solved by PyVRP's iterated local search.

Each robot is one vehicle type (one vehicle) starting and ending at its own depot, its home;
each client (a sensor for the ``line`` cost model, an arc-state for ``arc-state``) delivers
``demand`` units and a vehicle carries ``demand x m_max``. For ``arc-state`` the copies of
a sensor form one required, mutually exclusive client group (exactly one is visited); the
first states of robot ``r`` can only follow depot ``r`` (every other arc into them is
forbidden). Graphs, integer costs, decoding, repair and pricing: :mod:`mes_bench.solvers._peers`.

**Capacity.** PyVRP treats capacity as a soft constraint: the search visits overfull routes
at a penalty per unit of excess load, adapted between ``PenaltyParams.min_penalty`` and
``max_penalty`` (0.1 and 100,000 in PyVRP 0.14). With unit demand an extra sensor costs
at most 100,000, far below an arc of our integer costs (scaled to 10^7), so the best plan
may violate capacity (it warns with a ``PenaltyBoundWarning`` only at a penalty update,
every 500 solutions, with the penalty at its maximum: short runs violate silently;
docs/peers.md); ``demand = 1000`` makes one excess
sensor cost up to 10^8, ten times the largest arc. A returned plan that still violates
capacity (or misses a sensor) is repaired and flagged in ``info["repaired"]``
(``info["peer_feasible"]`` is PyVRP's own verdict); ``info["penalty_bound_warnings"]``
counts the warnings.

**Stopping and seeds.** The search stops at the first of: the time limit (the budget less a
margin for building and pricing), ``no_improvement`` iterations without a better solution,
``max_iterations`` iterations (``None``: no cap; both are ``None`` by default, so the search
uses the whole budget, PyVRP's own ``MaxRuntime`` practice; ``pyvrp-capped`` is the preset
with ``no_improvement = 300``, which stops long before a 10 s budget). The seed is PyVRP's. With a given seed the
result is the same whenever a count criterion stops the search before the clock does;
when the clock stops it, the number of iterations (hence the plan) depends on the machine.
The seed changes the result, so the runner runs every seed.
"""

from __future__ import annotations

import time
import warnings

import numpy as np

from mes_bench.solvers._peers import Graph, IntegerCosts, PeerSolver


class _Stop:
    """PyVRP stopping criterion: time, iterations without improvement, iterations; records which fired."""

    def __init__(self, time_s: float | None, no_improvement: int | None, max_iterations: int | None):
        self.time_s, self.no_improvement, self.max_iterations = time_s, no_improvement, max_iterations
        self.start = time.perf_counter()
        self.calls = 0
        self.best = None
        self.since = 0
        self.reason = ""

    def __call__(self, best_cost) -> bool:
        self.calls += 1  # the call before iteration i is call i
        if self.best is None or best_cost < self.best:
            self.best, self.since = best_cost, 0
        else:
            self.since += 1
        if self.time_s is not None and time.perf_counter() - self.start >= self.time_s:
            self.reason = "time_limit"
        elif self.no_improvement is not None and self.since >= self.no_improvement:
            self.reason = "no_improvement"
        elif self.max_iterations is not None and self.calls > self.max_iterations:
            self.reason = "max_iterations"
        return bool(self.reason)


class PyVRPPeer(PeerSolver):
    """PyVRP 0.14's iterated local search on the ``line`` or ``arc-state`` graph (module docstring)."""

    name = "pyvrp"
    deterministic = False
    package = ("pyvrp", "pyvrp")
    defaults = {"cost_model": "auto", "warm_start": True, "no_improvement": None, "max_iterations": None,
                "demand": 1000}
    description = ("PyVRP iterated local search, each robot a vehicle at its own depot; cost model line "
                   "(straight-line energies) or arc-state (exact), plans priced by the route oracle")

    def __init__(self, **options):
        super().__init__(**options)
        o = self.options
        for key in ("no_improvement", "max_iterations"):
            if o[key] is not None and not (isinstance(o[key], int) and o[key] >= 1):
                raise ValueError(f"solver {self.name!r}: {key} must be an integer >= 1 or None, got {o[key]!r}")
        if not (isinstance(o["demand"], int) and o["demand"] >= 1):
            raise ValueError(f"solver {self.name!r}: demand must be an integer >= 1, got {o['demand']!r}")

    @classmethod
    def warmup(cls) -> None:
        """Import PyVRP and solve a two-client problem once (first-call costs out of timed solves)."""
        try:
            import pyvrp
            from pyvrp.stop import MaxIterations
        except ImportError:
            return
        locs = [pyvrp.Location(0.0, 0.0), pyvrp.Location(1.0, 0.0), pyvrp.Location(0.0, 1.0)]
        dist = np.array([[0, 1, 1], [1, 0, 2], [1, 2, 0]], dtype=np.int64)
        data = pyvrp.ProblemData(locs, [pyvrp.Client(location=1, delivery=[1]), pyvrp.Client(location=2, delivery=[1])],
                                 [pyvrp.Depot(location=0)], [pyvrp.VehicleType(1, capacity=[2])], [dist],
                                 [np.zeros_like(dist)])
        pyvrp.solve(data, stop=MaxIterations(1), seed=0, collect_stats=False, display=False)

    def _count_limited(self) -> bool:
        return self.options["no_improvement"] is not None or self.options["max_iterations"] is not None

    def data(self, graph: Graph, costs: IntegerCosts, m_max: int):
        """The PyVRP :class:`ProblemData` of a graph."""
        from pyvrp import Client, ClientGroup, Depot, Location, ProblemData, VehicleType

        N, n = graph.n_depots, graph.n
        d = int(self.options["demand"])
        locations = [Location(float(x), float(y)) for x, y in graph.xy]
        depots = [Depot(location=r) for r in range(N)]
        limits = {} if costs.budgets is None else {r: {"max_distance": int(costs.budgets[r])} for r in range(N)}
        vehicles = [VehicleType(1, capacity=[d * m_max], start_depot=r, end_depot=r, **limits.get(r, {}))
                    for r in range(N)]
        if graph.groups is None:
            clients = [Client(location=v, delivery=[d]) for v in range(N, n)]
            groups = []
        else:
            group_of = np.full(n, -1)
            for g, members in enumerate(graph.groups):
                group_of[members] = g
            clients = [Client(location=v, delivery=[d], required=False, group=int(group_of[v])) for v in range(N, n)]
            groups = [ClientGroup([int(v) - N for v in members], required=True) for members in graph.groups]
        dist = np.ascontiguousarray(costs.matrix, dtype=np.int64)
        return ProblemData(locations, clients, depots, vehicles, [dist], [np.zeros_like(dist)], groups)

    def _run(self, graph: Graph, costs: IntegerCosts, m_max: int, time_s: float | None, seed: int,
             initial: list[list[int]] | None = None):
        import pyvrp
        from pyvrp.exceptions import PenaltyBoundWarning

        o = self.options
        stop = _Stop(time_s, o["no_improvement"], o["max_iterations"])  # the clock starts here
        data = self.data(graph, costs, m_max)
        N = graph.n_depots
        init = None
        if initial is not None:
            init = pyvrp.Solution(data, [pyvrp.Route(data, [v - N for v in nodes], r)
                                         for r, nodes in enumerate(initial) if nodes])
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always", PenaltyBoundWarning)
            res = pyvrp.solve(data, stop=stop, seed=int(seed) % (2 ** 32), collect_stats=False, display=False,
                              initial_solution=init)
        routes: list[list[int]] = [[] for _ in range(N)]
        for route in res.best.routes():
            routes[route.vehicle_type()] = [N + a.idx for a in route if a.is_client()]
        best = res.best
        info = {"iterations": int(res.num_iterations), "peer_feasible": bool(best.is_feasible()),
                "peer_excess_load": [int(x) for x in best.excess_load()],
                "peer_missing": int(best.num_missing_clients()) + int(best.num_missing_groups()),
                "penalty_bound_warnings": sum(issubclass(w.category, PenaltyBoundWarning) for w in caught)}
        return routes, stop.reason or "done", info
