"""Exact reference without enumerating actions: the compact route MILP, cvxpy + HiGHS.

``milp-compact`` models the tours on the nodes (each robot's home, the sensors)
instead of choosing among the action table's columns. A segment's energy depends on
three consecutive nodes (the heading at a node points to the next one,
:mod:`mes_bench.tours`), so arc variables alone cannot price a tour: arc-pair
variables linearise the product of consecutive arcs.

Index sets: ``S`` the sensors (codes ``0..M-1``), ``H = M`` home (each robot's own),
``Q = m_max``. ``T`` holds the segment table's triples ``(a, b, c)`` whose middle node
``b`` is a sensor (``a``, ``c`` sensors or home; the first segment of a tour is
``(H, s_1, c)``, priced from the home heading), ``R`` the return segments
``(s, H, NONE)`` and ``A`` the arcs ``(a, b)``, ``(b, c)`` of the triples in ``T``. Only
triples of the table are modelled: every segment of every feasible tour is there, and
the absent ones (``(s, t, s)``; three sensors in a row when ``Q = 2``; any arc between
sensors when ``Q = 1``) are cuts for free.

Variables, per robot ``r``::

    x[r, a, b] in {0, 1}     (a, b) in A      robot r drives a -> b
    z[r, a, b, c] >= 0       (a, b, c) in T   robot r drives a -> b -> c
    p[s] in [1, Q]           s in S           position of s in its tour (shared)

With ``y[r, s] = sum_a x[r, a, s]`` (robot ``r`` visits ``s``), ``u[r] = sum_s x[r, H, s]``
(robot ``r`` leaves home) and ``X[i, j] = sum_r x[r, i, j]``::

    minimise  sum_{r, T} E_r(a, b, c) z[r, a, b, c] + sum_{r, R} E_r(s, H, NONE) x[r, s, H]

    (L1)  sum_c z[r, a, b, c] = x[r, a, b]    an arc into sensor b is followed by
                                              exactly one arc out of b
    (L2)  sum_a z[r, a, b, c] = x[r, b, c]    an arc out of sensor b is preceded by
                                              exactly one arc into b
    (V)   sum_r y[r, s] = 1                   every sensor visited exactly once overall
    (H1)  u[r] <= 1                           a robot leaves home at most once
    (C)   sum_s y[r, s] <= Q u[r]             at most Q sensors; none if it stays home
    (W)   sum_{i in S} x[r, i, b] + sum_{a, i in S} z[r, a, i, b]
            + sum_{c in S} x[r, b, c] + sum_{c, d in S} z[r, b, c, d] <= (Q - 1) y[r, b]
                                              the sensors before b (counted up to 2)
                                              and after b (up to 2) fit in one tour
    (MTZ) p[i] - p[j] + Q X[i, j] + (Q - 2) X[j, i] <= Q - 1    for arcs i -> j in S
                                              (Miller-Tucker-Zemlin, lifted as by
                                              Desrochers and Laporte)
    (B)   sum_T E_r z[r, .] + sum_R E_r x[r, .] <= B_r    robot r's tour within its battery
                                              budget (v2 ``battery_j``; only robots with one)

Why this is exact. (L1) and (L2) summed over their free index are flow conservation
at every sensor for every robot, hence also at home: a robot that leaves returns
once. For binary ``x`` they force ``z`` to be the product of consecutive arcs (one arc
in and one out of a visited sensor leave one arc pair), so ``z`` is continuous and the
objective is each tour's energy, segment by segment. Each robot's arcs form one path
home -> home plus, possibly, cycles among sensors; (MTZ) raises the position by one
along every used arc between sensors, so no cycle survives and no path has more than
``Q`` sensors. Positions are shared by the robots (each sensor has one robot), which
is at least as tight as one set per robot, with ``M`` variables only. (L1) and (L2)
also imply the 2-cycle cuts ``x[r, s, t] + x[r, t, s] <= y[r, s]``.

Why (C) and (W). Both hold for every tour and are redundant for binary ``x`` given
(MTZ); they tighten the LP relaxation. (W) is written for ``Q = 3, 4`` only: for
``Q <= 2`` the absent three-sensor triples imply it, for ``Q >= 5`` each of its four
sums is at most ``y[r, b]``. For ``Q <= 4`` it alone excludes cycles among sensors
(every sensor of a cycle has two sensors before and two after), so (MTZ) matters for
``Q >= 5``. Their effect on the LP bound and the solve
time is measured in ``docs/design-measurements.md``.

Size: ``N (M^2 + M)`` binaries (``2 N M`` when ``Q = 1``) and, for ``Q >= 3``, about
``N M^3`` arc pairs, against ``N sum_{k <= Q} C(M, k)`` columns for the pruned set
partitioning of ``milp``. Measured sizes and times: ``docs/design-measurements.md``.

Solved with ``mip_rel_gap=0``, the budget's time limit and output silenced. HiGHS'
presolve is off by default (measured faster, ``docs/design-measurements.md``). The same guards as
``milp``: a plan is taken only when HiGHS' own ``primal_solution_status`` says it has
one (cvxpy reports ``user_limit`` with an all-zero vector otherwise); the tours are
decoded from ``x``, checked (:meth:`CompactData.decode`), mapped to table rows with
``ActionTable.index_of`` and checked to visit every sensor once; anything else is
``no_solution``, never an invalid plan.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp

from mes_bench.solving.base import SolverBase, skip_reason
from mes_bench.solving.contract import Budget, make_solution
from mes_bench.problem import Problem
from mes_bench.solvers._setpart import MILP_PER_COLUMN, MILP_PER_NONZERO, exact_solution, run_highs, warmup_cvxpy_highs
from mes_bench.solving.sizes import Sizes



@dataclass(frozen=True)
class CompactData:
    """Index sets, costs and constraint matrices of the compact model of one problem.

    The variable vectors are ``x`` (length ``N * A``; entry ``r * A + k`` is robot
    ``r``'s arc ``k``), ``z`` (length ``N * T``; ``r * T + t`` is triple ``t``) and ``p``
    (length ``M``). The constraints are ``eq_x x + eq_z z = eq_b`` and
    ``ub_x x + ub_z z + ub_p p <= ub_b``.

    Attributes
    ----------
    arcs
        ``(A, 2)`` node codes ``(a, b)`` of the arcs.
    triples
        ``(T, 3)`` node codes ``(a, b, c)`` of the triples with a sensor in the middle.
    cost_x, cost_z
        Objective coefficients (J) of ``x`` (the return segments) and ``z``.
    eq_x, eq_z, eq_b, ub_x, ub_z, ub_p, ub_b
        The constraints, as above.
    n_robots, n_sensors, m_max
        Sizes.
    """

    arcs: np.ndarray
    triples: np.ndarray
    cost_x: np.ndarray
    cost_z: np.ndarray
    eq_x: sp.csr_matrix
    eq_z: sp.csr_matrix
    eq_b: np.ndarray
    ub_x: sp.csr_matrix
    ub_z: sp.csr_matrix
    ub_p: sp.csr_matrix
    ub_b: np.ndarray
    n_robots: int
    n_sensors: int
    m_max: int

    def robot_rows(self, cost: np.ndarray, robots: np.ndarray) -> sp.csr_matrix:
        """``(len(robots), len(cost))``: row ``k`` holds ``cost`` on robot ``robots[k]``'s block, 0 elsewhere
        (``cost`` is ``cost_x`` or ``cost_z``; robot ``r``'s block is ``r * len(cost) / N`` onwards)."""
        per = len(cost) // self.n_robots
        cols = (np.asarray(robots, dtype=np.int64)[:, None] * per + np.arange(per)[None, :]).reshape(-1)
        rows = np.repeat(np.arange(len(robots)), per)
        return sp.csr_matrix((cost[cols], (rows, cols)), shape=(len(robots), len(cost)))

    def decode(self, x: np.ndarray | None) -> list[list[int]] | None:
        """Each robot's sensor sequence from an arc vector, or ``None`` if it is not tours.

        A robot's used arcs (value above 0.5) must be no arc at all or exactly one path
        from home back home through at most ``m_max`` distinct sensors. Coverage (every
        sensor once overall) is left to the caller.

        Parameters
        ----------
        x
            Values of the arc variables, length ``N * A`` (``None``: no values).

        Returns
        -------
        list of list of int or None
            Sensor indices in visiting order, one list per robot.
        """
        if x is None:
            return None
        X = np.asarray(x, dtype=float).reshape(self.n_robots, len(self.arcs))
        if not np.all(np.isfinite(X)):
            return None
        home = self.n_sensors
        tours = []
        for used in X > 0.5:
            succ: dict[int, int] = {}
            for a, b in self.arcs[used].tolist():
                if a in succ:
                    return None  # two arcs out of one node
                succ[a] = b
            seq: list[int] = []
            node = succ.get(home)
            while node is not None and node != home and len(seq) <= self.m_max:
                seq.append(node)
                node = succ.get(node)
            if succ and (node != home or len(set(seq)) != len(seq) or len(seq) > self.m_max
                         or len(succ) != len(seq) + 1):
                return None  # not one closed path from home, or stray arcs off it
            tours.append(seq)
        return tours


def _lookup(codes: np.ndarray, keys: np.ndarray) -> np.ndarray:
    """Positions of ``keys`` in the sorted unique array ``codes``.

    Raises
    ------
    ValueError
        If a key is missing (the segment table lacks a segment of some tour).
    """
    idx = np.minimum(np.searchsorted(codes, keys), len(codes) - 1)
    if not np.all(codes[idx] == keys):
        raise ValueError("the segment table is incomplete: an arc of some tour has no segment")
    return idx


def _matrix(rows, cols, vals, shape) -> sp.csr_matrix:
    """A CSR matrix from coordinate lists (each a sequence of arrays, concatenated)."""
    return sp.csr_matrix((np.concatenate(vals).astype(float), (np.concatenate(rows), np.concatenate(cols))),
                         shape=shape)


def compact_bytes(s: Sizes) -> int:
    """Working memory of the compact route MILP: arcs and arc pairs per robot."""
    arcs = s.n_sensors * (s.n_sensors + 2)
    pairs = s.segments
    cols = s.n_robots * (arcs + pairs) + s.n_sensors
    nnz = s.n_robots * (3 * arcs + 4 * pairs) + 4 * arcs
    return int(MILP_PER_COLUMN * cols + MILP_PER_NONZERO * nnz)


def build_data(problem: Problem) -> CompactData:
    """The compact model of ``problem`` (formulation in the module docstring).

    Parameters
    ----------
    problem
        A problem whose action table carries its segment table.

    Returns
    -------
    CompactData
    """
    table = problem.table
    if table.segment_triples is None or table.segment_energy_j is None:
        raise ValueError(f"{problem.name}: the action table carries no segment table")
    N, M, Q = problem.n_robots, problem.n_sensors, table.m_max
    H, base = M, M + 2
    seg = np.asarray(table.segment_triples, dtype=np.int64)
    energy = np.asarray(table.segment_energy_j, dtype=float)
    mid, ret = np.flatnonzero(seg[:, 1] < M), np.flatnonzero(seg[:, 1] == H)
    tri = seg[mid]
    T = len(tri)
    Ti = np.arange(T)

    arc_codes = np.unique(np.concatenate([tri[:, 0] * base + tri[:, 1], tri[:, 1] * base + tri[:, 2]]))
    arcs = np.stack([arc_codes // base, arc_codes % base], axis=1)
    A = len(arcs)
    first = _lookup(arc_codes, tri[:, 0] * base + tri[:, 1])   # arc (a, b) of triple (a, b, c)
    second = _lookup(arc_codes, tri[:, 1] * base + tri[:, 2])  # arc (b, c)
    cost_x = np.zeros((N, A))
    cost_x[:, _lookup(arc_codes, seg[ret, 0] * base + H)] = energy[:, ret]

    into = np.flatnonzero(arcs[:, 1] < M)           # arcs into a sensor
    out = np.flatnonzero(arcs[:, 0] < M)            # arcs out of a sensor
    home_out = np.flatnonzero(arcs[:, 0] == H)      # H -> s
    sa = np.flatnonzero((arcs[:, 0] < M) & (arcs[:, 1] < M))  # sensor -> sensor
    tail, head = arcs[sa, 0], arcs[sa, 1]
    rev = _lookup(arc_codes, head * base + tail)    # j -> i of each sensor arc i -> j
    three = np.flatnonzero((tri[:, 0] < M) & (tri[:, 2] < M))  # sensor -> sensor -> sensor

    # one robot's rows; kron(I_N, .) repeats them per robot, kron(1_N, .) sums over robots
    # (L1) rows for the arcs into a sensor, then (L2) rows for the arcs out of one
    row_in, row_out = np.full(A, -1), np.full(A, -1)
    row_in[into] = np.arange(len(into))
    row_out[out] = len(into) + np.arange(len(out))
    n_link = len(into) + len(out)
    link_x = _matrix([row_in[into], row_out[out]], [into, out], [np.ones(len(into)), np.ones(len(out))], (n_link, A))
    link_z = _matrix([row_in[first], row_out[second]], [Ti, Ti], [-np.ones(T), -np.ones(T)], (n_link, T))
    visit = _matrix([arcs[into, 1]], [into], [np.ones(len(into))], (M, A))          # y = visit @ x
    leave = _matrix([np.zeros(len(home_out), dtype=np.int64)], [home_out], [np.ones(len(home_out))], (1, A))

    # per robot: (H1), (C), then (W) for Q = 3, 4
    n_w = M if Q in (3, 4) else 0
    w_x = (_matrix([head, tail], [sa, sa], [np.ones(len(sa)), np.ones(len(sa))], (M, A)) - (Q - 1) * visit)[:n_w]
    w_z = _matrix([tri[three, 2], tri[three, 0]], [three, three], [np.ones(len(three))] * 2, (M, T))[:n_w]
    robot_x = sp.vstack([leave, sp.csr_matrix(visit.sum(axis=0)) - Q * leave, w_x], format="csr")
    robot_z = sp.vstack([sp.csr_matrix((2, T)), w_z], format="csr")
    robot_b = np.concatenate([[1.0, 0.0], np.zeros(n_w)])

    # (MTZ), on X = sum_r x
    n_sa = len(sa)
    r_sa = np.arange(n_sa)
    mtz_x = _matrix([r_sa, r_sa], [sa, rev], [np.full(n_sa, Q), np.full(n_sa, Q - 2)], (n_sa, A))
    mtz_p = _matrix([r_sa, r_sa], [tail, head], [np.ones(n_sa), -np.ones(n_sa)], (n_sa, M))

    I_N, sum_N = sp.identity(N, format="csr"), sp.csr_matrix(np.ones((1, N)))
    eq_x = sp.vstack([sp.kron(I_N, link_x), sp.kron(sum_N, visit)], format="csr")  # (L1, L2), (V)
    eq_z = sp.vstack([sp.kron(I_N, link_z), sp.csr_matrix((M, N * T))], format="csr")
    eq_b = np.concatenate([np.zeros(N * n_link), np.ones(M)])
    ub_x = sp.vstack([sp.kron(I_N, robot_x), sp.kron(sum_N, mtz_x)], format="csr")
    ub_z = sp.vstack([sp.kron(I_N, robot_z), sp.csr_matrix((n_sa, N * T))], format="csr")
    ub_p = sp.vstack([sp.csr_matrix((N * len(robot_b), M)), mtz_p], format="csr")
    ub_b = np.concatenate([np.tile(robot_b, N), np.full(n_sa, Q - 1.0)])
    return CompactData(arcs, tri, cost_x.reshape(-1), energy[:, mid].reshape(-1), eq_x, eq_z, eq_b,
                       ub_x, ub_z, ub_p, ub_b, N, M, Q)


class MilpCompact(SolverBase):
    """Compact route MILP: arcs, arc pairs and MTZ positions, no enumeration of actions."""

    name = "milp-compact"
    kind = "exact"
    deterministic = True
    honours_budgets = True  # (B): each capped robot's tour energy, the objective's own terms, within its budget
    #: Slower than ``milp`` on every instance measured (docs/design-measurements.md), so plain
    #: runs leave it out; the scale study and the reproduction run it, and
    #: ``--solvers milp-compact`` selects it.
    in_default_run = False
    #: HiGHS' feasibility-jump heuristic runs before the first node without checking the time
    #: limit (1.2 s on an 8 x 12 model given 0.3 s, docs/design-measurements.md), so it is off
    #: unless asked for; on a full budget it made no consistent difference.
    defaults = {"presolve": "off", "feasibility_jump": False}
    description = "exact route MILP (HiGHS via cvxpy): arcs, arc pairs, MTZ positions; no action enumeration"

    @classmethod
    def warmup(cls) -> None:
        warmup_cvxpy_highs()

    def memory_bytes(self, sizes, *, table: bool = True) -> int:
        """Working memory of the model (:func:`compact_bytes`)."""
        return compact_bytes(sizes)

    def solve(self, problem: Problem, *, seed: int, budget: Budget):
        import cvxpy as cp

        reason = skip_reason(self, problem)
        if reason is not None:  # called directly, not through the runner (which skips first)
            return make_solution(self, problem, "skipped", None, info={"reason": reason})

        t0 = time.perf_counter()
        data = build_data(problem)
        x = cp.Variable(len(data.cost_x), boolean=True)
        z = cp.Variable(len(data.cost_z), nonneg=True)
        p = cp.Variable(data.n_sensors, bounds=[1.0, float(data.m_max)])
        constraints = [data.eq_x @ x + data.eq_z @ z == data.eq_b,
                       data.ub_x @ x + data.ub_z @ z + data.ub_p @ p <= data.ub_b]
        capped = np.flatnonzero(np.isfinite(problem.batteries_j))
        if len(capped):  # (B) battery budgets (v2): each capped robot's share of the objective
            bx, bz = data.robot_rows(data.cost_x, capped), data.robot_rows(data.cost_z, capped)
            constraints.append(bx @ x + bz @ z <= problem.batteries_j[capped])
        prob = cp.Problem(cp.Minimize(data.cost_x @ x + data.cost_z @ z), constraints)
        model_build_s = time.perf_counter() - t0
        run_s, compile_s, info = run_highs(prob, time_limit_s=budget.time_limit_s, elapsed_s=model_build_s,
                                           mip_rel_gap=0.0, presolve=self.options["presolve"],
                                           mip_heuristic_run_feasibility_jump=bool(self.options["feasibility_jump"]))
        info.update({"binaries": int(x.size), "arc_pairs": int(z.size),
                     "rows": int(data.eq_x.shape[0] + data.ub_x.shape[0]), "model_build_s": model_build_s})

        def decode():
            tours = data.decode(x.value)
            return None if tours is None else np.array([problem.table.index_of(seq) for seq in tours],
                                                       dtype=np.int64)

        return exact_solution(self, problem, prob, info, decode, model_build_s + compile_s,
                              max(run_s - compile_s, 0.0))
