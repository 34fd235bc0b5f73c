"""Two-robot coalitional best response: pairs pool their sensors and re-split them optimally.

Start: a seeded random *acceptable* partition (the sensors take ``M`` of the ``N x m_max``
robot slots, drawn uniformly; every robot flies its cheapest ordering). With ``start =
"nearest"`` (default) one run more comes first, from the nearest-robot sets
(:func:`mes_bench.problem.nearest_sets`: each sensor, closest first, to the nearest robot with
room), with ``nearest_kicks`` kicks (default: ``kicks``) and a generator of its own, so the
random restarts are exactly those of ``start = "random"`` and the plan is never worse for the
same seed (where no clock binds). Why: at 50 x 200 a random start is far from any good plan
(its cold descent ran out of a 5 s limit at 16,000-21,000 J), the nearest start descends to
11,524 J within 2 s; without geometry (a table alone) there is no such run. Move: a pair of
robots pools its sensors and re-splits them in the cheapest way (every subset of the
pool for one robot, the rest for the other, each within ``m_max``, each robot its
cheapest ordering of its share). The candidate pairs are priced, the best improving
move is applied, the pairs of the two robots re-priced, until no pair improves. A pair
re-split contains every relocation of one sensor and every exchange of sensors between
the two robots.

This is the two-route exchange of local search, seen as a game: under the ``marginal``
utility with coverage kept, a pair's joint utility gain is exactly its energy saving,
so the move is the pair's coalitional best response. With a penalty large enough to
force coverage, every partition with well-ordered tours is a pure Nash equilibrium of
the marginal game, so one-robot-at-a-time learners stall there; pair moves can leave
such equilibria. An iteration is one applied move (or one kick, below).

Candidate pairs (option ``neighbours = k``): ``(i, j)`` is a candidate when ``j`` is among
the ``k`` robots whose homes are nearest to ``i``'s home, or ``i`` among ``j``'s
(:func:`neighbour_pairs`); every pair when ``N <= k + 1`` (the default ``k = 10`` keeps
every pair up to 11 robots, so small instances are unchanged). Cost in quality: a plan
can be stable for the neighbour pairs and still improvable by a pair of distant robots;
such pairs rarely gain (their tours cost more to swap), and the number of pairs drops
from ``N (N - 1) / 2`` to at most ``N k``.

Kicks (option ``kicks``, default 2; 0 is plain descent): an iterated-local-search step. A
kick draws ``kick_robots`` robots (one uniformly, the others among its candidate
partners), pools their sensors, deals them out again uniformly over the group's slots
and descends with pair moves; the result is kept when cheaper than the run's best plan.
It stays a coalitional learner: the kick is a random joint deviation of a small
coalition, the descent its members' pairwise best responses. Restarts (``restarts``,
default 15) run independent seeded starts and keep the cheapest plan. The defaults were
chosen by measurement on six 10 x 20 ``m_max`` 3 instances (``instances/random/r10x20_m3.json``
and ``generate --robots 10 --sensors 20 --m-max 3 --seed 101..103`` among them), 20 seeds each,
table mode: 10 restarts without kicks, 0.68% median gap to the optimum on ``r10x20_m3`` (up to
0.72% on the others), 18-29 ms; 20 restarts, 0.34% (0.24%); 15 restarts with 2 kicks each, 0.00%
on all six (max 1.3%), 37-46 ms (2 loaded cores). Where the clock binds (50 x 200) the restarts
beyond the first rarely run; a kick there costs less than a restart's descent.

Keep kicking (option ``keep_kicking``: ``auto``, default; ``no``): under a time limit, once the
nearest-robot run has spent its kicks, it goes on kicking until the clock stops it whenever
the random restarts, each projected to take as long as that run took so far, would not all
finish in the time left; and after each random restart, when the restarts left would not
finish at the pace of those made, they are dropped for a run that starts from the best plan
so far and kicks until the clock (``info["kept_kicking"]``; ``restarts_run`` counts that
run). Where the restarts fit (every table-mode instance of the repository under the default
60 s) nothing changes; where they do not, a random start that the clock cuts off is worth
less than more kicks on the best plan so far. Measured on a cold ``big_50x200`` oracle, 60 s,
seeds 0 and 1 (2026-12-23, a machine 2-4x slower than the README's): 11,180 J and
11,152 J (4.5% and 4.3% above the optimum, 10,672.19 J) against 11,524 J and 11,231 J with
``keep_kicking = "no"``; under 5 s the nearest run's 14-19 kicks found nothing (11,524 J either way).

Table or oracle (option ``actions``: ``auto``, the table when the problem's table is
built, else the route oracle; ``table``; ``oracle``):

* **table**: sensor sets are int64 bitmasks (at most 62 sensors; more is skipped with the
  reason) and a split's cost is two lookups in the pruned table (:class:`_TablePricer`);
* **oracle**: sensor sets are sorted tuples, no sensor cap; a set's energy is its exact
  cheapest ordering through the oracle (:class:`mes_bench.solvers._sets.SetCosts`: every
  ordering bounded by segment bounds, then priced exactly in bound order until the next
  bound exceeds the best; memoised by ``(robot, sorted tuple)`` and shared by every solve
  on the same oracle). All splits of a pool are bounded at once by a heading-free DP over
  the pool's subsets and only those whose bound beats the pair's current cost are
  examined, in bound order, each first against its ordering bounds
  (:class:`_OraclePricer`). The best split is the exact one, with the table pricer's tie
  rule (first cheapest split pattern), so **both modes give the same plan for the same
  seed** (tested on small instances) as long as the presolve is the same.

Presolve (option ``presolve``): ``bounds`` first improves each start by pair descent on
the heading-free bounds (nothing planned), then descends exactly; ``none`` (default) does
not; ``auto`` is ``bounds`` in oracle mode and ``none`` in table mode. With the default
both modes give the same plan for the same seed; with ``auto`` they start their exact
descent from different plans and may end at different ones. Measured on
``r10x20_m3`` (8 seeds, oracle mode): ``bounds`` halves the time but its descent ends at
worse local optima (median gap 1.27% against 0.68%), hence the default.

Ruin and recreate (``presolve = "ruin"``; the registered name ``coalition-rr`` is coalition-br
with it and ``restarts = 0``, so the nearest-robot run alone): before the exact descent each
run's start is improved on the same heading-free bounds by ``ruin_chains`` (default 4)
independent annealing chains of ``ruin_steps`` x ``M`` (default 400 x ``M``) steps of ruin and
recreate (:mod:`mes_bench.solvers._ruin`, compiled), and the chains' cheapest bound plan is
kept: the robots holding a seed sensor and its nearest ``q`` in ``ruin_q`` (default 5-15) drop
them (a joint deviation of that coalition), and the sensors are dealt out again one at a time
to the robot whose tour they lengthen least (a sequential auction of marginal costs); the
temperature falls from ``ruin_t0`` to ``ruin_t1`` times the instance's mean single-sensor tour
bound (:func:`mes_bench.solvers._ruin.temperature_scale`: independent of the start and of how
the sensors are numbered); the start's sets are first put in a cheapest-insertion order. The
stage takes at most ``ruin_share`` (default half) of the time left; nothing is planned in it.
The bounds ignore turning, which costs about 8% of a plan at ``big_50x200`` and about evenly
so (a plan 0.1% above the optimum, 10,683 J exact, is 9,849 J on the bounds; the default's
nearest run: 11,524 J and 10,638 J), hence a good bound plan is a good plan; the exact pair
descent and kicks then run as above. Measured on a cold ``big_50x200`` oracle (2026-12-23,
seeds 0-7, ``--time-limit 60``): 0.00-1.60% above the optimum (median 0.36%; seed 2 ends at the
optimum itself) in 1.8-2.4 s, against 7.4% for the default's nearest run at 5 s. One chain's result varies widely with the seed
at the same steps (200,000 steps: 0.12-1.80% before the exact descent), hence several short
chains (with the first tuning: 4 chains of 400 x ``M`` steps median 0.64%, max 0.86%; 3 of 500:
0.70%, 1.49%; 5 of 300: 0.87%, 1.39%; one of 1,500 x ``M``: 0.83%, 1.85%, seeds 0-4). On
``r10x20_m3`` the bound optimum it reaches is 1.26% above the optimum for every seed, where the
default finds the optimum: the bounds' ranking of plans is too coarse there, and the default
stays the better learner below the table's limit. Temperatures and ``q`` chosen on
``big_50x200`` over seeds 0-4 from ``t0`` in 0.2-1.0, ``t1`` in 0.002-0.01 (then in units of
the start's cost per sensor, 83-88 J there; the defaults are the same temperatures, about 42 J
to 0.8 J, in units of the mean single-sensor tour bound, 102.8 J), ``q`` from 3-10 to 8-25.

Reported in ``info``: ``actions``, ``restarts_run``, ``moves``, ``presolve_moves``,
``presolve``, ``kicks_run``, ``kicks_accepted``, ``pairs`` (candidate pairs), with ``presolve = "ruin"``
``ruin_steps``, ``ruin_accepted``, ``ruin_start_bound`` and ``ruin_best_bound`` (J, on the bounds), ``nash``
(whether no robot gains by a lone deviation under the marginal utility: over the table,
or through :meth:`~mes_bench.routes.RouteOracle.best_routes`, only up to 62 sensors and
while time is left, else ``None``) and, in oracle mode, the pricer's work counters.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from mes_bench.problem import Problem, nearest_sets, sensor_cost_scale
from mes_bench.solving.base import SolverBase
from mes_bench.solving.contract import Budget, Stopwatch, make_solution
from mes_bench.solving.learner import LEARNER_DEFAULTS
from mes_bench.solving.restarts import best_of_runs
from mes_bench.solving.stop import Deadline
from mes_bench.solvers import _ruin
from mes_bench.solvers._sets import (SetCosts, _pool_layout, actions_mode, actions_skip, check_actions_option,
                                    shared_set_costs, warmup_kernels)

GAIN_TOL = 1e-9
PRESOLVE = ("auto", "none", "bounds", "ruin")
#: Values of the ``start`` option (module docstring).
STARTS = ("nearest", "random")
#: Values of the ``keep_kicking`` option (module docstring).
KEEP_KICKING = ("auto", "no")
#: Sensor sets whose exact energies one call asks for in the oracle pricer before the clock is checked
#: again (a cold 50 x 200 oracle plans about 2 ms of segments per set).
ENERGY_SLICE = 64
#: Sensor sets of the table pricer are int64 bitmasks.
TABLE_MAX_SENSORS = 62
#: Moves of the compiled table descent between two looks at the clock.
TABLE_CHUNK = 64


def neighbour_pairs(problem: Problem, k: int) -> tuple[np.ndarray, np.ndarray]:
    """Candidate pairs ``(I, J)``, ``I < J``: ``j`` among the ``k`` robots nearest to ``i``'s home or vice versa.

    All pairs when ``N <= k + 1`` or when the problem has no geometry (a table alone).
    Distances are between start positions; ties go to the lower index. Sorted by ``(I, J)``.
    """
    N = problem.n_robots
    if N <= k + 1 or problem.oracle is None:
        return np.triu_indices(N, k=1)
    homes = problem.oracle.instance.robot_poses()[:, :2]
    d = np.hypot(homes[:, None, 0] - homes[None, :, 0], homes[:, None, 1] - homes[None, :, 1])
    np.fill_diagonal(d, np.inf)
    near = np.argsort(d, axis=1, kind="stable")[:, :k]
    adj = np.zeros((N, N), dtype=bool)
    adj[np.repeat(np.arange(N), k), near.reshape(-1)] = True
    adj |= adj.T
    I, J = np.nonzero(np.triu(adj, k=1))
    return I, J


class _TablePricer:
    """Best re-split of many robot pairs at once over the pruned table (sensor sets as int64 bitmasks, M <= 62).

    Every pool (the union of a pair's two sets, at most ``2 K`` sensors) is split in all
    ``2^(2K)`` ways at once: subsets are bit patterns over the pool's sensors, mapped to
    set ids by a direct lookup table (``M <= 22``) or binary search over the sorted masks
    of the pruned table's sets.
    """

    DENSE_BITS = 22  # up to 2^22 masks: a direct lookup table (16 MB of int32)

    def __init__(self, problem: Problem):
        pr = problem.pruned
        K, M = problem.m_max, problem.n_sensors
        set_masks = np.zeros(pr.n_sets, dtype=np.int64)
        for col in range(pr.set_seqs.shape[1]):
            s = pr.set_seqs[:, col]
            set_masks |= np.where(s >= 0, np.left_shift(np.int64(1), np.maximum(s, 0).astype(np.int64)), 0)
        self.pr, self.E, self.K, self.M = pr, pr.energy_j, K, M
        width = 2 * K
        self.width = width
        patterns = ((np.arange(2 ** width)[:, None] >> np.arange(width)) & 1).astype(np.int64)
        keep = patterns.sum(axis=1) <= K  # one side of a split holds at most K sensors
        self.patterns = patterns[keep]
        self.pop = self.patterns.sum(axis=1)
        self.pattern_value = self.patterns @ (np.int64(1) << np.arange(width, dtype=np.int64))  # bit t = slot t
        self.bit_positions = np.arange(min(M, 62), dtype=np.int64)
        if M <= self.DENSE_BITS:
            self.table = np.full(1 << M, -1, dtype=np.int32)
            self.table[set_masks] = np.arange(len(set_masks), dtype=np.int32)
        else:
            self.table = None
            self.order = np.argsort(set_masks)
            self.sorted = set_masks[self.order]

    # representation: a set is an int64 bitmask; the plan's sets are an int64 array
    def from_sets(self, sets: list[tuple[int, ...]]) -> np.ndarray:
        return np.array([sum(1 << s for s in t) for t in sets], dtype=np.int64)

    def to_sets(self, rep: np.ndarray) -> list[tuple[int, ...]]:
        return [tuple(s for s in range(self.M) if (int(m) >> s) & 1) for m in rep]

    def ids(self, masks: np.ndarray):
        if self.table is not None:
            sid = self.table[masks]
            return sid, sid >= 0
        idx = np.clip(np.searchsorted(self.sorted, masks), 0, len(self.sorted) - 1)
        return self.order[idx], self.sorted[idx] == masks

    def costs(self, masks: np.ndarray, robots: np.ndarray) -> np.ndarray:
        sid, ok = self.ids(masks)
        assert ok.all()
        return self.E[robots, sid].astype(float)

    def tours(self, masks: np.ndarray) -> np.ndarray:
        """Table rows of each robot's cheapest ordering of its set."""
        sid, _ = self.ids(masks)
        return self.pr.best_action[np.arange(len(masks)), sid]

    def price(self, I, J, masks, cost):
        """Gain and best split ``(mask_i, mask_j)`` of each pair ``(I[k], J[k])``.

        Splits are bit patterns over the pool's sensors in increasing order (bit ``t`` puts
        the ``t``-th smallest sensor of the pool with robot ``i``); the first cheapest wins.
        Compiled (:func:`_table_price`); :meth:`price_numpy` is the same rule in numpy.
        """
        n = len(I)
        gain, a, b = np.empty(n), np.empty(n, dtype=np.int64), np.empty(n, dtype=np.int64)
        _table_price(np.asarray(I, dtype=np.int64), np.asarray(J, dtype=np.int64), masks, np.asarray(cost, float),
                     *self.lookup(), self.K, self.M, gain, a, b)
        return gain, a, b

    def lookup(self) -> tuple:
        """``(E, is_dense, dense, sorted, order)``: the kernels' view of the set ids and energies."""
        if self.table is not None:
            return self.E, True, self.table, np.zeros(1, dtype=np.int64), np.zeros(1, dtype=np.int64)
        return self.E, False, np.zeros(1, dtype=np.int32), self.sorted, np.asarray(self.order, dtype=np.int64)

    def price_numpy(self, I, J, masks, cost):
        """:meth:`price` in numpy (the reference of the compiled kernel: tests/solvers/test_coalition_br.py)."""
        pools = masks[I] | masks[J]
        at = self.bit_positions                                         # only the M sensors' bits can be set
        bits = (pools[:, None] >> at) & 1
        k = bits.sum(axis=1)
        pos = np.sort(np.where(bits == 1, at, 62), axis=1)[:, : self.width]
        if pos.shape[1] < self.width:  # fewer sensors than slots: the missing slots are empty
            pos = np.pad(pos, ((0, 0), (0, self.width - pos.shape[1])), constant_values=62)
        value = np.where(pos < 62, np.left_shift(np.int64(1), np.minimum(pos, 61)), 0)
        sub = self.patterns @ value.T                                   # (P, pairs)
        # a pattern may use only the pool's k slots: its bits all below bit k
        slot_ok = self.pattern_value[:, None] < (np.int64(1) << k)[None, :]
        valid = slot_ok & ((k[None, :] - self.pop[:, None]) <= self.K)  # every pattern has pop <= K
        rest = pools[None, :] ^ sub
        sa, oka = self.ids(sub)
        sb, okb = self.ids(rest)
        c = self.E[I[None, :], sa] + self.E[J[None, :], sb]
        c = np.where(valid & oka & okb, c, np.inf)
        best = np.argmin(c, axis=0)
        cols = np.arange(len(I))
        gain = cost[I] + cost[J] - c[best, cols]
        return gain, sub[best, cols], rest[best, cols]


@njit(cache=True, nogil=True)
def _table_id(mask, is_dense, dense, srt, order):  # pragma: no cover - compiled
    if is_dense:
        return dense[mask]
    lo, hi = 0, len(srt)
    while lo < hi:
        mid = (lo + hi) // 2
        if srt[mid] < mask:
            lo = mid + 1
        else:
            hi = mid
    if lo < len(srt) and srt[lo] == mask:
        return order[lo]
    return -1


@njit(cache=True, nogil=True)
def _price_one(i, j, masks, cost, E, is_dense, dense, srt, order, K, M, pos):  # pragma: no cover - compiled
    """Gain and robot ``i``'s side of the best split of the pair ``(i, j)`` (see :func:`_table_price`)."""
    pool = masks[i] | masks[j]
    cnt = 0
    for s in range(min(M, 62)):
        if (pool >> s) & 1:
            pos[cnt] = s
            cnt += 1
    best = np.inf
    ba = np.int64(0)
    for pat in range(1 << cnt):
        pop = 0
        sub = np.int64(0)
        for t in range(cnt):
            if (pat >> t) & 1:
                pop += 1
                sub |= np.int64(1) << pos[t]
        if pop > K or cnt - pop > K:
            continue
        ida = _table_id(sub, is_dense, dense, srt, order)
        if ida < 0:
            continue
        idb = _table_id(pool ^ sub, is_dense, dense, srt, order)
        if idb < 0:
            continue
        v = E[i, ida] + E[j, idb]
        if v < best:
            best = v
            ba = sub
    return cost[i] + cost[j] - best, ba


@njit(cache=True, nogil=True)
def _table_price(I, J, masks, cost, E, is_dense, dense, srt, order, K, M, gain, out_a, out_b):  # pragma: no cover
    """:meth:`_TablePricer.price`, compiled: patterns in increasing order, the first cheapest split wins;
    no valid split gives gain ``-inf`` with the pattern 0 (everything to ``J``), as the numpy form's argmin."""
    pos = np.empty(64, dtype=np.int64)
    for k in range(len(I)):
        g, ba = _price_one(I[k], J[k], masks, cost, E, is_dense, dense, srt, order, K, M, pos)
        gain[k] = g
        out_a[k] = ba
        out_b[k] = (masks[I[k]] | masks[J[k]]) ^ ba


@njit(cache=True, nogil=True)
def _table_descend(I, J, masks, cost, gain, out_a, out_b, E, is_dense, dense, srt, order, K, M, tol, moves_left,
                   chunk, log_i, log_j, log_ci, log_cj):  # pragma: no cover - compiled
    """At most ``chunk`` moves of :meth:`_Run._descend` over the table, in place; returns ``(moves, status)``.

    ``status``: 0 no pair gains (converged), 1 ``moves_left`` spent, 2 the chunk spent with a
    move pending (the caller checks its clock and calls again). Move ``n`` is logged as the
    pair ``(log_i[n], log_j[n])`` and the two robots' new costs, so the caller rebuilds the
    trace with its own sums.
    """
    pos = np.empty(64, dtype=np.int64)
    P = len(I)
    n = 0
    while P > 0:
        k = 0
        for q in range(1, P):
            if gain[q] > gain[k]:
                k = q
        tot = 0.0
        for r in range(len(cost)):
            tot += cost[r]
        if gain[k] <= tol * max(1.0, tot):
            return n, 0
        if n >= moves_left:
            return n, 1
        if n >= chunk:
            return n, 2
        i, j = I[k], J[k]
        masks[i], masks[j] = out_a[k], out_b[k]
        cost[i] = E[i, _table_id(masks[i], is_dense, dense, srt, order)]
        cost[j] = E[j, _table_id(masks[j], is_dense, dense, srt, order)]
        log_i[n], log_j[n], log_ci[n], log_cj[n] = i, j, cost[i], cost[j]
        n += 1
        for q in range(P):
            if I[q] == i or I[q] == j or J[q] == i or J[q] == j:
                g, ba = _price_one(I[q], J[q], masks, cost, E, is_dense, dense, srt, order, K, M, pos)
                gain[q] = g
                out_a[q] = ba
                out_b[q] = (masks[I[q]] | masks[J[q]]) ^ ba
    return n, 0


class CoalitionBR(SolverBase):
    name = "coalition-br"
    kind = "learner"
    description = "two-robot coalitional best response (pairwise re-split; two-route exchange) with kicks"
    needs_table = False
    prefers_table = True
    defaults = {"penalty": LEARNER_DEFAULTS["penalty"], "max_iter": LEARNER_DEFAULTS["max_iter"], "restarts": 15,
                "kicks": 2, "kick_robots": 3, "neighbours": 10, "presolve": "none", "actions": "auto",
                "start": "nearest", "nearest_kicks": None, "keep_kicking": "auto", "ruin_steps": 400,
                "ruin_chains": 4, "ruin_t0": 0.4, "ruin_t1": 0.008, "ruin_q": (5, 15), "ruin_share": 0.5}

    def __init__(self, **options):
        super().__init__(**options)
        o = self.options
        lows = {"max_iter": 1, "restarts": 0 if o["start"] == "nearest" else 1,  # 0: the nearest run alone
                "neighbours": 1, "kicks": 0, "kick_robots": 2, "ruin_steps": 0, "ruin_chains": 1}
        for key, low in lows.items():
            if isinstance(o[key], bool) or not isinstance(o[key], (int, np.integer)) or o[key] < low:
                raise ValueError(f"solver {self.name!r}: {key} must be an integer >= {low}, got {o[key]!r}")
        if not float(o["penalty"]) >= 0:
            raise ValueError(f"solver {self.name!r}: penalty must be >= 0")
        k = o["nearest_kicks"]
        if k is not None and (isinstance(k, bool) or not isinstance(k, (int, np.integer)) or k < 0):
            raise ValueError(f"solver {self.name!r}: nearest_kicks must be an integer >= 0 or None, got {k!r}")
        if o["keep_kicking"] not in KEEP_KICKING:
            raise ValueError(f"solver {self.name!r}: keep_kicking must be one of {', '.join(KEEP_KICKING)}, "
                             f"got {o['keep_kicking']!r}")
        if o["start"] not in STARTS:
            raise ValueError(f"solver {self.name!r}: start must be one of {', '.join(STARTS)}, got {o['start']!r}")
        if o["presolve"] not in PRESOLVE:
            raise ValueError(f"solver {self.name!r}: presolve must be one of {', '.join(PRESOLVE)}, got {o['presolve']!r}")
        t0, t1 = o["ruin_t0"], o["ruin_t1"]
        real = (int, float, np.integer, np.floating)
        if not (isinstance(t0, real) and isinstance(t1, real) and not isinstance(t0, bool)
                and not isinstance(t1, bool) and 0 < t1 <= t0 < math.inf):
            raise ValueError(f"solver {self.name!r}: ruin_t0 and ruin_t1 must be numbers with 0 < ruin_t1 <= ruin_t0, "
                             f"got {t0!r} and {t1!r}")
        q = o["ruin_q"]
        if not (isinstance(q, (tuple, list)) and len(q) == 2
                and all(isinstance(x, (int, np.integer)) and not isinstance(x, bool) for x in q) and 1 <= q[0] <= q[1]):
            raise ValueError(f"solver {self.name!r}: ruin_q must be two integers 1 <= q_min <= q_max, got {q!r}")
        share = o["ruin_share"]
        if not (isinstance(share, real) and not isinstance(share, bool) and 0 < share <= 1):
            raise ValueError(f"solver {self.name!r}: ruin_share must be a number in (0, 1], got {share!r}")
        check_actions_option(self)

    @classmethod
    def warmup(cls) -> None:
        warmup_kernels()  # the compiled pool bounds of the oracle pricer
        _ruin.warmup()
        z = np.zeros(1, dtype=np.int64)  # the table pricer's kernels, both lookups
        for dense in (True, False):
            look = (np.zeros((1, 2)), dense, np.array([0, 1], dtype=np.int32), np.array([0, 1], dtype=np.int64),
                    np.array([0, 1], dtype=np.int64))
            _table_price(z, z, np.ones(1, dtype=np.int64), np.zeros(1), *look, 1, 1, np.zeros(1), z.copy(), z.copy())
            _table_descend(z, z, np.ones(1, dtype=np.int64), np.zeros(1), np.zeros(1), z.copy(), z.copy(), *look, 1, 1,
                           GAIN_TOL, 1, 1, z.copy(), z.copy(), np.zeros(1), np.zeros(1))

    def skip(self, problem):
        reason = actions_skip(self, problem)
        if reason is not None:
            return reason
        if actions_mode(self, problem) == "table" and problem.n_sensors > TABLE_MAX_SENSORS:
            return (f"coalition-br in table mode handles at most {TABLE_MAX_SENSORS} sensors (64-bit sensor "
                    f"sets), got {problem.n_sensors}; use actions=oracle")
        p = self.options["presolve"]
        if p in ("bounds", "ruin") and problem.oracle is None:
            return f"coalition-br with presolve={p} needs the route oracle (segment bounds), which this problem has not"
        return None

    def nearest_kicks(self) -> int:
        """Kicks of the run from the nearest-robot start: option ``nearest_kicks``, default ``kicks``."""
        k = self.options["nearest_kicks"]
        return int(self.options["kicks"]) if k is None else int(k)

    def presolve_used(self, mode: str) -> bool:
        """Whether the bound presolve runs: ``presolve = "bounds"``, or ``"auto"`` in oracle mode."""
        p = self.options["presolve"]
        return p == "bounds" or (p == "auto" and mode == "oracle")

    def ruin(self, problem, deadline):
        """The ``presolve = "ruin"`` stage, ``start, rng -> (sets, counters)`` (module docstring), or ``None``."""
        o = self.options
        if o["presolve"] != "ruin":
            return None
        D, H = shared_set_costs(problem.oracle).pair_bounds()
        steps = int(o["ruin_steps"]) * problem.n_sensors
        share = float(o["ruin_share"])

        def stage(start, rng):
            # at most a share of the time left: the exact descent needs the rest
            left = deadline.remaining()
            clock = Deadline(None if math.isinf(left) else share * left)
            return _ruin.ruin_and_recreate(D, H, problem.m_max, start, rng, steps, t0=float(o["ruin_t0"]),
                                           t1=float(o["ruin_t1"]), qmin=int(o["ruin_q"][0]),
                                           qmax=int(o["ruin_q"][1]), chains=int(o["ruin_chains"]),
                                           deadline=clock)

        return stage

    def solve(self, problem, *, seed: int, budget: Budget):
        o = self.options
        reason = self.skip(problem)
        if reason is not None:
            return make_solution(self, problem, "skipped", None, info={"reason": reason})
        mode = actions_mode(self, problem)
        N, M, K = problem.n_robots, problem.n_sensors, problem.m_max
        max_moves = int(budget.max_iter or o["max_iter"]) * N
        rng = np.random.default_rng(seed)
        deadline = Deadline(budget.time_limit_s)
        with Stopwatch() as sw:
            pricer = _TablePricer(problem) if mode == "table" else _OraclePricer(problem)
            pricer.deadline = deadline
            presolve = None
            if self.presolve_used(mode):
                presolve = pricer if mode == "oracle" else _OraclePricer(problem)
            ruin = self.ruin(problem, deadline)
            I, J = neighbour_pairs(problem, int(o["neighbours"]))
            layout = _pair_layout(I, J, N)
            build_s = sw.elapsed()
            # start "nearest": one run more, first, from the nearest-robot sets, with a generator of its
            # own (spawned: the random restarts draw exactly what they drew without it)
            first = nearest_sets(problem) if o["start"] == "nearest" else None
            extra = int(first is not None)
            # spawned children do not move rng's stream; the first is the same as spawn(1)'s
            first_rng, more_rng = rng.spawn(2)

            restarts = int(o["restarts"])
            keep = o["keep_kicking"] == "auto" and deadline.limit_s is not None
            kept = []

            def one_run(k):
                if k < extra:
                    run = _Run(pricer, I, J, N, M, K, first_rng, max_moves, self.nearest_kicks(),
                               int(o["kick_robots"]), deadline, presolve, start=first, ruin=ruin, layout=layout)
                    if keep:
                        run.extend = _projection(restarts, deadline, kept)
                    return run.result()
                return _Run(pricer, I, J, N, M, K, np.random.default_rng(rng.integers(2**63)), max_moves,
                            int(o["kicks"]), int(o["kick_robots"]), deadline, presolve, ruin=ruin,
                            layout=layout).result()

            def better(new, old):
                return new["energy"] < old["energy"] - 1e-12

            def go_on(runs, times):
                """After random restart ``len(runs) - extra``: kick the best plan instead of the restarts left?"""
                left = restarts + extra - len(runs)
                if not keep or kept or len(runs) <= extra or left <= 0:
                    return None
                if left * float(np.mean(times[extra:])) <= deadline.remaining():
                    return None
                kept.append(True)
                best = min(runs, key=lambda r: r["energy"])
                run = _Run(pricer, I, J, N, M, K, more_rng, max_moves, 0, int(o["kick_robots"]), deadline,
                           None, start=pricer.to_sets(best["sets"]), layout=layout)
                run.extend = lambda: True  # the clock ends it
                return run.result

            best, runs = best_of_runs(restarts + extra, one_run, better, deadline, then=go_on)
        sets = pricer.to_sets(best["sets"])
        info = {"restarts_run": len(runs), "moves": best["moves"], "presolve_moves": best["presolve_moves"],
                "presolve": presolve is not None or ruin is not None, "kicks_run": best["kicks"],
                "kicks_accepted": best["accepted"], "utility": "marginal", "actions": mode,
                "start": "nearest" if first is not None else "random",
                "kept_kicking": bool(kept), "pairs": int(len(I)), **best["ruin"]}
        # the penalty only serves the Nash check (sensor_cost_scale plans every single-sensor tour: 0.5 s
        # of a cold 50 x 200 oracle, after the deadline), so it is computed only where the check runs
        if mode == "table":
            actions = pricer.tours(best["sets"])
            from mes_bench.game import Game

            penalty = float(o["penalty"]) * sensor_cost_scale(problem)
            info["nash"] = Game(problem, "marginal", penalty=penalty).is_nash(actions)
            plan = {"actions": actions}
        else:
            tours = pricer.orders(sets)
            # exact through best_routes, whose labelling plans many segments at scale: checked where
            # a table could exist, else None (not checked)
            info["nash"] = pricer.is_nash(sets, float(o["penalty"]) * sensor_cost_scale(problem)) \
                if M <= TABLE_MAX_SENSORS and not deadline.expired() else None
            info.update(pricer.stats())
            plan = {"tours": tours}
        trace = np.array(best["trace"])
        return make_solution(self, problem, best["status"], **plan, iterations=len(trace),
                             converged_at=best["converged_at"], trace_energy=trace,
                             trace_acceptable=np.ones(len(trace), dtype=bool),
                             build_s=build_s, solve_s=sw.s - build_s, info=info)


class _Run:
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
                 start=None, ruin=None, layout=None):
        self.pricer, self.I, self.J, self.N, self.M, self.K = pricer, I, J, N, M, K
        self.start = start
        self.rng, self.max_moves, self.kicks, self.kick_robots = rng, max_moves, kicks, kick_robots
        self.deadline, self.presolve, self.ruin = deadline, presolve, ruin
        self.ruin_info: dict = {}
        self.partners, self.incidence = layout if layout is not None else _pair_layout(I, J, N)
        self.moves = 0
        self.presolve_moves = 0
        self.trace: list[float] = []
        self.status = "converged"
        #: called once the run's ``kicks`` are spent: True to kick once more (``keep_kicking``)
        self.extend = None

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
            ps.level = "bounds"
            rep = ps.from_sets(start)
            cost = ps.costs(rep, robots)
            state = self._descend(ps, rep, cost, *ps.price(self.I, self.J, rep, cost), record=False)
            start = ps.to_sets(state[0])
            ps.level = "exact"
        sets = pricer.from_sets(start)
        cost = pricer.costs(sets, robots)
        try:
            state = (sets, cost, *pricer.price(self.I, self.J, sets, cost)) if self.status == "converged" else None
            if state is not None:
                state = self._descend(pricer, *state)
            else:
                state = (sets, cost)
        except _Stopped:  # moves apply in place, so (sets, cost) is the plan reached so far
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
            except _Stopped:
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

    def _descend(self, pricer, sets, cost, gain, split_a, split_b, touched=None, floor=math.inf, record=True):
        """Best-improvement pair moves until no pair improves (or a limit); updates in place."""
        I, J = self.I, self.J
        if touched is not None:  # the pairs with a robot in touched
            hit = np.flatnonzero(self.incidence[touched].any(axis=0))
            gain[hit], split_a[hit], split_b[hit] = pricer.price(I[hit], J[hit], sets, cost)
        if isinstance(pricer, _TablePricer):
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
        """:meth:`_descend` over the table, compiled (:func:`_table_descend`): the same moves in the same order.

        The clock is checked before the first move and between chunks of :data:`TABLE_CHUNK`
        moves (a chunk takes microseconds at the table's sizes); the trace is rebuilt from the
        kernel's move log with the same sums as the Python loop.
        """
        I, J = np.asarray(self.I, dtype=np.int64), np.asarray(self.J, dtype=np.int64)
        look = pricer.lookup()
        logs = [np.empty(TABLE_CHUNK, dtype=np.int64), np.empty(TABLE_CHUNK, dtype=np.int64),
                np.empty(TABLE_CHUNK), np.empty(TABLE_CHUNK)]
        moves = 0
        while len(I):
            if self._next_move(gain, cost, moves) is None:
                break
            before = cost.copy()
            n, code = _table_descend(I, J, sets, cost, gain, split_a, split_b, *look, self.K, self.M, GAIN_TOL,
                                     self.max_moves - moves, TABLE_CHUNK, *logs)
            moves += n
            if record:
                self.moves += n
                for q in range(n):
                    before[logs[0][q]], before[logs[1][q]] = logs[2][q], logs[3][q]
                    self.trace.append(min(floor, float(before.sum())))  # the run's best plan so far
            else:
                self.presolve_moves += n
            if code == 0:
                break
            if code == 1:
                self.status = "max_iter"
                break
        return sets, cost, gain, split_a, split_b


