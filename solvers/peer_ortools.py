"""OR-Tools as a peer: our problem as a multi-depot VRP solved by the OR-Tools routing library.

``RoutingIndexManager(n, N, starts, ends)`` with vehicle ``r`` starting and ending at depot
``r`` (its home); arc costs from one ``RegisterTransitMatrix`` (indexed by node; no Python
callback is called during the search); ``m_max`` by a count dimension (a unary transit
vector: 1 per client node, 0 per depot; vehicle capacity ``m_max``). For ``arc-state`` the
copies of a sensor form one disjunction without penalty (exactly one is visited). A first
state of robot ``r`` on another vehicle is left to the inconsistency penalty of the graph:
restricting it to vehicle ``r`` (the domain of its ``VehicleVar`` set to ``{-1, r}``;
``SetAllowedVehiclesForIndex`` rejects a Python list in OR-Tools 9.15) left guided local
search 64% above the optimum on a 6 x 10 instance at 2 s, against 1.2% without.
Graphs, integer costs, decoding, repair and pricing: :mod:`mes_bench.solvers._peers`.

**Search.** First solution by ``first_solution`` (default ``PATH_CHEAPEST_ARC``), then the
``metaheuristic`` (default guided local search) until the time limit (the budget less a
margin for building and pricing) or ``solution_limit`` solutions (``None``, the default: no
cap, so guided local search uses the whole budget as practitioners run it; ``"auto"``:
:data:`AUTO_SOLUTION_LIMIT`, 100 on the ``line`` graph and 10 on the ``arc-state`` graph,
where one solution costs about ten times as much, measured on 6 x 10 to 10 x 20,
docs/peers.md; ``ortools-capped`` is the preset with ``"auto"``).
Guided local search never stops by itself, so without a time limit a solution cap is
needed; ``greedy_descent`` stops at its first local optimum.

**Seeds.** The routing search takes no seed: the result does not depend on it, and the
runner runs one seed. It is reproducible when the solution cap (or the local optimum of
``greedy_descent``) stops the search before the clock does; when the clock stops it, the
plan depends on how far the search got on the machine.
"""

from __future__ import annotations

import time

import numpy as np

from mes_bench.solvers._peers import Graph, IntegerCosts, PeerSolver

METAHEURISTICS = ("guided_local_search", "greedy_descent", "simulated_annealing", "tabu_search",
                  "generic_tabu_search", "automatic")
FIRST_SOLUTIONS = ("path_cheapest_arc", "automatic", "savings", "parallel_cheapest_insertion",
                   "local_cheapest_insertion", "global_cheapest_arc", "christofides")
#: The solution cap of ``solution_limit="auto"`` per cost model (module docstring).
AUTO_SOLUTION_LIMIT = {"line": 100, "arc-state": 10}
#: OR-Tools' own statuses (``RoutingModel.status()``), by number.
STATUS_NAMES = {0: "ROUTING_NOT_SOLVED", 1: "ROUTING_SUCCESS", 2: "ROUTING_PARTIAL_SUCCESS_LOCAL_OPTIMUM_NOT_REACHED",
                3: "ROUTING_FAIL", 4: "ROUTING_FAIL_TIMEOUT", 5: "ROUTING_INVALID", 6: "ROUTING_INFEASIBLE",
                7: "ROUTING_OPTIMAL"}


#: Cost units per unit of energy over a vehicle's budget (the soft upper bound of the energy dimension).
BUDGET_PENALTY = 100


