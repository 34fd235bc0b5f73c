"""One coalition-br run: a start, pair descent, kicks (perturb and descend); and the time
projection behind ``keep_kicking``."""

from __future__ import annotations

import math

import numpy as np

from mes_bench.solving.stop import Deadline
from mes_bench.solvers.coalition_br.common import GAIN_TOL, Stopped, pair_layout
from mes_bench.solvers.coalition_br.table import TablePricer, table_descend

#: Moves of the compiled table descent between two looks at the clock.
TABLE_CHUNK = 64


class Run:
    """One run: a random acceptable start, pair descent, then ``kicks`` perturb-and-descend steps.

    The state is one set per robot (the pricer's representation) and its cost. With a
    ``presolve`` pricer (level ``bounds``) the start is first improved by pair descent on
    the heading-free bounds, then the exact descent takes over. A kick draws
    ``kick_robots`` robots (one uniformly, the others uniformly among its pair partners),
    pools their sensors and deals them out again uniformly over the group's slots; pair
    descent follows; the result is kept if it is cheaper than the best plan of the run,
    else the run returns to that plan.
    """

    def __init__(self, pricer, I, J, N, M, K, rng, max_moves, kicks, kick_robots, deadline, presolve=None,
                 start=None, ruin=None, layout=None, extend=None):
        self.pricer, self.I, self.J, self.N, self.M, self.K = pricer, I, J, N, M, K
        self.start = start
        self.rng, self.max_moves, self.kicks, self.kick_robots = rng, max_moves, kicks, kick_robots
        self.deadline, self.presolve, self.ruin = deadline, presolve, ruin
        self.ruin_info: dict = {}
        self.partners, self.incidence = layout if layout is not None else pair_layout(I, J, N)
        self.moves = 0
        self.presolve_moves = 0
        self.trace: list[float] = []
        self.status = "converged"
        #: called once the run's ``kicks`` are spent: True to kick once more (``keep_kicking``)
        self.extend = extend

    def result(self) -> dict:
        N, M, K, rng, pricer = self.N, self.M, self.K, self.rng, self.pricer
        robots = np.arange(N)
        if self.start is not None:  # the given start (the nearest-robot sets), sensors in increasing order
            start = [tuple(sorted(int(x) for x in t)) for t in self.start]
        else:  # random acceptable start: the sensors take M of the N x K robot slots, uniformly
            owner = rng.permutation(np.repeat(robots, K))[:M]
            start = [tuple(np.flatnonzero(owner == r).tolist()) for r in range(N)]
        if self.ruin is not None:  # presolve "ruin": ruin and recreate on the bounds (solvers/_ruin.py)
            start, self.ruin_info = self.ruin(start, rng)
        if self.presolve is not None:
            ps = self.presolve
            with ps.on_bounds():
                rep = ps.from_sets(start)
                cost = ps.costs(rep, robots)
                try:
                    self._descend(ps, rep, cost, *ps.price(self.I, self.J, rep, cost), record=False)
                except Stopped:  # the pool bounds check the clock: moves apply in place, rep is the plan so far
                    self.status = "time_limit"
                start = ps.to_sets(rep)
        sets = pricer.from_sets(start)
        try:
            cost = pricer.start_costs(sets, robots) if hasattr(pricer, "start_costs") else pricer.costs(sets, robots)
        except Stopped:
            # no time left for the cheapest orderings (thousands of segments a set at m_max 8 on a cold
            # oracle): each set in its cheapest order where known, else its insertion order, priced as it is
            self.status = "time_limit"
            tours, cost = pricer.quick_plan(sets)
            return {"energy": float(cost.sum()), "sets": sets, "orders": tours, "trace": self.trace,
                    "moves": 0, "presolve_moves": self.presolve_moves, "status": self.status, "converged_at": 0,
                    "kicks": 0, "accepted": 0, "ruin": self.ruin_info}
        try:
            if self.status != "converged":
                state = (sets, cost)
            elif self._compiled(pricer):  # every pair is searched by the kernel's first call
                P = len(self.I)
                state = self._descend(pricer, sets, cost, np.zeros(P), np.zeros(P, dtype=np.int64),
                                      np.zeros(P, dtype=np.int64), touched=robots)
            else:
                state = self._descend(pricer, sets, cost, *pricer.price(self.I, self.J, sets, cost))
        except Stopped:  # moves apply in place, so (sets, cost) is the plan reached so far
            self.status = "time_limit"
            state = (sets, cost)
        best_energy = float(state[1].sum())
        best = self._copy(state)
        converged_at = len(self.trace)
        kicks = accepted = 0
        while (kicks < self.kicks or (self.extend is not None and self.extend())) \
                and self.status == "converged" and N > 1:
            if self.deadline.expired():
                self.status = "time_limit"
                break
            kicks += 1
            sets, cost, gain, split_a, split_b = self._copy(best)
            try:
                group = self._kick(sets, cost)
                self.trace.append(best_energy)  # the kick is an iteration; the run's best plan is unchanged
                state = self._descend(pricer, sets, cost, gain, split_a, split_b, touched=group, floor=best_energy)
            except Stopped:
                self.status = "time_limit"
                state = (sets, cost)
            energy = float(state[1].sum())
            if energy < best_energy - GAIN_TOL * max(1.0, best_energy):
                best_energy, best = energy, self._copy(state)
                accepted += 1
                self.trace[-1] = best_energy
                converged_at = len(self.trace)
        return {"energy": best_energy, "sets": best[0], "trace": self.trace, "moves": self.moves,
                "presolve_moves": self.presolve_moves, "status": self.status, "converged_at": converged_at,
                "kicks": kicks, "accepted": accepted, "ruin": self.ruin_info}

    @staticmethod
    def _copy(state):
        return tuple(x.copy() for x in state)

    def _kick(self, sets, cost) -> list[int]:
        rng, pricer, K = self.rng, self.pricer, self.K
        r = int(rng.integers(self.N))
        partners = self.partners[r]
        extra = rng.choice(partners, size=min(self.kick_robots - 1, len(partners)), replace=False)
        group = [r] + [int(x) for x in extra]
        members = pricer.to_sets(sets[group])
        pool = sorted(s for t in members for s in t)
        owner = rng.permutation(np.repeat(np.arange(len(group)), K))[:len(pool)]
        sets[group] = pricer.from_sets([tuple(s for s, w in zip(pool, owner) if w == g) for g in range(len(group))])
        cost[group] = pricer.costs(sets[group], np.array(group))
        return group

    @staticmethod
    def _compiled(pricer) -> bool:
        """Whether ``pricer`` descends compiled at its current level (the oracle pricer's exact level)."""
        return getattr(pricer, "compiled", False) and pricer.level == "exact"

    def _descend(self, pricer, sets, cost, gain, split_a, split_b, touched=None, floor=math.inf, record=True):
        """Best-improvement pair moves until no pair improves (or a limit); updates in place.

        With the compiled oracle pricer, ``split_a`` holds each pair's best split as a mask over its pool
        (``split_b`` is unused), as :meth:`~mes_bench.solvers.coalition_br.oracle.OraclePricer.descend` keeps it."""
        I, J = self.I, self.J
        if self._compiled(pricer):
            return self._descend_oracle(pricer, sets, cost, gain, split_a, split_b, touched, floor, record)
        if touched is not None:  # the pairs with a robot in touched
            hit = np.flatnonzero(self.incidence[touched].any(axis=0))
            gain[hit], split_a[hit], split_b[hit] = pricer.price(I[hit], J[hit], sets, cost)
        if isinstance(pricer, TablePricer):
            return self._descend_table(pricer, sets, cost, gain, split_a, split_b, floor, record)
        moves = 0
        while len(I):  # a single robot has no partner
            k = self._next_move(gain, cost, moves)
            if k is None:
                break
            i, j = int(I[k]), int(J[k])
            sets[i], sets[j] = split_a[k], split_b[k]
            cost[[i, j]] = pricer.costs(sets[[i, j]], np.array([i, j]))
            moves += 1
            if record:
                self.moves += 1
                self.trace.append(min(floor, float(cost.sum())))  # the run's best plan so far
            else:
                self.presolve_moves += 1
            hit = np.flatnonzero(self.incidence[i] | self.incidence[j])
            gain[hit], split_a[hit], split_b[hit] = pricer.price(I[hit], J[hit], sets, cost)
        return sets, cost, gain, split_a, split_b

    def _next_move(self, gain, cost, moves: int) -> int | None:
        """The pair to move next (the largest gain, first of ties), or ``None``: no pair gains, or a limit
        stops the descent (``status`` then says which: ``max_iter`` or ``time_limit``)."""
        k = int(np.argmax(gain))
        if gain[k] <= GAIN_TOL * max(1.0, float(cost.sum())):
            return None
        if moves >= self.max_moves:
            self.status = "max_iter"
            return None
        if self.deadline.expired():
            self.status = "time_limit"
            return None
        return k

    def _descend_table(self, pricer, sets, cost, gain, split_a, split_b, floor, record):
        """:meth:`_descend` over the table, compiled (:func:`table_descend`): the same moves in the same order.

        The clock is checked before the first move and between chunks of :data:`TABLE_CHUNK`
        moves (a chunk takes microseconds at the table's sizes); the trace is rebuilt from the
        kernel's move log with the same sums as the Python loop.
        """
        I, J = np.asarray(self.I, dtype=np.int64), np.asarray(self.J, dtype=np.int64)
        look = pricer.lookup()
        logs = self._logs()
        moves = 0
        while len(I):
            if self._next_move(gain, cost, moves) is None:
                break
            before = cost.copy()
            n, code = table_descend(I, J, sets, cost, gain, split_a, split_b, *look, self.K, self.M, GAIN_TOL,
                                     self.max_moves - moves, TABLE_CHUNK, *logs)
            moves += n
            if self._chunk_done(n, code, logs, before, floor, record):
                break
        return sets, cost, gain, split_a, split_b

    def _descend_oracle(self, pricer, sets, cost, gain, mask, spare, touched, floor, record):
        """:meth:`_descend` through the oracle pricer's compiled descent: the same moves in the same order.

        The pairs with a robot in ``touched`` are searched first (all of them at a run's start); the
        clock is checked between chunks of :data:`TABLE_CHUNK` moves and, inside the pricer, before each
        batch of sets it prices (:class:`Stopped`: the moves made so far stay applied)."""
        I, J = np.asarray(self.I, dtype=np.int64), np.asarray(self.J, dtype=np.int64)
        dirty = np.zeros(len(I), dtype=bool) if touched is None else self.incidence[touched].any(axis=0)
        logs = self._logs()
        moves = 0
        while len(I):
            before = cost.copy()
            try:
                n, code = pricer.descend(I, J, sets, cost, gain, mask, dirty, self.max_moves - moves, TABLE_CHUNK,
                                         logs)
            except Stopped as stop:  # the moves made before it are traced as the Python loop traced them
                self._record(stop.args[0] if stop.args else 0, logs, before, floor, record)
                raise
            moves += n
            if self._chunk_done(n, code, logs, before, floor, record):
                break
            if self.deadline.expired():
                self.status = "time_limit"
                break
        return sets, cost, gain, mask, spare

    @staticmethod
    def _logs() -> list[np.ndarray]:
        """The compiled descents' move log: the pair's robots and their new costs, :data:`TABLE_CHUNK` moves."""
        return [np.empty(TABLE_CHUNK, dtype=np.int64), np.empty(TABLE_CHUNK, dtype=np.int64),
                np.empty(TABLE_CHUNK), np.empty(TABLE_CHUNK)]

    def _chunk_done(self, n, code, logs, before, floor, record) -> bool:
        """Trace a compiled chunk's ``n`` moves; whether the descent ends there (code 0: no pair gains; 1:
        ``max_moves`` spent, the status says so)."""
        self._record(n, logs, before, floor, record)
        if code == 1:
            self.status = "max_iter"
        return code in (0, 1)

    def _record(self, n, logs, before, floor, record) -> None:
        """Count ``n`` logged moves and trace each (``before``: the costs before them), as the Python loop does."""
        if record:
            self.moves += n
            for q in range(n):
                before[logs[0][q]], before[logs[1][q]] = logs[2][q], logs[3][q]
                self.trace.append(min(floor, float(before.sum())))  # the run's best plan so far
        else:
            self.presolve_moves += n


def projection(restarts: int, deadline: Deadline, kept: list):
    """``extend`` of the nearest-robot run under ``keep_kicking = "auto"`` (module docstring).

    The projection is optimistic (a random start descends longer than the nearest one), so
    :func:`best_of_runs`' ``then`` hook checks again after each random restart at its pace.

    True (and ``kept`` records it) while the ``restarts`` random runs, each projected to take
    as long as this run so far, would not all finish in the time left; once true it stays so
    (the run's time grows, the time left shrinks), and the clock ends the kicks.
    """
    begun = deadline.elapsed()

    def extend() -> bool:
        if kept or restarts * (deadline.elapsed() - begun) > deadline.remaining():
            kept.append(True)
            return True
        return False

    return extend
