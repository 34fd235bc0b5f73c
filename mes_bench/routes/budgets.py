"""Battery budgets (instance format v2, ``robots[].battery_j``): what no plan can do, proved before solving.

A tour of robot ``r`` that visits sensor ``s`` drives from ``r``'s start to ``s`` and back, however
many sensors it stops at on the way, and stops at ``s``. Each leg costs at least the pair bound
``E_line(|home_r - s|)`` (:meth:`~mes_bench.routes.bounds.SegmentBounds.pairs`): ``E_line`` is the
free-time rest-to-rest optimum of a straight line, it grows with the length, and stopping on the
way only adds (two rest-to-rest profiles end to end are one feasible profile of the whole length,
so ``E_line(a) + E_line(b) >= E_line(a + b)``). So ``2 E_line(|home_r - s|) + c4 dwell_s`` is a lower
bound on every tour of ``r`` through ``s``, and where it exceeds ``r``'s budget, ``r`` cannot serve ``s``.

:func:`budget_issues` refuses an instance where some sensor has no robot that can serve it, or where
no assignment of sensors to robots that can serve them fits ``m_max`` per robot (a bipartite
b-matching, solved as a maximum flow): both are proofs that no plan exists. An instance that passes
may still have no plan (the bounds are not the energies); the exact solvers then say so.
"""

from __future__ import annotations

import numpy as np

from mes_bench.errors import Issue

#: At most this many sensors and robots are named in one message.
NAMED = 8


def servable(instance, oracle) -> np.ndarray:
    """``(N, M)`` whether robot ``r`` might serve sensor ``s`` within its budget (``False``: proved it cannot)."""
    _, p_hs = oracle.bounds.pairs()
    stop = np.zeros(instance.n_sensors) if oracle.dwell_j is None else oracle.dwell_j[:instance.n_sensors]
    return 2.0 * p_hs + stop[None, :] <= instance.batteries_j()[:, None]


def _names(ids) -> str:
    ids = list(ids)
    return ", ".join(repr(i) for i in ids[:NAMED]) + (f" and {len(ids) - NAMED} more" if len(ids) > NAMED else "")


def budget_issues(instance, oracle) -> list[Issue]:
    """Why no plan of ``instance`` keeps every tour within its battery budget, if that is proved (module
    docstring); ``[]`` without budgets or without a proof."""
    if not instance.has_budgets:
        return []
    ok = servable(instance, oracle)
    issues = []
    alone = np.flatnonzero(~ok.any(axis=0))
    for j in alone[:NAMED]:
        s = instance.sensors[j]
        issues.append(Issue(f"sensors[{j}]", f"no robot can serve sensor {s.id!r} within its battery budget: "
                                             "even the straight legs from each robot's start and back, with the "
                                             "stop there, cost more than its battery_j"))
    if len(alone) > NAMED:
        issues.append(Issue("sensors", f"and {len(alone) - NAMED} more sensors no robot can serve"))
    if issues:
        return issues
    left = _unassigned(ok, instance.m_max)
    covered = instance.n_sensors - len(left)
    if left:
        left = [instance.sensors[j].id for j in left]
        issues.append(Issue("robots", f"the battery budgets and m_max {instance.m_max} let the team serve at most "
                                      f"{covered} of the {instance.n_sensors} sensors (each robot at most m_max "
                                      f"of the sensors it can reach within its battery_j; left over in one such assignment: "
                                      f"{_names(left)})"))
    return issues


def _unassigned(ok: np.ndarray, m_max: int) -> list[int]:
    """The sensors a largest assignment to robots that can serve them (at most ``m_max`` per robot,
    a maximum flow) leaves out: none when every sensor fits."""
    import networkx as nx

    N, M = ok.shape
    g = nx.DiGraph()
    for r in range(N):
        g.add_edge("src", ("r", r), capacity=int(m_max))
    rr, ss = np.nonzero(ok)
    g.add_edges_from(((("r", int(r)), ("s", int(s)), {"capacity": 1}) for r, s in zip(rr, ss)))
    for s in range(M):
        g.add_edge(("s", s), "sink", capacity=1)
    value, flow = nx.maximum_flow(g, "src", "sink")
    if int(value) == M:
        return []
    return [s for s in range(M) if flow[("s", s)]["sink"] < 1]


#: Witness budgets (:func:`witness_budgets`): sensors per robot in the witness plan.
WITNESS_SLOTS = 3


def witness_budgets(instance, planner: str = "continuous", slots: int = WITNESS_SLOTS):
    """``instance`` with battery budgets that bind yet provably leave a plan: the budget families' rule.

    The witness plan gives each sensor, nearest robot first (:func:`~mes_bench.problem.nearest_sets`),
    to its nearest robot with fewer than ``slots`` sensors, and flies each set in its cheapest order
    under ``planner``. Each robot's budget is the larger of its witness tour's energy and the fleet's
    median witness tour (robots that fly one), rounded up to 0.1 J plus 0.1 J: the witness keeps
    every budget, so a plan exists under that planner, and with ``m_max`` above ``slots`` the
    unbudgeted optimum's long tours break them.
    """
    import math

    from mes_bench.paths import make_planner
    from mes_bench.problem import Problem, nearest_sets
    from mes_bench.routes.oracle import RouteOracle

    if not 1 <= slots <= instance.m_max or slots * instance.n_robots < instance.n_sensors:
        raise ValueError(f"witness budgets: {slots} slots a robot cannot hold {instance.n_sensors} sensors "
                         f"on {instance.n_robots} robots with m_max {instance.m_max}")
    narrow = instance.model_copy(update={"m_max": slots})
    oracle = RouteOracle(narrow, make_planner(planner, narrow))
    sets = nearest_sets(Problem(None, narrow.name, oracle=oracle))
    busy = [r for r in range(instance.n_robots) if sets[r]]
    width = max(len(sets[r]) for r in busy)
    arr = np.full((len(busy), width), -1, dtype=np.int64)
    for i, r in enumerate(busy):
        arr[i, :len(sets[r])] = sets[r]
    energy = np.zeros(instance.n_robots)
    energy[busy] = oracle.cheapest_orders(np.array(busy), arr)[0]
    fleet = float(np.median(energy[busy]))
    data = instance.model_dump(mode="json", exclude_none=True)
    data["schema_version"] = 2
    for r, robot in enumerate(data["robots"]):
        robot["battery_j"] = math.ceil(max(energy[r], fleet) * 10.0) / 10.0 + 0.1
    from mes_bench.instance import parse_instance

    return parse_instance(data, source=f"{instance.name} with witness budgets")