class ORToolsPeer(PeerSolver):
    """OR-Tools routing (first solution, then guided local search) on the ``line`` or ``arc-state`` graph."""

    name = "ortools"
    deterministic = True
    package = ("ortools.constraint_solver.pywrapcp", "ortools")
    defaults = {"cost_model": "auto", "warm_start": True, "metaheuristic": "guided_local_search", "first_solution": "path_cheapest_arc",
                "solution_limit": None}
    description = ("OR-Tools routing (guided local search), each robot a vehicle at its own depot; cost model "
                   "line (straight-line energies) or arc-state (exact), plans priced by the route oracle")

    def __init__(self, **options):
        super().__init__(**options)
        o = self.options
        if o["metaheuristic"] not in METAHEURISTICS:
            raise ValueError(f"solver {self.name!r}: metaheuristic must be one of {', '.join(METAHEURISTICS)}, "
                             f"got {o['metaheuristic']!r}")
        if o["first_solution"] not in FIRST_SOLUTIONS:
            raise ValueError(f"solver {self.name!r}: first_solution must be one of {', '.join(FIRST_SOLUTIONS)}, "
                             f"got {o['first_solution']!r}")
        lim = o["solution_limit"]
        if lim is not None and lim != "auto" and not (isinstance(lim, int) and lim >= 1):
            raise ValueError(f"solver {self.name!r}: solution_limit must be an integer >= 1, 'auto' or None, got {lim!r}")

    @classmethod
    def warmup(cls) -> None:
        """Import OR-Tools and solve a two-node problem once (first-call costs out of timed solves)."""
        try:
            from ortools.constraint_solver import pywrapcp, routing_enums_pb2
        except ImportError:
            return
        manager = pywrapcp.RoutingIndexManager(3, 1, 0)
        routing = pywrapcp.RoutingModel(manager)
        routing.SetArcCostEvaluatorOfAllVehicles(routing.RegisterTransitMatrix([[0, 1, 1], [1, 0, 2], [1, 2, 0]]))
        params = pywrapcp.DefaultRoutingSearchParameters()
        params.first_solution_strategy = routing_enums_pb2.FirstSolutionStrategy.PATH_CHEAPEST_ARC
        params.local_search_metaheuristic = routing_enums_pb2.LocalSearchMetaheuristic.GUIDED_LOCAL_SEARCH
        params.time_limit.FromMilliseconds(10)
        routing.SolveWithParameters(params)

    def _count_limited(self) -> bool:
        return self.options["solution_limit"] is not None or self.options["metaheuristic"] == "greedy_descent"

    def _run(self, graph: Graph, costs: IntegerCosts, m_max: int, time_s: float | None, seed: int,
             initial: list[list[int]] | None = None):
        from ortools.constraint_solver import pywrapcp, routing_enums_pb2

        t0 = time.perf_counter()
        o = self.options
        N, n = graph.n_depots, graph.n
        depots = list(range(N))
        manager = pywrapcp.RoutingIndexManager(n, N, depots, depots)
        routing = pywrapcp.RoutingModel(manager)
        arc = routing.RegisterTransitMatrix(costs.matrix.tolist())
        routing.SetArcCostEvaluatorOfAllVehicles(arc)
        count = routing.RegisterUnaryTransitVector([0] * N + [1] * (n - N))
        routing.AddDimensionWithVehicleCapacity(count, 0, [int(m_max)] * N, True, "count")
        if costs.budgets is not None:  # battery budgets: the arcs' energies, soft-capped at each vehicle's budget
            # (a hard capacity left the first-solution strategies without any plan on a 6 x 16 budget instance)
            routing.AddDimension(arc, 0, 2 ** 62, True, "energy")
            energy = routing.GetDimensionOrDie("energy")
            for r, b in enumerate(costs.budgets):
                if b < np.iinfo(np.int64).max:
                    energy.SetCumulVarSoftUpperBound(routing.End(r), int(b), BUDGET_PENALTY)
        if graph.groups is not None:
            for members in graph.groups:
                routing.AddDisjunction([manager.NodeToIndex(int(v)) for v in members])  # no penalty: exactly one
        params = pywrapcp.DefaultRoutingSearchParameters()
        params.first_solution_strategy = getattr(routing_enums_pb2.FirstSolutionStrategy, o["first_solution"].upper())
        params.local_search_metaheuristic = getattr(routing_enums_pb2.LocalSearchMetaheuristic,
                                                    o["metaheuristic"].upper())
        limit = AUTO_SOLUTION_LIMIT[graph.model] if o["solution_limit"] == "auto" else o["solution_limit"]
        if limit is not None:
            params.solution_limit = int(limit)
        if time_s is not None:
            left = time_s - (time.perf_counter() - t0)  # building the model counts
            params.time_limit.FromMilliseconds(max(1, int(left * 1000)))
        start = None
        if initial is not None:
            routing.CloseModelWithParameters(params)
            start = routing.ReadAssignmentFromRoutes(
                [[manager.NodeToIndex(int(v)) for v in nodes] for nodes in initial], True)
        t_search = time.perf_counter()
        if start is not None:
            solution = routing.SolveFromAssignmentWithParameters(start, params)
        else:
            solution = routing.SolveWithParameters(params)
        search_s = time.perf_counter() - t_search
        status = int(routing.status())
        info = {"ortools_status": STATUS_NAMES.get(status, str(status)), "model_s": t_search - t0, "search_s": search_s,
                "started_from_initial": start is not None}
        if solution is None:
            return None, "time_limit" if status == 4 else "no_solution", info
        routes = []
        for r in range(N):
            idx = routing.Start(r)
            nodes = []
            idx = solution.Value(routing.NextVar(idx))
            while not routing.IsEnd(idx):
                nodes.append(int(manager.IndexToNode(idx)))
                idx = solution.Value(routing.NextVar(idx))
            routes.append(nodes)
        info["peer_objective"] = int(solution.ObjectiveValue())
        hit_clock = time_s is not None and time.perf_counter() - t0 >= 0.98 * time_s
        stopped = "time_limit" if hit_clock else ("local_optimum" if o["metaheuristic"] == "greedy_descent"
                                                  else "solution_limit")
        return routes, stopped, info
