"""Two-robot coalitional best response: pairs pool their sensors and re-split them optimally.

Start: a seeded random *acceptable* partition (the sensors take ``M`` of the ``N x m_max``
robot slots, drawn uniformly; every robot flies its cheapest ordering). Move: a pair of
robots pools its sensors and re-splits them in the cheapest way over their action
tables (every subset of the pool for one robot, the rest for the other, each within
``m_max``, each robot its cheapest ordering of its share). All pairs are priced, the
best improving move is applied, the affected pairs re-priced, until no pair improves.

This is the two-route exchange of local search, seen as a game: under the ``marginal``
utility with coverage kept, a pair's joint utility gain is exactly its energy saving,
so the move is the pair's coalitional best response. With a penalty large enough to
force coverage, every partition with well-ordered tours is a pure Nash equilibrium of
the marginal game, so one-robot-at-a-time learners stall there; pair moves can leave
such equilibria. An iteration is one applied move.
"""

from __future__ import annotations

import numpy as np

from mes_bench.solving.contract import Budget, Stopwatch, make_solution
from mes_bench.game import Game
from mes_bench.problem import sensor_cost_scale
from mes_bench.solving.base import SolverBase
from mes_bench.solving.learner import LEARNER_DEFAULTS
from mes_bench.solving.restarts import best_of_runs
from mes_bench.solving.stop import Deadline

GAIN_TOL = 1e-9
#: Sensor sets are int64 bitmasks.
MAX_SENSORS = 62


class CoalitionBR(SolverBase):
    name = "coalition-br"
    kind = "learner"
    description = "two-robot coalitional best response (pairwise re-split; two-route exchange)"
    # pair moves are defined by the pair's energy (their joint marginal utility): no utility
    # option; ``penalty`` (units of the sensor cost scale) only sets the game in which the
    # returned plan is checked for being a pure Nash equilibrium (``info["nash"]``)
    defaults = {"penalty": LEARNER_DEFAULTS["penalty"], "max_iter": LEARNER_DEFAULTS["max_iter"], "restarts": 10}

    def __init__(self, **options):
        super().__init__(**options)
        for key in ("max_iter", "restarts"):
            if int(self.options[key]) < 1:
                raise ValueError(f"solver {self.name!r}: {key} must be >= 1, got {self.options[key]}")
        if not float(self.options["penalty"]) >= 0:
            raise ValueError(f"solver {self.name!r}: penalty must be >= 0")

    def skip(self, problem):
        if problem.n_sensors > MAX_SENSORS:
            return (f"coalition-br handles at most {MAX_SENSORS} sensors per group (64-bit sensor sets), "
                    f"got {problem.n_sensors}; split the team (--partition)")
        return None

    def solve(self, problem, *, seed: int, budget: Budget):
        o = self.options
        max_iter = int(budget.max_iter or o["max_iter"]) * problem.n_robots
        rng = np.random.default_rng(seed)
        deadline = Deadline(budget.time_limit_s)
        N, M, K = problem.n_robots, problem.n_sensors, problem.table.m_max
        reason = self.skip(problem)
        if reason is not None:
            return make_solution(self, problem, "skipped", None, info={"reason": reason})
        pr = problem.pruned
        with Stopwatch() as sw:
            set_masks = np.zeros(pr.n_sets, dtype=np.int64)
            for col in range(pr.set_seqs.shape[1]):
                s = pr.set_seqs[:, col]
                set_masks |= np.where(s >= 0, np.left_shift(np.int64(1), np.maximum(s, 0).astype(np.int64)), 0)
            pricer = _PairPricer(pr.energy_j, set_masks, K, M)
            build_s = sw.elapsed()
            best, runs = best_of_runs(
                int(o["restarts"]),
                lambda k: self._run(pricer, N, M, K, np.random.default_rng(rng.integers(2**63)), max_iter, deadline),
                lambda new, old: new[0] < old[0] - 1e-12, deadline)
        energy, masks, trace, iterations, status = best
        sid, _ = pricer.ids(masks)
        actions = pr.best_action[np.arange(N), sid]
        penalty = float(o["penalty"]) * sensor_cost_scale(problem)
        nash = Game(problem, "marginal", penalty=penalty).is_nash(actions)
        return make_solution(self, problem, status, actions, iterations=iterations, converged_at=iterations,
                             trace_energy=np.array(trace), trace_acceptable=np.ones(len(trace), dtype=bool),
                             build_s=build_s, solve_s=sw.s - build_s,
                             info={"restarts_run": len(runs), "moves": iterations, "nash": nash, "utility": "marginal"})

    def _run(self, pricer, N, M, K, rng, max_iter, deadline):
        # random acceptable start: the sensors take M of the N x K robot slots, uniformly
        owner = rng.permutation(np.repeat(np.arange(N), K))[:M]
        masks = np.zeros(N, dtype=np.int64)
        np.bitwise_or.at(masks, owner, np.left_shift(np.int64(1), np.arange(M, dtype=np.int64)))
        cost = pricer.costs(masks)
        I, J = np.triu_indices(N, k=1)
        gain, split_a, split_b = pricer.price(I, J, masks, cost)
        trace: list[float] = []
        moves = 0
        status = "max_iter"
        while moves < max_iter:
            if len(I) == 0:  # a single robot has no partner
                status = "converged"
                break
            k = int(np.argmax(gain))
            if gain[k] <= GAIN_TOL * max(1.0, float(cost.sum())):
                status = "converged"
                break
            i, j = int(I[k]), int(J[k])
            masks[i], masks[j] = split_a[k], split_b[k]
            cost[[i, j]] = pricer.costs(masks[[i, j]], np.array([i, j]))
            moves += 1
            trace.append(float(cost.sum()))
            hit = np.flatnonzero((I == i) | (J == i) | (I == j) | (J == j))
            gain[hit], split_a[hit], split_b[hit] = pricer.price(I[hit], J[hit], masks, cost)
            if deadline.expired():
                status = "time_limit"
                break
        return float(cost.sum()), masks, trace, moves, status