def _pair_layout(I, J, N: int):
    """Each robot's candidate partners (sorted) and the ``(N, pairs)`` incidence of robots in pairs
    (computed once per solve: every run shares the pairs)."""
    partners = [np.unique(np.concatenate([J[I == r], I[J == r]])) for r in range(N)]
    incidence = np.zeros((N, len(I)), dtype=bool)
    incidence[I, np.arange(len(I))] = True
    incidence[J, np.arange(len(J))] = True
    return partners, incidence


def _projection(restarts: int, deadline: Deadline, kept: list):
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


class _Stopped(Exception):
    """The deadline passed inside a pricing call (oracle mode): the run keeps its current plan."""


def _objects(items) -> np.ndarray:
    """A 1-D object array holding ``items`` (tuples stay whole)."""
    out = np.empty(len(items), dtype=object)
    for n, x in enumerate(items):
        out[n] = x
    return out


class _OraclePricer:
    """Best re-split of robot pairs through the route oracle (sensor sets as sorted tuples).

    ``level = "exact"``: a split's cost is the sum of the two sets' exact least tour
    energies (:class:`~mes_bench.solvers._sets.SetCosts`). Every split of a pool is first
    bounded, all at once, by the heading-free pool bound (``lbp``, no planning); only splits
    whose bound is below the pair's current cost can improve, and they are examined in
    increasing order of that bound, each first against the sum of the two sets' ordering
    bounds (``lbd``) and then exactly, until the next bound exceeds the best split found.
    The result is the exact best split, the same (bit for bit, ties included: the first
    cheapest in the order of :class:`_TablePricer`) as over the pruned table.

    ``level = "bounds"``: the split's cost is its ``lbp`` (the presolve phase; nothing planned).
    """

    def __init__(self, problem: Problem, costs: SetCosts | None = None):
        self.problem = problem
        self.K, self.M, self.N = problem.m_max, problem.n_sensors, problem.n_robots
        self.costs_ = costs or shared_set_costs(problem.oracle)
        self.level = "exact"
        self.deadline = None  # set by the solve: checked between rounds of exact pricing
        self._start = dict(self.costs_.counters)  # the shared memo's counters: this solve's share only
        self._pair_memo: dict = {}
        self.counters = {"pairs_memo": 0, "pairs_priced": 0, "splits_bounded": 0, "splits_candidate": 0, "splits_checked": 0,
                         "splits_priced": 0}

    def from_sets(self, sets) -> np.ndarray:
        return _objects([tuple(sorted(int(s) for s in t)) for t in sets])

    def to_sets(self, rep) -> list[tuple[int, ...]]:
        return [tuple(t) for t in rep]

    def costs(self, sets, robots) -> np.ndarray:
        keys = [(int(r), t) for r, t in zip(robots, sets)]
        if self.level == "exact":
            return self.costs_.energy(keys)
        out = np.zeros(len(keys))
        by_p: dict[int, list[int]] = {}
        for n, (_, t) in enumerate(keys):
            by_p.setdefault(len(t), []).append(n)
        for p, rows in by_p.items():
            if p == 0:
                continue
            pools = np.array([keys[n][1] for n in rows], dtype=np.int64)
            lb = self.costs_.pool_bounds(pools, np.array([keys[n][0] for n in rows]))
            out[rows] = lb[:, -1]
        return out

    def orders(self, sets) -> list[tuple[int, ...]]:
        return [self.costs_.order((r, t)) for r, t in enumerate(sets)]

    def is_nash(self, sets, penalty: float) -> bool:
        """No robot gains more than ``1e-9`` (relative) by a lone deviation under the marginal utility.

        Robot ``i``'s best deviation is its best route under prizes ``+C`` on its own sensors
        (nobody else visits them) and ``-C`` on the others' (exactly one other robot does):
        :meth:`~mes_bench.routes.RouteOracle.best_routes`, exact.
        """
        N, M = self.N, self.M
        prizes = np.full((N, M), -float(penalty))
        for r, t in enumerate(sets):
            prizes[r, list(t)] = float(penalty)
        own = self.costs_.energy([(r, t) for r, t in enumerate(sets)])
        u = np.array([penalty * len(t) for t in sets]) - own
        best = self.problem.oracle.best_routes(np.arange(N), prizes, k=1)
        top = np.array([routes[0].value for routes in best])
        return bool(np.all(top <= u + 1e-9 * np.maximum(1.0, np.abs(u))))

    def stats(self) -> dict:
        return {**self.counters, **{k: v - self._start.get(k, 0) for k, v in self.costs_.counters.items()}}

    def price(self, I, J, sets, cost):
        """Gain and best split ``(set_i, set_j)`` of each pair (see the class docstring).

        At the exact level the answer of a pair is a function of its two robots and their
        two sets alone (``cost`` holds their exact energies), so it is memoised by
        ``(i, j, set_i, set_j)`` for the whole solve: restarts and kicks revisit pair states.
        """
        if self.level != "exact":
            return self._price(I, J, sets, cost)
        n = len(I)
        keys = [(int(i), int(j), sets[i], sets[j]) for i, j in zip(I, J)]
        memo = self._pair_memo
        miss = np.array([k for k in range(n) if keys[k] not in memo], dtype=np.int64)
        self.counters["pairs_memo"] += n - len(miss)
        if len(miss):
            g, a, b = self._price(np.asarray(I)[miss], np.asarray(J)[miss], sets, cost)
            for q, k in enumerate(miss.tolist()):
                memo[keys[k]] = (float(g[q]), a[q], b[q])
        gain = np.array([memo[key][0] for key in keys]) if n else np.zeros(0)
        return gain, _objects([memo[key][1] for key in keys]), _objects([memo[key][2] for key in keys])

    def _price(self, I, J, sets, cost):
        n = len(I)
        gain = np.zeros(n)
        split_a, split_b = _objects(list(sets[I])), _objects(list(sets[J]))
        if n == 0:
            return gain, split_a, split_b
        self.counters["pairs_priced"] += n
        pools = [tuple(sorted(sets[i] + sets[j])) for i, j in zip(I, J)]
        by_p: dict[int, list[int]] = {}
        for k, pool in enumerate(pools):
            by_p.setdefault(len(pool), []).append(k)
        work = []  # exact level: (k, candidate masks by bound, their bounds)
        for p, rows in by_p.items():
            if p == 0:
                continue
            rows = np.array(rows)
            P = np.array([pools[k] for k in rows], dtype=np.int64)
            lbi = self.costs_.pool_bounds(P, I[rows])
            lbj = self.costs_.pool_bounds(P, J[rows])
            pop, _ = _pool_layout(p, self.K)
            full = (1 << p) - 1
            masks = np.flatnonzero((pop <= self.K) & (p - pop <= self.K))
            tot = lbi[:, masks] + lbj[:, full ^ masks]                     # (B, splits)
            self.counters["splits_bounded"] += tot.size
            if self.level == "bounds":
                best = np.argmin(tot, axis=1)
                c = tot[np.arange(len(rows)), best]
                gain[rows] = cost[I[rows]] + cost[J[rows]] - c
                for b, k in enumerate(rows):
                    m = int(masks[best[b]])
                    split_a[k] = tuple(s for t, s in enumerate(pools[k]) if (m >> t) & 1)
                    split_b[k] = tuple(s for t, s in enumerate(pools[k]) if not (m >> t) & 1)
                continue
            cur = cost[I[rows]] + cost[J[rows]]
            for b, k in enumerate(rows):
                sel = np.flatnonzero(tot[b] < cur[b])
                if len(sel):
                    by = sel[np.lexsort((sel, tot[b, sel]))]
                    work.append((int(k), masks[by], tot[b, by]))
        if work:
            self._exact_splits(work, pools, I, J, cost, gain, split_a, split_b)
        return gain, split_a, split_b

    def _exact_splits(self, work, pools, I, J, cost, gain, split_a, split_b) -> None:
        """The exact best split of each pair in ``work``, in rounds of batched bounds and energies."""
        sc = self.costs_
        best_val = {k: float(cost[I[k]] + cost[J[k]]) for k, _, _ in work}
        best_mask: dict[int, int | None] = {k: None for k, _, _ in work}
        pos = {k: 0 for k, _, _ in work}
        self.counters["splits_candidate"] += sum(len(m) for _, m, _ in work)

        def sides(k, m):
            pool = pools[k]
            a = tuple(s for t, s in enumerate(pool) if (m >> t) & 1)
            b = tuple(s for t, s in enumerate(pool) if not (m >> t) & 1)
            return (int(I[k]), a), (int(J[k]), b)

        open_ = list(work)
        chunk = 1
        while open_:
            if self.deadline is not None and self.deadline.expired():
                raise _Stopped  # a cold oracle plans segments here: the clock is checked per round
            batch = []  # (k, mask, key_a, key_b)
            for k, masks, tots in open_:
                start = pos[k]
                stop = min(len(masks), start + chunk)
                for q in range(start, stop):
                    if tots[q] > best_val[k]:
                        stop = q
                        break
                    batch.append((k, int(masks[q]), *sides(k, int(masks[q]))))
                pos[k] = stop
            if batch:
                keys = [x for _, _, ka, kb in batch for x in (ka, kb)]
                lbd = sc.ordering_bound(keys).reshape(-1, 2).sum(axis=1)
                self.counters["splits_checked"] += len(batch)
                need = [x for q, (k, _, ka, kb) in enumerate(batch) if lbd[q] <= best_val[k]
                        for x in (ka, kb)]
                # a cold oracle plans segments here: in slices, the clock checked between them
                for at in range(0, len(need), ENERGY_SLICE):
                    if at and self.deadline is not None and self.deadline.expired():
                        raise _Stopped
                    sc.energy(need[at:at + ENERGY_SLICE])
                for q, (k, m, ka, kb) in enumerate(batch):
                    if lbd[q] > best_val[k]:
                        continue
                    e = sc.energy([ka, kb])
                    self.counters["splits_priced"] += 1
                    val = float(e[0] + e[1])
                    bm = best_mask[k]
                    if val < best_val[k] or (val == best_val[k] and bm is not None and m < bm):
                        best_val[k], best_mask[k] = val, m
            still = []
            for item in open_:
                k, masks, tots = item
                if pos[k] < len(masks) and tots[pos[k]] <= best_val[k]:
                    still.append(item)
            open_ = still
            chunk *= 2
        for k, _, _ in work:
            m = best_mask[k]
            if m is None:
                continue
            (_, a), (_, b) = sides(k, m)
            gain[k] = float(cost[I[k]] + cost[J[k]]) - best_val[k]
            split_a[k], split_b[k] = a, b
