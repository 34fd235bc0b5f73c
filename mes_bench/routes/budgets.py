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
from numba import njit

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


#: A joule over a budget costs this many more in :class:`Penalty` (besides its fixed charge).
OVER_WEIGHT = 10.0


@njit(cache=True, nogil=True, inline="always")
def penalised(e, b, charge, weight):  # pragma: no cover - compiled; tests/test_budgets.py checks the kernels using it
    """:class:`Penalty`'s cost of one tour of energy ``e`` under budget ``b``, for compiled code (the same
    floating-point operations as :meth:`Penalty.__call__`)."""
    return e + charge + weight * (e - b) if e > b else e


class Penalty:
    """Battery budgets as the local searches price them: a tour over its robot's budget costs its energy plus
    a fixed charge plus :data:`OVER_WEIGHT` per joule over; a tour within it costs its energy.

    The charge is a statistic of the instance: ``m_max`` times the dearest sensor to visit alone under the
    pair bounds (``max_s min_r 2 E_line(|home_r - s|)``), more than moving a tour's sensors to other robots
    costs on the bounds, so a search that can end within every budget prefers to. The penalised cost
    increases with the energy, so a lower bound on a tour's energy penalised is a lower bound on its
    penalised cost: the searches' bound filters stay valid.
    """

    def __init__(self, budget: np.ndarray, charge: float, weight: float = OVER_WEIGHT):
        self.budget = np.asarray(budget, dtype=float)
        self.charge, self.weight = float(charge), float(weight)

    @classmethod
    def of(cls, problem) -> "Penalty | None":
        """The penalty of ``problem``'s budgets, or ``None`` where it has none (its costs stay energies)."""
        if not problem.has_budgets or problem.oracle is None:
            return None
        _, p_hs = problem.oracle.bounds.pairs()
        alone = float(np.max(np.min(2.0 * p_hs, axis=0))) if p_hs.size else 0.0
        return cls(problem.batteries_j, problem.m_max * alone)

    def __call__(self, energy, robots) -> np.ndarray:
        """The penalised costs of tours of ``energy`` (J) flown by ``robots`` (broadcast together)."""
        e = np.asarray(energy, dtype=float)
        b = self.budget[np.asarray(robots)]
        with np.errstate(invalid="ignore"):  # inf - inf where neither is over: not the value taken
            return np.where(e > b, e + self.charge + self.weight * (e - b), e)