class _PairPricer:
    """Best re-split of many robot pairs at once (sensor sets as int64 bitmasks, M <= 62).

    Every pool (the union of a pair's two sets, at most ``2 K`` sensors) is split in all
    ``2^(2K)`` ways at once: subsets are bit patterns over the pool's sensors, mapped to
    set ids by a direct lookup table (``M <= 22``) or binary search over the sorted masks
    of the pruned table's sets.
    """

    DENSE_BITS = 22  # up to 2^22 masks: a direct lookup table (16 MB of int32)

    def __init__(self, E: np.ndarray, set_masks: np.ndarray, K: int, n_sensors: int):
        self.E, self.K = E, K
        width = 2 * K
        self.width = width
        patterns = ((np.arange(2 ** width)[:, None] >> np.arange(width)) & 1).astype(np.int64)
        keep = patterns.sum(axis=1) <= K  # one side of a split holds at most K sensors
        self.patterns = patterns[keep]
        self.pop = self.patterns.sum(axis=1)
        if n_sensors <= self.DENSE_BITS:
            self.table = np.full(1 << n_sensors, -1, dtype=np.int32)
            self.table[set_masks] = np.arange(len(set_masks), dtype=np.int32)
        else:
            self.table = None
            self.order = np.argsort(set_masks)
            self.sorted = set_masks[self.order]

    def ids(self, masks: np.ndarray):
        if self.table is not None:
            sid = self.table[masks]
            return sid, sid >= 0
        idx = np.clip(np.searchsorted(self.sorted, masks), 0, len(self.sorted) - 1)
        return self.order[idx], self.sorted[idx] == masks

    def costs(self, masks: np.ndarray, robots: np.ndarray | None = None) -> np.ndarray:
        robots = np.arange(len(masks)) if robots is None else robots
        sid, ok = self.ids(masks)
        assert ok.all()
        return self.E[robots, sid].astype(float)

    def price(self, I, J, masks, cost):
        """Gain and best split ``(mask_i, mask_j)`` of each pair ``(I[k], J[k])``."""
        pools = masks[I] | masks[J]
        bits = (pools[:, None] >> np.arange(62)) & 1
        k = bits.sum(axis=1)
        pos = np.sort(np.where(bits == 1, np.arange(62), 62), axis=1)[:, : self.width]
        value = np.where(pos < 62, np.left_shift(np.int64(1), np.minimum(pos, 61)), 0)
        sub = self.patterns @ value.T                                   # (P, pairs)
        slot_ok = (self.patterns[:, None, :] * (np.arange(self.width)[None, None, :] >= k[None, :, None])).sum(axis=2) == 0
        valid = slot_ok & (self.pop[:, None] <= self.K) & ((k[None, :] - self.pop[:, None]) <= self.K)
        rest = pools[None, :] ^ sub
        sa, oka = self.ids(sub)
        sb, okb = self.ids(rest)
        c = self.E[I[None, :], sa] + self.E[J[None, :], sb]
        c = np.where(valid & oka & okb, c, np.inf)
        best = np.argmin(c, axis=0)
        cols = np.arange(len(I))
        gain = cost[I] + cost[J] - c[best, cols]
        return gain, sub[best, cols], rest[best, cols]
