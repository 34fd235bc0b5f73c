"""Best routes under node prizes: exact labelling with dominance and bound-based pruning.

The problem, for robot ``i`` with prizes ``p`` (any sign), forbidden sensors ``F`` and
required sensors ``Q``: over the elementary routes ``home -> s_1 -> ... -> s_j -> home``,
``0 <= j <= cap`` (``cap = min(m_max, max_len)``), ``s`` not in ``F``, ``Q`` within
``{s_1..s_j}``, maximise::

    value = sum of p[s_t] - energy,   energy = sum of the j + 1 segment energies

and return the ``k`` best with value ``>= min_value``. The empty route (value 0) is a
candidate when ``Q`` is empty.

Labels
------
A label is a prefix ``s_1..s_j`` with its prize sum and the energy of its *determined*
segments: a segment's energy depends on three consecutive nodes, so after ``s_j`` the
segments ``1..j-1`` are known and the segment into ``s_j`` is pending until the next node
(or home) is chosen. Equivalently a label sits on the arc-state ``(s_{j-1} -> s_j)``.
Labels are extended level by level (all labels of ``j`` sensors at once, vectorised):
at each level every label is *closed* (the route ends: ``E(s_{j-1}, s_j, H) +
E(s_j, H, none)``) and *extended* by every admissible next sensor ``n``
(``E(s_{j-1}, s_j, n)``).

Dominance. Two labels of the same robot with the same visited set and the same last two
nodes have the same completions, with the same energies; so only the best ``k`` of
them (by value, then by the tie rule below) can lead to one of the ``k`` best routes.
Their first ``j - 2`` sensors may come in any order, so this merges labels from
``j = 4`` on.

Pruning. ``tau`` is the ``k``-th best value among the routes closed so far (at least
``min_value``); a label or candidate whose **upper bound** on any route through it is
below ``tau`` cannot enter the answer and is dropped. The bounds use admissible lower
bounds on segment energies (:mod:`mes_bench.routes.bounds`):

* the completion bound ``g_r(b | a)``: the best value of the rest of a route standing at
  ``b`` (arrived from ``a``) with at most ``r`` more sensors, relaxed to *non-elementary*
  walks that never return at once to the node they came from (2-cycle elimination),
  priced with the heading-free pair bounds ``P`` (:func:`pair_bounds`: a segment's includes
  the stop at the sensor it arrives at, v2): a backward dynamic programme over
  ``(node, remaining capacity)``, ``O(cap M^2)`` per call::

      g_0(b | a) = -P(b, home)
      g_r(b | a) = max(-P(b, home),  max over n != a of  p[n] - P(b, n) + g_{r-1}(n | b))

  (kept as the best and second-best successor per node, so excluding ``n = a`` is
  exact). Forbidden sensors are left out; required ones are not enforced (a
  relaxation).
* a label ``(a -> b)`` with prize sum ``psum`` and determined energy ``e`` is kept if
  ``psum - e - P(a, b) + g_r(b | a) >= tau``;
* a candidate extension by ``n``, before planning its segment ``(a, b, n)``: first with
  the pair bound ``P(a, b)``, then with the heading-aware segment bound ``SB(a, b, n)``;
  only survivors are planned, and the new label is kept if its bound with the *exact*
  energy still reaches ``tau``;
* a closing is planned only if ``psum - e - SB(a, b, H) - P(b, H) >= tau``.

Every pruned route has value ``< tau`` and ``tau`` only grows, so the answer is exact.
Required sensors prune a label that cannot visit the missing ones within its remaining
capacity, and a route closes only once all are visited.

Battery budgets (v2 ``battery_j``). Energy is a resource: a route whose energy exceeds its
robot's budget is not a route, so it never enters the pool (nor sets ``tau``), and a label
whose determined energy plus an admissible bound on the rest already exceeds it is dropped.
The rest of a route standing at ``(a -> b)`` costs at least ``P(a, b)`` with the stop at
``b`` (the pending segment) plus ``P(b, home)``: any walk from ``b`` home is at least the
straight leg, since ``E_line`` is monotone and subadditive (:mod:`mes_bench.routes.budgets`).
Candidates and closings are dropped the same way before they are planned. The value bound,
which knows no budget, is tightened by Lagrangian relaxation: for ``lambda >= 0`` every route
within budget ``B`` has ``value <= sum p - E + lambda (B - E)``, so a label is also dropped when
``psum - (1 + lambda)(e + P(a, b)) + (1 + lambda) g'(b | a) + lambda B < tau``, ``g'`` the
completion bound under the prizes ``p / (1 + lambda)`` (one per multiplier in :data:`LAGRANGE`;
without it, labels whose prizes lie beyond their budget all survive to the budget test). Dominance stays
exact: two labels it compares have the same prizes and the same completions, so the one of
higher value has the lower energy and is within budget whenever the other is.

Seeds. Level by level, ``tau`` would stay weak until the longest routes close (with
large prizes, the best routes are the longest). So before the search a beam over the
same labels, with every energy replaced by its bound (nothing planned), proposes
``k + 2`` promising routes per robot; they are priced exactly first and enter the pool
as real routes, so ``tau`` is a true ``k``-th best value from the first level on (the
search finds them again; the pool keeps each route once).

Planner batches. The seeds' segments are one batch; then each level plans its
surviving extensions in one batch, together with the closing segments of the labels
they create (when the closing bound passes), so that a level's closings need no
batch of their own and raise ``tau`` before that level's extensions are planned. The
level-1 closings join the first extension batch. A call makes ``cap`` batches (2 when ``cap`` is 1).

Ties: routes are sorted by value descending, then by length ascending, then by the
sequence of sensor indices lexicographically ascending (dominance keeps labels in
the same order); routes whose values differ only by round-off (``~1e-12`` relative)
may come in either order.

Size. The labels of level ``j`` are at most ``M! / (M - j)!`` before dominance and
pruning (dominance divides level ``j`` by up to ``(j - 2)!``); how many the bounds leave
depends on how many routes come close to ``tau``: few with prizes like LP duals (most
routes worth less than the threshold) or with a strong seed, many when a large share of
the routes are worth nearly the same. Each label costs about 100 bytes; a level holding
more than ``max_labels`` labels or candidate extensions raises :class:`LabelLimitError`
rather than exhausting memory.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from mes_bench.errors import TooLargeError
from mes_bench.tours import home_code, none_code

#: Default cap on the labels (or candidate extensions) of one level.
MAX_LABELS = 2_000_000
#: Candidate matrix entries evaluated at once (labels x sensors).
_CHUNK = 1 << 21
#: Seed beam (:func:`_seeds`): labels kept per robot and level, extensions per label.
BEAM_WIDTH, BEAM_FAN = 32, 4
#: Seed routes priced per robot beyond the ``k`` wanted.
SEED_EXTRA = 2
#: Battery budgets: the multipliers of the budget's Lagrangian bounds on a label (module docstring).
LAGRANGE = (0.5, 2.0)


class LabelLimitError(TooLargeError):
    """The label search of :meth:`~mes_bench.routes.RouteOracle.best_routes` outgrew ``max_labels``."""


class PricingTimeout(TimeoutError):
    """The deadline given to :meth:`~mes_bench.routes.RouteOracle.best_routes` expired: in its bounds, its
    seeding beam, between two levels or between two planner chunks."""


@dataclass(frozen=True)
class Route:
    """One robot's route and its worth under the prizes it was priced with.

    Attributes
    ----------
    robot
        Robot index.
    seq
        Sensor indices in visiting order (empty for the empty route).
    energy_j
        Tour energy, J (the sum of its segment energies, as the action table adds them).
    value
        Sum of the prizes of ``seq`` minus ``energy_j``.
    """

    robot: int
    seq: tuple[int, ...]
    energy_j: float
    value: float


def _eps(tau: np.ndarray) -> np.ndarray:
    """Pruning threshold ``tau - eps``: a margin of 1e-9 relative against round-off."""
    with np.errstate(invalid="ignore"):
        return np.where(np.isfinite(tau), tau - 1e-9 * np.maximum(1.0, np.abs(tau)), -np.inf)


def completion_bounds(prizes: np.ndarray, allowed: np.ndarray, p_ss: np.ndarray, p_home: np.ndarray,
                      cap: int, deadline=None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Backward 2-cycle-free completion bounds (module docstring).

    Parameters
    ----------
    prizes, allowed
        ``(R, M)`` prizes and allowed (not forbidden) sensors of each priced robot.
    p_ss, p_home
        ``(M, M)`` and ``(R, M)`` pair bounds (``p_ss`` with an infinite diagonal).
    cap
        Most sensors on a route.
    deadline
        Checked between chunks of robots (:class:`PricingTimeout`): at 334 x 1000 the bounds alone
        took 1.4 s, with nothing planned.

    Returns
    -------
    f1, s1, f2
        ``(cap, R, M)``: for ``r`` sensors still allowed after ``b``, the best completion
        value from ``b``, its first successor (``-1``: go home) and the best completion
        whose first successor differs from ``s1``.
    """
    R, M = prizes.shape
    f1 = np.empty((max(cap, 1), R, M))
    s1 = np.full((max(cap, 1), R, M), -1, dtype=np.int64)
    f2 = np.full((max(cap, 1), R, M), -np.inf)
    stop = -p_home
    f1[0] = stop
    if cap <= 1:
        return f1, s1, f2
    chunk = max(1, (1 << 14) // (M * M))
    for lo in range(0, R, chunk):
        if deadline is not None and deadline.expired():
            raise PricingTimeout("best_routes: the deadline expired in the completion bounds")
        sl = slice(lo, lo + chunk)
        W = np.where(allowed[sl, None, :], prizes[sl, None, :] - p_ss[None, :, :], -np.inf)  # (R', b, n)
        rr, nn = np.meshgrid(np.arange(W.shape[0]), np.arange(M), indexing="ij")
        st = stop[sl]
        for r in range(1, cap):
            # G[., b, n] = W[., b, n] + g_{r-1}(n | b): f1 unless n's best successor is b itself
            G = W + f1[r - 1, sl][:, None, :]
            back = s1[r - 1, sl] >= 0
            i, n = rr[back], nn[back]
            G[i, s1[r - 1, sl][back], n] = W[i, s1[r - 1, sl][back], n] + f2[r - 1, sl][back]
            best_n = np.argmax(G, axis=2)
            best = np.take_along_axis(G, best_n[..., None], axis=2)[..., 0]
            np.put_along_axis(G, best_n[..., None], -np.inf, axis=2)
            second = G.max(axis=2)
            go = best > st
            f1[r, sl] = np.where(go, best, st)
            s1[r, sl] = np.where(go, best_n, -1)
            f2[r, sl] = np.where(go, np.maximum(second, st), best)
    return f1, s1, f2


def pair_bounds(oracle, robots: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The heading-free pair bounds as the labelling uses them: ``(into, out, back)``.

    ``into[a, b]`` (``(M, M)``) bounds a segment from sensor ``a`` to sensor ``b`` with the stop
    at ``b`` (v2 dwell), ``out[i, b]`` (``(R, M)``) one from robot ``robots[i]``'s start to ``b``
    with the stop at ``b``, ``back[i, b]`` one from ``b`` to that start (no stop at home). Without
    stops ``into`` is the oracle's sensor-to-sensor matrix and ``out`` is ``back``. Every segment's
    energy includes the stop at the sensor it arrives at, so leaving the stops out would only weaken
    the bounds; with long stops it leaves every prize looking worth its stop and nothing is pruned.
    """
    into, out_all, back_all = oracle.stop_pair_bounds()
    return into, out_all[robots], back_all[robots]


def value_bounds(oracle, robots: np.ndarray, prizes: np.ndarray, allowed: np.ndarray, cap: int) -> np.ndarray:
    """An upper bound on each robot's best route value, without labelling or planning.

    ``max(0, max_b prizes[b] - pair(home, b) + f1[cap - 1, b])`` over allowed first sensors
    ``b``, with the completion bounds ``f1`` of :func:`completion_bounds` (which relax the
    headings, elementarity beyond 2-cycles and any required sensors): every route's value is
    at most this, so it bounds what an exact pricing would return where labelling is too large.
    """
    R, M = prizes.shape
    out = np.zeros(R)
    cap_eff = min(int(cap), M)
    if R == 0 or cap_eff < 1:
        return out
    p_ss, p_out, p_back = pair_bounds(oracle, robots)
    f1, _, _ = completion_bounds(prizes, allowed, p_ss, p_back, cap_eff)
    first = np.where(allowed, prizes - p_out + f1[cap_eff - 1], -np.inf)
    return np.maximum(out, first.max(axis=1))


class _Pool:
    """The best ``k`` closed routes of each robot, in the tie order.

    ``budget``: ``(n,)`` each robot's battery budget (``None``: none). A route over it is not
    added; one within round-off of it is re-priced first by ``reprice(robot, seqs)`` (the
    tour energies the caller's plan will be judged by), so the pool agrees with them exactly.
    """

    def __init__(self, n: int, k: int, width: int, budget: np.ndarray | None = None, reprice=None):
        self.n, self.k, self.width = n, k, width
        self.budget, self.reprice = budget, reprice
        self.robot = np.zeros(0, dtype=np.int64)
        self.seq = np.zeros((0, width), dtype=np.int64)
        self.psum = np.zeros(0)
        self.energy = np.zeros(0)
        self.tau = np.full(n, -np.inf)

    def add(self, robot, seq, psum, energy) -> None:
        if len(robot) and self.budget is not None:
            lim = self.budget[robot]
            near = np.isfinite(lim) & (np.abs(energy - lim) <= 1e-9 * np.maximum(1.0, np.abs(lim)))
            if near.any():
                energy = np.array(energy, dtype=float)
                energy[near] = self.reprice(robot[near], seq[near])
            ok = energy <= lim
            robot, seq, psum, energy = robot[ok], seq[ok], psum[ok], energy[ok]
        if len(robot) == 0:
            return
        pad = np.full((len(seq), self.width), -1, dtype=np.int64)
        pad[:, :seq.shape[1]] = seq
        robot = np.concatenate([self.robot, robot])
        seq = np.concatenate([self.seq, pad])
        psum = np.concatenate([self.psum, psum])
        energy = np.concatenate([self.energy, energy])
        value = psum - energy
        length = (seq >= 0).sum(axis=1)
        order = np.lexsort(tuple(seq[:, c] for c in range(self.width - 1, -1, -1)) + (length, -value, robot))
        # a route found twice (a seed found again by the search) is kept once
        _, once = np.unique(np.column_stack([robot[order], seq[order]]), axis=0, return_index=True)
        order = order[np.sort(once)]
        robot = robot[order]
        first = np.r_[0, np.flatnonzero(robot[1:] != robot[:-1]) + 1]
        rank = np.arange(len(robot)) - np.repeat(first, np.diff(np.r_[first, len(robot)]))
        keep = order[rank < self.k]
        self.robot, self.seq, self.psum, self.energy = robot[rank < self.k], seq[keep], psum[keep], energy[keep]
        value = self.psum - self.energy
        full = np.bincount(self.robot, minlength=self.n) >= self.k
        self.tau = np.full(self.n, -np.inf)
        last = np.r_[np.flatnonzero(self.robot[1:] != self.robot[:-1]), len(self.robot) - 1]
        self.tau[self.robot[last]] = np.where(full[self.robot[last]], value[last], -np.inf)


class Cuts:
    """Subset-row cuts on sensor triples and their duals, as pricing sees them.

    The master's cut ``sum_p floor(|p & S| / 2) x_p <= 1`` over a triple ``S`` has a dual
    ``sigma_S <= 0``; a route visiting at least two sensors of ``S`` loses ``|sigma_S|`` of its
    value. The penalty depends on the visited set alone, so two labels that dominance compares
    (same robot, same visited set, same last two nodes) carry the same penalty and dominance
    stays exact; and since penalties only lower values, every upper bound of the search (the
    completion bounds, the pair and segment bounds) stays valid without them. A label pays a
    cut's penalty when it takes the second sensor of the triple (:meth:`delta`); closed routes
    are valued whole (:meth:`penalty`).
    """

    def __init__(self, members, duals, n_sensors: int):
        members = np.asarray(members, dtype=np.int64).reshape(-1, 3)
        duals = np.asarray(duals, dtype=float).reshape(-1)
        if len(members) != len(duals):
            raise ValueError(f"cuts: {len(members)} triples but {len(duals)} duals")
        if not np.all(np.isfinite(duals)) or np.any(duals > 0):
            raise ValueError("cuts: the duals of subset-row cuts must be finite and <= 0")
        if len(members) and (members.min() < 0 or members.max() >= n_sensors
                             or np.any(np.diff(np.sort(members, axis=1), axis=1) == 0)):
            raise ValueError(f"cuts: each cut is three distinct sensor indices in [0, {n_sensors})")
        keep = duals < 0  # a cut of dual 0 changes no value
        self.members, self.duals, self.M = members[keep], duals[keep], int(n_sensors)
        C, M = len(self.members), self.M
        self.incidence = np.zeros((M + 1, C), dtype=np.int8)  # row M: the padding
        for j in range(3):
            self.incidence[self.members[:, j], np.arange(C)] = 1
        per_node = self.incidence[:M].sum(axis=1)
        D = int(per_node.max()) if C else 0
        self.node_cuts = np.full((M, D), -1, dtype=np.int64)
        self.others = np.full((M, D, 2), M, dtype=np.int64)
        fill = np.zeros(M, dtype=np.int64)
        for c, trio in enumerate(self.members):
            for j, n in enumerate(trio):
                self.node_cuts[n, fill[n]] = c
                self.others[n, fill[n]] = np.delete(trio, j)
                fill[n] += 1

    def __len__(self) -> int:
        return len(self.members)

    def penalty(self, seqs: np.ndarray) -> np.ndarray:
        """The cuts' penalty (``<= 0``) of each ``-1``-padded route."""
        n = len(seqs)
        out = np.zeros(n)
        if not len(self) or n == 0:
            return out
        step = max(1, _CHUNK // max(len(self) * max(seqs.shape[1], 1), 1))
        for lo in range(0, n, step):
            sq = seqs[lo:lo + step]
            counts = self.incidence[np.where(sq >= 0, sq, self.M)].sum(axis=1)
            out[lo:lo + step] = (counts >= 2) @ self.duals
        return out

    def delta(self, nodes: np.ndarray, nn: np.ndarray) -> np.ndarray:
        """The penalty a label visiting ``nodes`` pays when it goes on to ``nn``."""
        out = np.zeros(len(nn))
        if not len(self) or len(nn) == 0:
            return out
        for d in range(self.node_cuts.shape[1]):
            c = self.node_cuts[nn, d]
            live = c >= 0
            if not live.any():
                continue
            o = self.others[nn, d]
            seen = (nodes == o[:, :1]).any(axis=1).astype(np.int8) + (nodes == o[:, 1:]).any(axis=1)
            out += np.where(live & (seen == 1), self.duals[np.maximum(c, 0)], 0.0)
        return out


def _within(ok, lower, limit, st):
    """``ok`` less the entries whose energy ``lower`` bound exceeds ``limit`` (battery budgets), counting those
    it drops in ``st["pruned_budget"]``."""
    over = lower > limit
    st["pruned_budget"] += int((ok & over).sum())
    return ok & ~over


def _dominance(rob, nodes, psum, e, k):
    """Keep the best ``k`` labels per (robot, visited set, last two nodes) (module docstring)."""
    n, L = nodes.shape
    if L < 4 or n == 0:
        return np.arange(n)
    prefix = np.sort(nodes[:, :L - 2], axis=1)
    key = np.concatenate([prefix, nodes[:, L - 2:]], axis=1)
    order = np.lexsort(tuple(nodes[:, c] for c in range(L - 1, -1, -1)) + (-(psum - e),)
                       + tuple(key[:, c] for c in range(L - 1, -1, -1)) + (rob,))
    ks = key[order]
    rs = rob[order]
    new = np.r_[True, np.any(ks[1:] != ks[:-1], axis=1) | (rs[1:] != rs[:-1])]
    first = np.flatnonzero(new)
    rank = np.arange(n) - np.repeat(first, np.diff(np.r_[first, n]))
    return np.sort(order[rank < k])


def best_routes(oracle, robots: np.ndarray, prizes: np.ndarray, allowed: np.ndarray, required: np.ndarray,
                k: int, cap: int, min_value: np.ndarray, max_labels: int = MAX_LABELS, deadline=None,
                hints=None, cuts: Cuts | None = None):
    """The ``k`` best routes of each robot (module docstring); arguments already validated.

    Parameters
    ----------
    oracle
        The :class:`~mes_bench.routes.RouteOracle`.
    robots
        ``(R,)`` robot indices priced together (one planner batch per level for all).
    prizes, allowed, required
        ``(R, M)`` float prizes and boolean masks.
    k, cap
        Routes wanted per robot, most sensors per route.
    min_value
        ``(R,)`` least value of a returned route.
    hints
        ``(robot positions (h,), sequences (h, m))``, ``-1``-padded: real routes the caller
        expects to be good (column generation: its best columns under the new prizes). Those
        that respect ``allowed``, ``required`` and ``cap`` join the planning-free beam's seeds
        (they are priced exactly, so ``tau`` stays a true k-th best value).

    Returns
    -------
    routes
        One list of :class:`Route` per robot, best first.
    stats
        Counters of this search.
    """
    t0 = time.perf_counter()
    R, M = prizes.shape
    H, NONE = home_code(M), none_code(M)
    planned0, plan_s0 = oracle._planned, oracle._planning_s
    st = {"levels": 0, "labels": 0, "labels_pruned": 0, "labels_dominated": 0, "candidates": 0,
          "pruned_pair_bound": 0, "pruned_segment_bound": 0, "pruned_exact": 0, "closings": 0,
          "closings_pruned": 0, "closings_ahead": 0, "max_level_labels": 0}
    p_ss, p_out, p_home = pair_bounds(oracle, robots)  # p_home: the way back (module docstring)
    need = required.sum(axis=1)
    budget = oracle.batteries_j[robots]
    if np.isfinite(budget).any():  # module docstring: labels beyond it are dropped, with a margin for round-off
        slack = budget + 1e-9 * np.maximum(1.0, np.abs(budget))
        pool = _Pool(R, k, max(cap, 1), budget, lambda rb, sq: oracle._tour_energies(robots[rb], sq))
    else:
        slack = budget = None
        pool = _Pool(R, k, max(cap, 1))
    st["pruned_budget"] = 0
    empty_ok = (need == 0) & (min_value <= 0)
    pool.add(np.flatnonzero(empty_ok), np.zeros((int(empty_ok.sum()), 0), dtype=np.int64),
             np.zeros(int(empty_ok.sum())), np.zeros(int(empty_ok.sum())))

    def threshold():
        return _eps(np.maximum(pool.tau, min_value))

    cap_eff = min(cap, int(allowed.sum(axis=1).max()) if R else 0)
    if cap_eff >= 1:
        f1, s1, f2 = completion_bounds(prizes, allowed, p_ss, p_home, cap_eff, deadline)
        lagrange = []  # budgets: (lambda, its completion bounds) of the relaxed bounds (module docstring)
        if slack is not None:
            bounded = np.isfinite(budget)
            for lam in LAGRANGE:
                scaled = np.where(bounded[:, None], prizes / (1.0 + lam), prizes)
                lagrange.append((np.where(bounded, lam, 0.0),
                                 completion_bounds(scaled, allowed, p_ss, p_home, cap_eff, deadline)))
        rob, s = np.nonzero(allowed)
        nodes = s[:, None].astype(np.int64)
        psum = prizes[rob, s]
        e = np.zeros(len(rob))
        st["labels"] = st["max_level_labels"] = len(rob)
        if len(rob) > max_labels:
            raise LabelLimitError(f"best_routes: level 1 holds {len(rob):,} labels (max_labels {max_labels:,})")
        seed_rob, seed_seq = _seeds(oracle, robots, prizes, allowed, required, need, cap_eff, f1, s1, f2, p_ss,
                                    p_out, p_home, n_keep=k + SEED_EXTRA, slack=slack, deadline=deadline)
        hint_rob, hint_seq = _valid_hints(hints, allowed, required, cap_eff)
        if len(hint_rob):
            seed_rob, seed_seq = np.concatenate([seed_rob, hint_rob]), np.concatenate([seed_seq, hint_seq])
        st["seeds"] = len(seed_rob)
        if len(seed_rob):  # batch 0: the seeds, so that tau is a real value from the first level on
            pool.add(seed_rob, seed_seq, _prize_sums(prizes, seed_rob, seed_seq, cuts),
                     oracle._tour_energies(robots[seed_rob], seed_seq))
        level = 1
    else:
        rob = np.zeros(0, dtype=np.int64)
        level = cap_eff + 1
    while len(rob) and level <= cap_eff:
        if deadline is not None and deadline.expired():
            raise PricingTimeout(f"best_routes: the deadline expired before level {level}")
        st["levels"] = level
        r_rem = cap_eff - level
        b = nodes[:, -1]
        if level >= 2:
            a = nodes[:, -2]
            pend = p_ss[a, b]
        else:
            a = np.full(len(rob), H)
            pend = p_out[rob, b]
        g = np.where(s1[r_rem, rob, b] == a, f2[r_rem, rob, b], f1[r_rem, rob, b])
        missing = need[rob] - required[rob[:, None], nodes].sum(axis=1)
        thr = threshold()
        keep = (psum - e - pend + g >= thr[rob]) & (missing <= r_rem)
        for lam_r, (lf1, ls1, lf2) in lagrange:
            lam = lam_r[rob]
            gl = np.where(ls1[r_rem, rob, b] == a, lf2[r_rem, rob, b], lf1[r_rem, rob, b])
            with np.errstate(invalid="ignore"):  # robots without a budget: lambda 0, the bound above
                ub = psum - (1.0 + lam) * (e + pend) + (1.0 + lam) * gl + np.where(lam > 0, lam * budget[rob], 0.0)
            cut = keep & (ub < thr[rob])
            st["pruned_budget"] += int(cut.sum())
            keep &= ~cut
        if slack is not None:
            keep = _within(keep, e + pend + p_home[rob, b], slack[rob], st)
        st["labels_pruned"] += int((~keep).sum())
        rob, nodes, psum, e, a, b, missing, pend, g = (
            x[keep] for x in (rob, nodes, psum, e, a, b, missing, pend, g))
        if not len(rob):
            break
        gr = robots[rob]
        # closings: bound first; from level 2 on their segments were planned with the previous
        # level's batch, at level 1 they join this level's batch (or are planned alone at cap 1)
        cl = np.flatnonzero(missing == 0)
        if len(cl):
            lb_cl = e[cl] + oracle._bound(gr[cl], a[cl], b[cl], np.full(len(cl), H)) + p_home[rob[cl], b[cl]]
            ok = psum[cl] - lb_cl >= thr[rob[cl]]
            if slack is not None:
                ok = _within(ok, lb_cl, slack[rob[cl]], st)
            st["closings_pruned"] += int((~ok).sum())
            cl = cl[ok]
        nc = len(cl)
        st["closings"] += nc
        cl_req = (np.concatenate([gr[cl], gr[cl]]), np.concatenate([a[cl], b[cl]]),
                  np.concatenate([b[cl], np.full(nc, H)]), np.concatenate([np.full(nc, H), np.full(nc, NONE)]))
        deferred = level == 1 and level < cap_eff
        if nc and not deferred:
            energy = oracle._energy(*cl_req)
            pool.add(rob[cl], nodes[cl], psum[cl], (e[cl] + energy[:nc]) + energy[nc:])
            thr = threshold()
        if level == cap_eff:
            break
        # extensions: pair bound, then segment bound
        room = None if slack is None else slack[rob] - e - pend  # the energy a label may still spend
        lab, nn, G = _extensions(rob, nodes, psum - e - pend, missing, r_rem, thr, prizes, allowed, required,
                                 p_ss, f1, s1, f2, max_labels, st, room, p_home)
        sb = oracle._bound(gr[lab], a[lab], b[lab], nn)
        ok = psum[lab] - e[lab] - sb + G >= thr[rob[lab]]
        st["pruned_segment_bound"] += int((~ok).sum())
        if slack is not None:
            ok = _within(ok, e[lab] + sb + p_ss[b[lab], nn] + p_home[rob[lab], nn], slack[rob[lab]], st)
        lab, nn, G, sb = lab[ok], nn[ok], G[ok], sb[ok]
        # closings of the new labels, planned ahead in the same batch if their bound passes
        bl = b[lab]
        ahead = np.flatnonzero(missing[lab] - required[rob[lab], nn] == 0)
        if len(ahead):
            la = lab[ahead]
            lb_a = (e[la] + sb[ahead] + oracle._bound(gr[la], bl[ahead], nn[ahead], np.full(len(ahead), H))
                    + p_home[rob[la], nn[ahead]])
            ok = psum[la] + prizes[rob[la], nn[ahead]] - lb_a >= thr[rob[la]]
            if slack is not None:
                ok &= lb_a <= slack[rob[la]]
            ahead = ahead[ok]
        na = len(ahead)
        st["closings_ahead"] += na
        ra = gr[lab[ahead]]
        nd = 2 * nc if deferred else 0
        req = [np.concatenate([gr[lab], ra, ra]), np.concatenate([a[lab], bl[ahead], nn[ahead]]),
               np.concatenate([bl, nn[ahead], np.full(na, H)]), np.concatenate([nn, np.full(na, H), np.full(na, NONE)])]
        if deferred:
            req = [np.concatenate([c, x]) for c, x in zip(cl_req, req)]
        energy = oracle._energy(*req)  # the level's one planner batch
        if deferred and nc:
            pool.add(rob[cl], nodes[cl], psum[cl], (e[cl] + energy[:nc]) + energy[nc:nd])
            thr = threshold()
        e_ext = energy[nd:nd + len(lab)]
        ok = psum[lab] - e[lab] - e_ext + G >= thr[rob[lab]]
        st["pruned_exact"] += int((~ok).sum())
        lab, nn, e_ext = lab[ok], nn[ok], e_ext[ok]
        new_rob = rob[lab]
        new_nodes = np.concatenate([nodes[lab], nn[:, None]], axis=1)
        new_psum = psum[lab] + prizes[new_rob, nn]
        if cuts is not None:
            new_psum += cuts.delta(nodes[lab], nn)
        new_e = e[lab] + e_ext
        keep = _dominance(new_rob, new_nodes, new_psum, new_e, k)
        st["labels_dominated"] += len(new_rob) - len(keep)
        rob, nodes, psum, e = new_rob[keep], new_nodes[keep], new_psum[keep], new_e[keep]
        if len(rob) > max_labels:
            raise LabelLimitError(
                f"best_routes: level {level + 1} holds {len(rob):,} labels (max_labels {max_labels:,}); "
                "raise max_labels, lower max_len or price with smaller prizes")
        st["labels"] += len(rob)
        st["max_level_labels"] = max(st["max_level_labels"], len(rob))
        level += 1
    out = _finish(oracle, robots, prizes, pool, k, min_value, cuts, budget)
    st["segments_planned"] = oracle._planned - planned0
    st["planning_s"] = oracle._planning_s - plan_s0
    st["seconds"] = time.perf_counter() - t0
    return out, st


def _g_rows(rob, b, r_rem, prizes, allowed, p_ss, f1, s1, f2):
    """``G[robot, b, n] = p[n] - P(b, n) + g_{r-1}(n | b)`` for the distinct (robot, b); rows and inverse."""
    M = prizes.shape[1]
    ub, inv = np.unique(rob * M + b, return_inverse=True)
    ur, ubn = ub // M, ub % M
    rows = np.empty((len(ub), M))
    chunk = max(1, _CHUNK // M)
    for lo in range(0, len(ub), chunk):
        r_, b_ = ur[lo:lo + chunk], ubn[lo:lo + chunk]
        after = np.where(s1[r_rem - 1, r_] == b_[:, None], f2[r_rem - 1, r_], f1[r_rem - 1, r_])
        G = prizes[r_] - p_ss[b_] + after
        rows[lo:lo + chunk] = np.where(allowed[r_], G, -np.inf)
    return rows, inv.reshape(-1)


def _prize_sums(prizes, rob, seqs, cuts: Cuts | None = None):
    """Prize sums of ``-1``-padded sequences, added in visiting order (with the cuts' penalties)."""
    psum = np.zeros(len(rob))
    for c in range(seqs.shape[1]):
        s = seqs[:, c]
        psum = np.where(s >= 0, psum + prizes[rob, np.maximum(s, 0)], psum)
    if cuts is not None:
        psum += cuts.penalty(seqs)
    return psum


def _extensions(rob, nodes, base, missing, r_rem, thr, prizes, allowed, required, p_ss, f1, s1, f2,
                max_labels, st, room=None, p_home=None):
    """Candidate extensions ``(label, n)`` whose pair bound reaches the threshold, and their ``G``.

    ``room``: ``(L,)`` each label's budget left after its determined energy and its pending segment's
    bound (battery budgets); a candidate whose pair bounds on to ``n`` and home from ``n`` (``p_home``)
    exceed it is no candidate (counted in ``pruned_budget``), so it neither counts against
    ``max_labels`` nor is planned."""
    M = prizes.shape[1]
    L = len(rob)
    G_rows, inv = _g_rows(rob, nodes[:, -1], r_rem, prizes, allowed, p_ss, f1, s1, f2)
    chunk = max(1, _CHUNK // M)
    labs, ns, Gs = [], [], []
    n_cand = 0
    for lo in range(0, L, chunk):
        sl = slice(lo, lo + chunk)
        rows = G_rows[inv[sl]]
        U = base[sl, None] + rows
        np.put_along_axis(U, nodes[sl], -np.inf, axis=1)  # elementary
        ok = np.isfinite(U) & (U >= thr[rob[sl], None])
        before = st["pruned_budget"]
        if room is not None:
            ok = _within(ok, p_ss[nodes[sl, -1]] + p_home[rob[sl]], room[sl, None], st)
        tight = missing[sl] >= r_rem  # must take a required sensor now
        if tight.any():
            ok[tight] &= required[rob[sl][tight]]
        st["pruned_pair_bound"] += int(np.isfinite(U).sum() - ok.sum()) - (st["pruned_budget"] - before)
        li, ni = np.nonzero(ok)
        labs.append(li + lo)
        ns.append(ni)
        Gs.append(rows[li, ni])
        n_cand += len(li)
        if n_cand > max_labels:
            raise LabelLimitError(
                f"best_routes: more than {max_labels:,} candidate extensions at one level (max_labels); "
                "raise max_labels, lower max_len or price with smaller prizes")
    st["candidates"] += n_cand
    if not labs:
        return np.zeros(0, dtype=np.int64), np.zeros(0, dtype=np.int64), np.zeros(0)
    return np.concatenate(labs), np.concatenate(ns).astype(np.int64), np.concatenate(Gs)


def _seeds(oracle, robots, prizes, allowed, required, need, cap, f1, s1, f2, p_ss, p_out, p_home, n_keep, slack=None,
           deadline=None):
    """Promising routes found without planning, to give ``tau`` a real value from the first level.

    A beam search over the same labels, with every segment energy replaced by its
    lower bound: per level the ``width`` labels of each robot with the best upper bound,
    each extended by its ``fan`` best next sensors. Returns the ``n_keep`` routes of each
    robot with the best optimistic value, as ``(robot, seqs)``; their exact energies are
    planned with the first level's closings, and as real routes they make a valid ``tau``.
    With battery budgets (``slack``: each robot's, with its round-off margin) the beam keeps only
    labels and routes whose energy bound is within it: a seed over budget never enters the pool,
    and a beam of such seeds would leave ``tau`` at its floor. ``deadline`` is checked before each level
    (:class:`PricingTimeout`).
    """
    M = prizes.shape[1]
    H = M
    width, fan = BEAM_WIDTH, BEAM_FAN
    rob, s = np.nonzero(allowed)
    nodes = s[:, None].astype(np.int64)
    psum = prizes[rob, s]
    lb = np.zeros(len(rob))
    found = []  # (robot, nodes padded, optimistic value)
    for level in range(1, cap + 1):
        if not len(rob):
            break
        if deadline is not None and deadline.expired():
            raise PricingTimeout(f"best_routes: the deadline expired in the seeding beam, level {level}")
        r_rem = cap - level
        b = nodes[:, -1]
        a = nodes[:, -2] if level >= 2 else np.full(len(rob), H)
        pend = p_ss[a, b] if level >= 2 else p_out[rob, b]
        g = np.where(s1[r_rem, rob, b] == a, f2[r_rem, rob, b], f1[r_rem, rob, b])
        missing = need[rob] - required[rob[:, None], nodes].sum(axis=1)
        U = np.where(missing <= r_rem, psum - lb - pend + g, -np.inf)
        if slack is not None:
            U = np.where(lb + pend + p_home[rob, b] <= slack[rob], U, -np.inf)
        order = np.lexsort((-U, rob))
        first = np.r_[0, np.flatnonzero(rob[order][1:] != rob[order][:-1]) + 1]
        rank = np.arange(len(order)) - np.repeat(first, np.diff(np.r_[first, len(order)]))
        keep = order[(rank < width) & np.isfinite(U[order])]
        rob, nodes, psum, lb, a, b, missing, pend = (x[keep] for x in (rob, nodes, psum, lb, a, b, missing, pend))
        if not len(rob):
            break
        gr = robots[rob]
        cl = np.flatnonzero(missing == 0)
        if len(cl):
            energy = lb[cl] + oracle._bound(gr[cl], a[cl], b[cl], np.full(len(cl), H)) + p_home[rob[cl], b[cl]]
            val = psum[cl] - energy
            if slack is not None:
                val = np.where(energy <= slack[rob[cl]], val, -np.inf)
            pad = np.full((len(cl), cap), -1, dtype=np.int64)
            pad[:, :level] = nodes[cl]
            ok = np.isfinite(val)
            found.append((rob[cl][ok], pad[ok], val[ok]))
        if level == cap:
            break
        rows, inv = _g_rows(rob, b, r_rem, prizes, allowed, p_ss, f1, s1, f2)
        U = (psum - lb - pend)[:, None] + rows[inv]
        np.put_along_axis(U, nodes, -np.inf, axis=1)
        tight = missing >= r_rem
        if tight.any():
            U[tight] = np.where(required[rob[tight]], U[tight], -np.inf)
        f = min(fan, M)
        top = np.argpartition(-U, f - 1, axis=1)[:, :f] if f < M else np.tile(np.arange(M), (len(rob), 1))
        li = np.repeat(np.arange(len(rob)), top.shape[1])
        ni = top.reshape(-1)
        ok = np.isfinite(U[li, ni])
        li, ni = li[ok], ni[ok]
        sb = oracle._bound(gr[li], a[li], b[li], ni)
        rob, nodes = rob[li], np.concatenate([nodes[li], ni[:, None]], axis=1)
        psum, lb = psum[li] + prizes[rob, ni], lb[li] + sb
    if not found:
        return np.zeros(0, dtype=np.int64), np.zeros((0, cap), dtype=np.int64)
    frob = np.concatenate([f[0] for f in found])
    fseq = np.concatenate([f[1] for f in found])
    fval = np.concatenate([f[2] for f in found])
    order = np.lexsort((-fval, frob))
    first = np.r_[0, np.flatnonzero(frob[order][1:] != frob[order][:-1]) + 1]
    rank = np.arange(len(order)) - np.repeat(first, np.diff(np.r_[first, len(order)]))
    keep = order[rank < n_keep]
    return frob[keep], fseq[keep]


def _valid_hints(hints, allowed: np.ndarray, required: np.ndarray, cap: int):
    """The hinted routes that are routes of this search: allowed sensors, every required one, at most ``cap``."""
    empty = (np.zeros(0, dtype=np.int64), np.zeros((0, max(cap, 1)), dtype=np.int64))
    if hints is None:
        return empty
    rob, seq = np.asarray(hints[0], dtype=np.int64), np.asarray(hints[1], dtype=np.int64)
    if len(rob) == 0:
        return empty
    used = seq >= 0
    length = used.sum(axis=1)
    pad = np.where(used, seq, 0)
    ok = (length >= 1) & (length <= cap)
    ok &= np.all(np.where(used, allowed[rob[:, None], pad], True), axis=1)
    covered = np.where(used, required[rob[:, None], pad], False).sum(axis=1)
    ok &= covered == required[rob].sum(axis=1)
    width = max(cap, 1)
    out = np.full((int(ok.sum()), width), -1, dtype=np.int64)
    w = min(width, seq.shape[1])
    out[:, :w] = seq[ok][:, :w]
    return rob[ok], out


def _finish(oracle, robots, prizes, pool, k, min_value, cuts=None, budget=None) -> list[list[Route]]:
    """Re-price the pool's routes exactly as the action table adds them; sort; filter (by value, and by
    the battery ``budget`` where there is one)."""
    R = len(robots)
    out: list[list[Route]] = [[] for _ in range(R)]
    if not len(pool.robot):
        return out
    energy = oracle._tour_energies(robots[pool.robot], pool.seq)
    length = (pool.seq >= 0).sum(axis=1)
    value = _prize_sums(prizes, pool.robot, pool.seq, cuts) - energy
    order = np.lexsort(tuple(pool.seq[:, c] for c in range(pool.seq.shape[1] - 1, -1, -1))
                       + (length, -value, pool.robot))
    for i in order:
        r = int(pool.robot[i])
        if value[i] >= min_value[r] and len(out[r]) < k and (budget is None or energy[i] <= budget[r]):
            seq = tuple(int(x) for x in pool.seq[i, :length[i]])
            out[r].append(Route(int(robots[r]), seq, float(energy[i]), float(value[i])))
    return out
