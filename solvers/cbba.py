"""Consensus-based bundle algorithm (CBBA): the market-based peer of the learners.

Choi, Brunet and How, "Consensus-Based Decentralized Auctions for Robust Task
Allocation", IEEE Transactions on Robotics 25(4):912-926, 2009. Agents are the robots,
tasks are the sensors, a bundle holds at most ``m_max`` tasks. Each agent ``i`` keeps
its bundle ``b_i`` (tasks in the order they were added), its path ``p_i`` (the same
tasks in visiting order), and the agreed winning bids ``y`` and winners ``z``.

Score. The score of a path is ``S_i(p) = R |p| - E_i(p)``, with ``E_i(p)`` the energy
of robot ``i``'s tour ``p`` read from the action table or the route oracle (option
``actions``, below). The marginal score of task
``j`` is ``c_ij = max_n S_i(p_i (+)_n j) - S_i(p_i) = R - min_n [E_i(p_i (+)_n j) -
E_i(p_i)]``, the insertion (+)_n at every position ``n`` of the path, each priced by
exact lookup of the new sequence in the table (:func:`insertion_table`); the cost of an
insertion is therefore measured between the tour's actual neighbours of ``j``, not
from the start of the path (a known bug of a public Python port).

Choice of ``R``. ``R`` enters every bid, so it cancels in every comparison of two bids
and in every argmax; its only role is to make every bid positive, i.e. larger than the
bid ``0`` of an unassigned task, so that an agent with spare capacity always wants a
free task and, at a fixed point, every sensor is assigned (``robots x m_max >=
sensors``). Table energies are non-negative, so an insertion costs at most the new
tour's energy, at most ``max E``; we take ``R = max E + s`` with ``s`` the instance's
sensor cost scale (median single-sensor tour energy, :func:`mes_bench.problem.sensor_cost_scale`),
so every bid is at least ``s > 0``.

Phase 1, bundle construction (per agent, greedy): while ``|b_i| < m_max``, compute
``c_ij`` for every task not in ``b_i`` and the bid ``s_ij`` the agent would place on it
(``s_ij = c_ij``, or its warped value, below); the agent can outbid on ``j`` when
``h_ij = s_ij > y_j``, or ``s_ij = y_j`` and ``i`` has priority over ``z_j``; among
those it adds the task ``J`` of largest ``c_iJ`` to the end of its bundle and at its
best position in its path, and records the bid ``s_iJ``. Bids of tasks in a bundle are
not revised.

Phase 2, consensus. We run *synchronous* CBBA with *full communication* inside the
group: every agent sees every other agent's bids, so the message-passing rules of the
paper (its Table I, with time stamps for asynchronous multi-hop networks) reduce to
agreement on, for every task, the largest bid among the agents holding it (ties to the
agent with priority). An agent outbid on a task of its bundle releases that task and
every task added after it (their bids were computed on a path that included the lost
task); the later tasks it had won become free (``y = 0``, no winner). The network
agrees on those resets within the same consensus phase (message passing would deliver
them one round later). One iteration is one bundle phase of every agent followed by
one consensus phase; because every agent bids against the same agreed state, the order
in which agents are processed cannot matter.

Stopping. The run stops at a fixed point, an iteration in which no agent can add a
task (the consensus then changes nothing), status ``converged``; ``converged_at`` is the
last iteration that changed a bundle. Otherwise it runs ``max_iter`` iterations (status
``max_iter``) or until the time budget is spent (status ``time_limit``) and returns the
assignment of its last iteration. A repeated bundle state proves a cycle (the state
after an iteration is a function of the bundles); its period is reported as
``info["cycle_period"]``.

Diminishing marginal gain and bid warping. CBBA's convergence proof needs *diminishing
marginal gain* (DMG: a task's marginal score never grows as the bundle grows). Tour
energies do not have it: a sensor near one already in the tour is cheap to add
afterwards, so a robot's bid on its second or third task is often *higher* than its
bid on the first. In synchronous CBBA every agent then loses its first task to such a
later bid, releases everything after it, and the same bids recur: a livelock in which
the assignment never covers every sensor. Measured on 60 random small instances
(2-5 robots, 3-9 sensors, turn-line planner), plain CBBA converged on 17 (28%) and
cycled on the rest. With ``bid_warping`` (the default) the bid placed on a task is
capped at the bid on the task added before it, ``s_ij = min(c_ij, s_i,b_last)``, the
remedy of Johnson, Choi, Ponda and How, "Allowing non-submodular score functions in
distributed task allocation", IEEE CDC 2012: bids along a bundle are then
non-increasing, as under DMG, while the choice of task still follows the true marginal
score. Every bid stays at least ``s > 0``, so free tasks are still always wanted. It
converged on all 60 instances in at most 5 iterations. ``bid_warping=False`` gives the
plain algorithm, bounded by ``max_iter``.

Battery budgets (v2 ``battery_j``): an insertion whose tour would use more than the robot's
budget is not offered (its cost is ``inf``, like a task already held), so no path ever breaks a
budget; a path that releases tasks returns to the path it had before adding them, within budget.
The reward argument above then no longer ensures coverage: a fixed point may leave a sensor that
no robot can add within its budget and ``m_max`` (the plan is then not acceptable).

Output: each robot flies its path (a table row; an empty bundle is row 0). The trace
holds, per iteration, the team energy of the current assignment and whether it is
acceptable (sensors without a winner count as not visited).

Relation to ``greedy``. Choi et al. show that with DMG and full information CBBA
reaches the solution of the centralised sequential greedy algorithm, which here is
``greedy`` (cheapest insertion over all robots). Measured with bid warping, the two
plans were identical on all 70 instances tried (60 small ones as above and ten of 10
robots x 20 sensors, ``m_max = 3``): CBBA's interest in this benchmark is that it
reaches the greedy plan by a decentralised auction in a few rounds (3-5 iterations),
not a better plan.

Table or oracle (option ``actions``: ``auto``, the table when the problem's table is
built, else the oracle; ``table``; ``oracle``). Through the oracle, the insertions of every
task at every position of an agent's path are priced in one
:meth:`~mes_bench.routes.RouteOracle.tour_energies` batch
(:func:`oracle_insertion_costs`), and ``R`` is left out of the bids (bids are ``-cost``,
a free task's agreed bid is ``-inf`` instead of 0): ``R`` cancels in every comparison, so
the plans are those of table mode (same energies, bit for bit, same tie rules); only a
comparison of two bids within one rounding step of ``R`` could differ. ``info["reward_j"]``
is ``None`` there. The clock is checked before every agent's bundle phase.

Restarts. The first run breaks ties by agent and task index. Each further run (of
``restarts``) draws, from the seeded generator, a priority order of the agents (ties
between equal bids, in bidding and in consensus) and of the tasks (ties in the argmax
of the bundle phase); the best run is kept, acceptable before not, then least energy.
Processing order is not randomised because in synchronous CBBA it cannot matter, and
with continuous energies exact ties are rare, so further runs seldom change the plan
(``info["restarts_distinct"]`` counts the distinct plans; it was 1 with 8 restarts on
each of eight 5 x 9 instances). With ``restarts = 1`` the seed does not enter at all.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from mes_bench.actions import ActionTable
from mes_bench.solving.base import SolverBase, skip_reason
from mes_bench.solving.contract import Budget, Stopwatch, make_solution
from mes_bench.solving.restarts import best_of_runs, plan_better
from mes_bench.solving.stop import Deadline
from mes_bench.solving.actions import actions_mode, actions_skip, check_actions_option
from mes_bench.problem import Problem
from mes_bench.problem import sensor_cost_scale


def insertion_table(table: ActionTable) -> np.ndarray:
    """Row of every single-task insertion into every action shorter than ``m_max``.

    Rows of the table are ordered by length, so the actions shorter than ``m_max`` are
    the first ``B`` rows. Sequences are encoded as integers (digits ``s + 1`` in base
    ``M + 1``, padding ``0``) and looked up with a binary search: the vectorised form of
    :meth:`ActionTable.index_of` over all insertions at once.

    Returns
    -------
    numpy.ndarray
        ``(B, M, m_max)`` int64: ``out[a, j, n]`` is the row of action ``a``'s sequence
        with sensor ``j`` inserted before its ``n``-th element (``n = len`` appends),
        ``-1`` where ``j`` is already in ``a`` or ``n > len(a)``.
    """
    seqs = table.seqs.astype(np.int64)
    M, K = table.n_sensors, table.m_max
    sizes = table.sizes
    B = int(np.searchsorted(sizes, K))  # rows shorter than m_max
    weights = (M + 1) ** np.arange(K - 1, -1, -1, dtype=np.int64)
    keys = (seqs + 1) @ weights
    order = np.argsort(keys)
    sorted_keys = keys[order]
    base = seqs[:B]                                                   # (B, K)
    member = np.zeros((B, M), dtype=bool)
    rows, cols = np.nonzero(base >= 0)
    member[rows, base[rows, cols]] = True
    out = np.full((B, M, K), -1, dtype=np.int64)
    task = np.arange(M, dtype=np.int64)
    for n in range(K):
        new = np.empty((B, M, K), dtype=np.int64)
        new[:, :, :n] = base[:, None, :n]
        new[:, :, n] = task[None, :]
        new[:, :, n + 1:] = base[:, None, n:K - 1]
        valid = (n <= sizes[:B])[:, None] & ~member
        k = (new[valid] + 1) @ weights
        out[:, :, n][valid] = order[np.searchsorted(sorted_keys, k)]
    return out


def insertion_costs(ins: np.ndarray, energy_r: np.ndarray, row: int,
                    battery_j: float = np.inf) -> tuple[np.ndarray, np.ndarray]:
    """Cheapest insertion of every task into one robot's path (within its battery budget).

    Parameters
    ----------
    ins
        :func:`insertion_table` of the problem.
    energy_r
        ``(n,)`` the robot's row of the action table's energies, J.
    row
        Table row of the robot's current path (shorter than ``m_max``).
    battery_j
        The robot's battery budget (v2): an insertion whose tour would use more is no insertion.

    Returns
    -------
    cost, position
        ``(M,)`` ``min_n E(p (+)_n j) - E(p)`` (``inf`` for tasks already in the path, or
        that no position fits within the budget)
        and the position achieving it (lowest on ties; ``-1`` for tasks in the path).
        The marginal score of the bundle phase is ``R - cost``.
    """
    cand = ins[row]                                             # (M, K)
    e = np.where(cand >= 0, energy_r[cand], np.inf)
    e[e > battery_j] = np.inf
    position = e.argmin(axis=1)
    cost = e[np.arange(len(e)), position] - energy_r[row]
    position = np.where(np.isfinite(cost), position, -1)
    return cost, position


@dataclass
class _Run:
    """One CBBA run: final paths (table rows) and the per-iteration trace."""

    actions: np.ndarray
    tours: list = field(default_factory=list)
    iterations: int = 0
    converged_at: int = 0
    status: str = "max_iter"
    trace_energy: list = field(default_factory=list)
    trace_acceptable: list = field(default_factory=list)
    energy: float = np.inf
    acceptable: bool = False
    cycle_period: int | None = None


def oracle_insertion_costs(oracle, robot: int, path: list[int], base: float,
                           battery_j: float = np.inf) -> tuple[np.ndarray, np.ndarray]:
    """:func:`insertion_costs` through the route oracle: every insertion priced in one batch.

    ``base`` is the oracle's energy of ``path``. Same positions and ties as the table form
    (the oracle's tour energies equal the table's entries bit for bit).
    """
    M, L = oracle.n_sensors, len(path)
    from mes_bench.solvers.greedy import insertion_sequences

    cand = insertion_sequences(path, M, L + 1)                      # (M, L + 1, L + 1)
    free = ~np.isin(np.arange(M), path)
    e = np.full((M, L + 1), np.inf)
    if free.any():
        e[free] = oracle.tour_energies(robot, cand[free].reshape(-1, L + 1)).reshape(-1, L + 1)
    e[e > battery_j] = np.inf
    position = e.argmin(axis=1)
    cost = e[np.arange(M), position] - base
    position = np.where(np.isfinite(cost), position, -1)
    return cost, position


class _Market:
    """The state of one CBBA run: bundles, paths, own bids and the agreed bids and winners.

    ``agent_rank`` and ``task_rank`` break ties (lower rank first). With ``ins = None``
    energies come from the route oracle (``rows`` then stays 0 and is not used), bids are
    kept without the constant ``R`` (``reward = 0``) and a free task's agreed bid is
    ``-inf`` instead of 0: every comparison between bids is the same as with ``R``.
    """

    def __init__(self, problem: Problem, ins: np.ndarray | None, reward: float, warping: bool,
                 agent_rank: np.ndarray, task_rank: np.ndarray):
        N, M = problem.n_robots, problem.n_sensors
        self.problem, self.ins, self.reward, self.warping = problem, ins, reward, warping
        self.oracle = problem.oracle if ins is None else None
        self.free = 0.0 if ins is not None else -np.inf
        self.m_max = problem.m_max
        self.base = np.zeros(N)                    # oracle mode: energy of each path
        self.agent_rank, self.task_rank = agent_rank, task_rank
        self.by_priority = np.argsort(agent_rank)
        self.bundles: list[list[int]] = [[] for _ in range(N)]
        self.paths: list[list[int]] = [[] for _ in range(N)]
        self.rows = np.zeros(N, dtype=np.int64)    # table row of each path
        self.bids = np.full((N, M), -np.inf)       # each agent's own bid on each task it holds
        self.y = np.full(M, self.free)             # agreed winning bids (self.free: free)
        self.z = np.full(M, -1, dtype=np.int64)    # agreed winners (-1: none)

    def build_bundle(self, i: int) -> bool:
        """Phase 1 for agent ``i`` against the agreed ``(y, z)``; whether it added a task."""
        ins, bundle, y, z = self.ins, self.bundles[i], self.y, self.z
        E = self.problem.energy_j[i] if ins is not None else None
        added = False
        while len(bundle) < self.m_max:
            B = float(self.problem.batteries_j[i])
            if ins is not None:
                cost, position = insertion_costs(ins, E, int(self.rows[i]), B)
            else:
                cost, position = oracle_insertion_costs(self.oracle, i, self.paths[i], float(self.base[i]), B)
            c = self.reward - cost                                   # -inf for held tasks
            bid = np.minimum(c, self.bids[i, bundle[-1]]) if self.warping and bundle else c
            rank_z = np.where(z >= 0, self.agent_rank[np.maximum(z, 0)], len(self.rows))
            can = np.isfinite(c) & ((bid > y) | ((bid == y) & (self.agent_rank[i] < rank_z)))
            if not can.any():
                break
            top = np.flatnonzero(can & (c == c[can].max()))
            j = int(top[np.argmin(self.task_rank[top])])
            bundle.append(j)
            self.paths[i].insert(int(position[j]), j)
            if ins is not None:
                self.rows[i] = ins[self.rows[i], j, position[j]]
            else:
                self.base[i] = self.oracle.tour_energy(i, self.paths[i])
            self.bids[i, j] = bid[j]
            added = True
        return added

    def consensus(self) -> None:
        """Phase 2: agree on the largest bid per task, then release what was outbid."""
        M = len(self.y)
        ordered = self.bids[self.by_priority]
        win = ordered.argmax(axis=0)                  # first maximum: ties to priority
        top = ordered[win, np.arange(M)]
        held = np.isfinite(top)
        self.z = np.where(held, self.by_priority[win], -1)
        self.y = np.where(held, top, self.free)
        for i, bundle in enumerate(self.bundles):
            lost = [n for n, j in enumerate(bundle) if self.z[j] != i]
            if not lost:
                continue
            released = bundle[lost[0]:]
            later_won = [j for j in released[1:] if self.z[j] == i]
            self.y[later_won], self.z[later_won] = self.free, -1
            self.bids[i, released] = -np.inf
            del bundle[lost[0]:]
            self.paths[i] = [j for j in self.paths[i] if j not in released]
            if self.ins is None:
                self.base[i] = self.oracle.tour_energy(i, self.paths[i])
                continue
            row = 0                                    # the kept path's row, appended task by task
            for n, j in enumerate(self.paths[i]):
                row = self.ins[row, j, n]
            self.rows[i] = row

    def state(self) -> tuple:
        return tuple(tuple(b) for b in self.bundles)

    def energy(self) -> float:
        """Team energy of the current paths."""
        if self.ins is not None:
            return self.problem.team_energy(self.rows)
        return float(self.base.sum())

    def tours(self) -> list[tuple[int, ...]]:
        return [tuple(p) for p in self.paths]


class CBBA(SolverBase):
    """Consensus-based bundle algorithm with full communication; see the module docstring."""

    name = "cbba"
    kind = "learner"
    honours_budgets = True  # an insertion over the robot's battery budget is not offered (module docstring)
    needs_table = False
    prefers_table = True
    defaults = {"max_iter": 200, "restarts": 1, "bid_warping": True, "actions": "auto"}
    description = "consensus-based bundle algorithm (Choi, Brunet, How 2009), synchronous, full communication"

    def __init__(self, **options):
        super().__init__(**options)
        o = self.options
        for key in ("max_iter", "restarts"):
            value = o[key]
            if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < 1:
                raise ValueError(f"solver {self.name!r}: {key} must be an integer >= 1, got {value!r}")
        if not isinstance(o["bid_warping"], bool):
            raise ValueError(f"solver {self.name!r}: bid_warping must be True or False")
        check_actions_option(self)

    def skip(self, problem):
        return actions_skip(self, problem)

    def is_deterministic(self) -> bool:
        """With one restart the seed is never used (ties break by index)."""
        return int(self.options["restarts"]) == 1

    def solve(self, problem: Problem, *, seed: int, budget: Budget):
        o = self.options
        reason = skip_reason(self, problem)
        if reason is not None:
            return make_solution(self, problem, "skipped", None, info={"reason": reason})
        mode = actions_mode(self, problem)
        max_iter = int(budget.max_iter or o["max_iter"])
        rng = np.random.default_rng(seed)
        N, M = problem.n_robots, problem.n_sensors
        deadline = Deadline(budget.time_limit_s)
        with Stopwatch() as sw:
            if mode == "table":
                ins = insertion_table(problem.table)
                reward = float(problem.energy_j.max()) + sensor_cost_scale(problem)
            else:
                ins, reward = None, 0.0
            build_s = sw.elapsed()

            def one_run(k: int) -> _Run:
                if k == 0:
                    agent_rank, task_rank = np.arange(N), np.arange(M)
                else:
                    agent_rank, task_rank = rng.permutation(N), rng.permutation(M)
                market = _Market(problem, ins, reward, o["bid_warping"], agent_rank, task_rank)
                return self._run(market, max_iter, deadline)

            best, runs = best_of_runs(int(o["restarts"]), one_run,
                                      lambda new, old: plan_better(new.acceptable, new.energy,
                                                                   old.acceptable, old.energy), deadline)
            plans = {tuple(run.tours) for run in runs}
        info = {"reward_j": reward if mode == "table" else None, "actions": mode,
                "restarts_run": len(runs), "restarts_distinct": len(plans),
                "consensus": "synchronous, full communication", "bid_warping": o["bid_warping"],
                "cycle_period": best.cycle_period}
        return make_solution(self, problem, best.status, tours=best.tours, iterations=best.iterations,
                             converged_at=best.converged_at, trace_energy=np.array(best.trace_energy),
                             trace_acceptable=np.array(best.trace_acceptable, dtype=bool),
                             build_s=build_s, solve_s=sw.s - build_s, info=info)

    @staticmethod
    def _run(market: _Market, max_iter: int, deadline: Deadline) -> _Run:
        """Iterate bundle and consensus phases from empty bundles until a fixed point or a limit."""
        problem = market.problem
        N = problem.n_robots
        run = _Run(market.rows)  # updated in place
        seen: dict[tuple, int] = {}
        for t in range(1, max_iter + 1):
            before = market.state()
            added = cut = False
            for i in range(N):       # every agent bids against the last agreement
                if deadline.expired():
                    cut = True
                    break
                added |= market.build_bundle(i)
            market.consensus()
            run.trace_energy.append(market.energy())
            run.trace_acceptable.append(bool(np.all(market.z >= 0)))
            run.iterations = t
            if cut:
                run.status = "time_limit"
                break
            if not added:
                run.status = "converged"
                break
            state = market.state()
            if state != before:
                run.converged_at = t
            if run.cycle_period is None and state in seen:
                run.cycle_period = t - seen[state]
            seen.setdefault(state, t)
            if deadline.expired():
                run.status = "time_limit"
                break
        run.energy = market.energy()
        run.tours = market.tours()
        run.acceptable = bool(problem.tours_acceptable(run.tours))
        return run
