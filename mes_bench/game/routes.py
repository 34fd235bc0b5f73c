"""The data-collection game over routes: the game of :mod:`mes_bench.game.game` without a table.

Players are robots; an action is a *route*, a tuple of sensor indices in visiting order (``()`` is
the empty action); a joint action is one route per robot. Nothing here enumerates actions: tour
energies, best replies and candidate routes come from the problem's route oracle
(:class:`~mes_bench.routes.RouteOracle`), so the game exists where no action table could (50 robots
x 200 sensors, ``m_max`` 5: about 3e11 actions per robot). Where a table exists, every quantity here
equals the table game's (:class:`~mes_bench.game.Game`): ``tests/game/test_routes.py``.

Best replies, exact under every reading (``U_i``, ``E_i``, ``P_i``, ``r_i`` and ``C`` as in
:mod:`mes_bench.game.utilities`; ``c_{-i}`` the others' visit counts):

``marginal``
    ``U_i(x) = -E_i(x) + C sum_{s in x} g(s)`` is a prize-collecting route value with prizes
    ``C g`` (``g = +1`` where nobody else visits, ``-1`` where exactly one other robot does,
    ``0`` otherwise): the best reply is ``oracle.best_routes(i, C g)``. Learners that average
    or take expectations of ``g`` (JSFP, fictitious play) pass their own per-sensor terms
    (:meth:`RouteGame.best_linear`).
``paper``
    ``r_i(x) = P_i / E_i(x) >= 1`` for a non-empty route avoiding the others' sensors, ``0`` for
    the empty route, ``-E_i(x) < 0`` for an overlapping one: the best reply is the *cheapest*
    non-empty route with the others' sensors forbidden (``best_routes`` with zero prizes, the
    empty route and the next one, no dearer than the cheapest free single-sensor tour: the
    search's threshold), else the empty route. ``P_i`` only scales the values.
``paper-gated``
    Only an action completing an acceptable joint action is paid ``r_i > 0``: when no sensor is
    visited twice by the others and the ``u`` sensors nobody else visits number ``1 <= u <=
    m_max``, the best reply is their cheapest ordering (``oracle.cheapest_order``); otherwise
    every action earns ``-E_i``, and the empty action (0) is the best.
``paper-global``
    As gated, the acceptable completion is worth ``sum_{j != i} r_j + r_i``; every other action
    earns ``-C``. Without an acceptable completion every action earns ``-C`` and the current one
    is kept.

``P_i = max_x E_i(x)``, the most expensive action, has no oracle query (the oracle maximises
prizes minus energy). :attr:`RouteGame.P` is exact, by pricing every action through the oracle,
while a robot has at most :data:`P_EXACT_LIMIT` actions; beyond it, it is the exact energy of a
greedy route (``m_max`` times, append the sensor that maximises the admissible *bound* of the
tour, :meth:`~mes_bench.routes.RouteOracle.segment_bound`), a lower estimate ``P_hat_i <= P_i``
(``P_exact`` says which). Best replies never depend on ``P_i`` (it is positive); the values
under the paper's readings, the logit choice of log-linear learning over them and the
``paper-global`` potential do, and use ``P_hat`` there.

Candidates (:meth:`RouteGame.top_routes`): the ``k`` best routes of one robot against the others'
routes, exact for every reading (``marginal``: ``best_routes(..., k)``; ``paper``: the cheapest
non-overlapping routes, then the empty one, then the cheapest overlapping ones; the gated and
global readings: the orderings of the uncovered sensors by energy, then the cheapest other
routes). Learners that draw from a softmax over all actions in table mode draw over these
candidates and the current route in oracle mode (``top_k``: the approximation).

Ranks: table rows are ordered by length, then in :func:`itertools.permutations` order
(:func:`mes_bench.actions.enumerate_sequences`). :func:`unrank` and :func:`rank` convert between
a row index and its sequence without the table (Python integers: exact at any size), so a seeded
uniform row drawn as in table mode (``rng.integers(n)``) is the same route in both modes.

Oracle answers are cached per robot, keyed by the prize vector's bytes (and ``k``, ``min_value``,
forbidden and required sensors): memory-less learners meet the same prizes again whenever the
joint action repeats.
"""

from __future__ import annotations

import math
import time

import numpy as np

from mes_bench.actions import count_actions, enumerate_sequences
from mes_bench.game.utilities import OVER_BUDGET, sensor_terms, utility_rule
from mes_bench.problem import Problem
from mes_bench.routes import PricingTimeout
from mes_bench.tours import home_code, none_code

#: A robot with at most this many actions has its ``P_i`` computed exactly (every action priced).
P_EXACT_LIMIT = 20_000
#: Oracle answers kept before the cache is emptied.
CACHE_LIMIT = 50_000
#: Relative margin under a route's value at which the oracle is asked for better routes only: wider
#: than the tie rule (1e-12) and the Nash check (1e-9), so the current route is always among them.
MIN_VALUE_MARGIN = 1e-8
#: Tie rule of best replies (as :func:`mes_bench.solving.learner.argmax_keep`).
TIE = 1e-12

Route = tuple


class OutOfTime(RuntimeError):
    """The game's deadline expired before an oracle query that was not cached."""


# -- ranks of sequences ---------------------------------------------------------------------------
def sequence_offsets(n_sensors: int, m_max: int) -> list[int]:
    """First table row of each length ``0..min(m_max, M)``, and the row count last."""
    out = [0, 1]
    for k in range(1, min(m_max, n_sensors) + 1):
        out.append(out[-1] + math.perm(n_sensors, k))
    return out


def unrank(index: int, n_sensors: int, m_max: int) -> Route:
    """The sequence in row ``index`` of the action table (without building it)."""
    index = int(index)
    offsets = sequence_offsets(n_sensors, m_max)
    if not 0 <= index < offsets[-1]:
        raise ValueError(f"row {index} is not an action row in [0, {offsets[-1]})")
    k = max(j for j in range(len(offsets) - 1) if offsets[j] <= index)
    r = index - offsets[k]
    free = list(range(n_sensors))
    seq = []
    for j in range(k):
        block = math.perm(n_sensors - 1 - j, k - 1 - j)
        d, r = divmod(r, block)
        seq.append(free.pop(d))
    return tuple(seq)


def rank(seq, n_sensors: int, m_max: int) -> int:
    """The table row of a sequence (the inverse of :func:`unrank`)."""
    seq = [int(s) for s in seq]
    k = len(seq)
    if k > min(m_max, n_sensors) or len(set(seq)) != k or any(not 0 <= s < n_sensors for s in seq):
        raise ValueError(f"{seq} is not a sequence of at most {m_max} distinct sensors in [0, {n_sensors})")
    r = 0
    used: list[int] = []
    for j, s in enumerate(seq):
        smaller = s - sum(u < s for u in used)
        r += smaller * math.perm(n_sensors - 1 - j, k - 1 - j)
        used.append(s)
    return sequence_offsets(n_sensors, m_max)[k] + r


def visit_count(n_sensors: int, m_max: int) -> int:
    """Sequences of ``0..m_max`` distinct sensors that contain one given sensor.

    ``sum_{k=1}^{m_max} k (M - 1)! / (M - k)!``: ``k`` positions for the sensor, the other
    ``k - 1`` places filled in order from the other ``M - 1`` sensors.
    """
    return sum(k * math.perm(n_sensors - 1, k - 1) for k in range(1, min(m_max, n_sensors) + 1))


def uniform_visit_probability(n_sensors: int, m_max: int) -> float:
    """``P(s in x)`` for an action ``x`` drawn uniformly from all of a robot's actions (any ``s``)."""
    return visit_count(n_sensors, m_max) / count_actions(n_sensors, m_max)


# -- expectations against independent opponents ----------------------------------------------------
def leave_one_out_counts(p: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``P(nobody else visits s)`` and ``P(exactly one other robot does)``, for every robot.

    Parameters
    ----------
    p
        ``(N, M)``: ``p[j, s]`` the probability that robot ``j`` visits ``s`` (robots independent).

    Returns
    -------
    none, one
        ``(N, M)`` each: for robot ``i``, the Poisson-binomial probabilities of 0 and of 1 visits
        by the robots ``j != i``. Prefix and suffix products of ``(1 - p_j) + p_j z`` truncated
        after ``z``: no division, exact also where some ``p_j = 1``.
    """
    p = np.asarray(p, dtype=float)
    N, M = p.shape
    q = 1.0 - p
    pre0, pre1 = np.ones((N + 1, M)), np.zeros((N + 1, M))
    for j in range(N):
        pre1[j + 1] = pre1[j] * q[j] + pre0[j] * p[j]
        pre0[j + 1] = pre0[j] * q[j]
    suf0, suf1 = np.ones((N + 1, M)), np.zeros((N + 1, M))
    for j in range(N - 1, -1, -1):
        suf1[j] = suf1[j + 1] * q[j] + suf0[j + 1] * p[j]
        suf0[j] = suf0[j + 1] * q[j]
    none = pre0[:N] * suf0[1:]
    one = pre0[:N] * suf1[1:] + pre1[:N] * suf0[1:]
    return none, one


def expected_sensor_terms(p: np.ndarray) -> np.ndarray:
    """``E[g_i(s)] = P(nobody else) - P(exactly one other)`` for every robot and sensor, ``(N, M)``."""
    none, one = leave_one_out_counts(p)
    return none - one


# -- the game -------------------------------------------------------------------------------------
class RouteGame:
    """The game of a :class:`~mes_bench.problem.Problem` over routes, through its route oracle.

    Parameters
    ----------
    problem
        A problem with a route oracle (its table, if any, is never read).
    utility
        One of :data:`~mes_bench.game.UTILITIES`.
    penalty
        ``C`` (J per sensor) of the marginal utility and of the global reward.
    deadline
        Anything with ``expired()`` (a :class:`~mes_bench.solving.stop.Deadline`): an oracle query
        not answered from the cache raises :class:`OutOfTime` once it has expired, and so does a
        query under way (the oracle checks it before each level of routes and between planner chunks).
    """

    over_routes = True

    def __init__(self, problem: Problem, utility: str = "marginal", penalty: float = 0.0, *, deadline=None):
        if problem.oracle is None:
            raise ValueError(f"{problem.name}: the game over routes needs the problem's route oracle, "
                             "and this problem has none (built from an action table alone)")
        self.problem = problem
        self.oracle = problem.oracle
        self.utility = utility
        self.rule = utility_rule(utility)
        if not (penalty >= 0 and np.isfinite(penalty)):
            raise ValueError(f"penalty must be a finite number >= 0, got {penalty!r}")
        self.penalty = float(penalty)
        self.deadline = deadline
        self.N, self.M, self.m_max = problem.n_robots, problem.n_sensors, problem.m_max
        self.n = count_actions(self.M, self.m_max)
        self._energy: list[dict] = [{(): 0.0} for _ in range(self.N)]
        self._cache: dict = {}
        self._P: np.ndarray | None = None
        self.P_exact: bool | None = None
        self.counters = {"oracle_calls": 0, "robots_priced": 0, "cache_hits": 0, "oracle_s": 0.0}
        #: battery budgets (v2): routes over their robot's are worth :data:`OVER_BUDGET` (the oracle's
        #: best routes are within them already)
        self.batteries_j = problem.batteries_j
        self.budgeted = problem.has_budgets

    def over_budget(self, i: int, route) -> bool:
        """Whether ``route`` of robot ``i`` is over its battery budget."""
        return self.budgeted and self.energy_of(i, tuple(route)) > self.batteries_j[i]

    def within_budget(self, a) -> np.ndarray:
        """``(N,)`` whether each robot's route of joint action ``a`` is within its battery budget."""
        if not self.budgeted:
            return np.ones(len(a), dtype=bool)
        return self.route_energies(range(self.N), a) <= self.batteries_j

    # -- joint actions --------------------------------------------------------------------------
    def initial(self, rows) -> tuple[Route, ...]:
        """The joint action of table rows ``rows`` (one per robot), unranked without the table."""
        return tuple(unrank(int(r), self.M, self.m_max) for r in rows)

    def check(self, a) -> tuple[Route, ...]:
        """A joint action as a tuple of routes (validated: one route per robot, distinct sensors)."""
        return tuple(self.problem.check_tours(a))

    def own(self, a) -> np.ndarray:
        """``(N, M)`` 0/1: robot ``i``'s route visits ``s``."""
        out = np.zeros((self.N, self.M), dtype=np.int64)
        for i, r in enumerate(a):
            if r:
                out[i, list(r)] = 1
        return out

    def counts(self, a) -> np.ndarray:
        """``(M,)`` visit count of each sensor."""
        flat = [s for r in a for s in r]
        return np.bincount(np.asarray(flat, dtype=np.int64), minlength=self.M)

    def others(self, i: int, a, counts: np.ndarray | None = None) -> np.ndarray:
        """``c_{-i}``: visit counts without robot ``i``."""
        c = (self.counts(a) if counts is None else counts).copy()
        if a[i]:
            c[list(a[i])] -= 1
        return c

    def others_all(self, a) -> np.ndarray:
        """``(N, M)``: row ``i`` is ``c_{-i}``."""
        own = self.own(a)
        return own.sum(axis=0)[None, :] - own

    def sensor_terms(self, c_other: np.ndarray) -> np.ndarray:
        """``g(s)`` of the marginal utility (+1 nobody else, -1 exactly one other, else 0)."""
        return sensor_terms(c_other)

    # -- energies -------------------------------------------------------------------------------
    def route_energies(self, robots, routes) -> np.ndarray:
        """Tour energies (J) of ``routes[k]`` for ``robots[k]``; unknown ones in one oracle call."""
        robots = [int(i) for i in robots]
        routes = [tuple(r) for r in routes]
        out = np.empty(len(routes))
        miss = []
        for k, (i, r) in enumerate(zip(robots, routes)):
            e = self._energy[i].get(r)
            if e is None:
                miss.append(k)
            else:
                out[k] = e
        if miss:
            width = max(len(routes[k]) for k in miss)
            seqs = np.full((len(miss), width), -1, dtype=np.int64)
            for row, k in enumerate(miss):
                seqs[row, :len(routes[k])] = routes[k]
            energy = self.oracle.tour_energies(np.array([robots[k] for k in miss], dtype=np.int64), seqs)
            for row, k in enumerate(miss):
                out[k] = self._energy[robots[k]][routes[k]] = float(energy[row])
        return out

    def energy_of(self, i: int, route) -> float:
        return float(self.route_energies([i], [route])[0])

    def energies(self, a) -> np.ndarray:
        """``(N,)`` each robot's route energy."""
        return self.route_energies(range(self.N), a)

    def energy(self, a) -> float:
        """Team energy (J): the sum of the robots' tour energies (summed as the table game sums them)."""
        return float(self.energies(a).sum())

    def acceptable(self, a) -> bool:
        """Every sensor visited exactly once, and no route over its robot's battery budget (v2)."""
        return bool(np.all(self.counts(a) == 1)) and bool(np.all(self.within_budget(a)))

    # -- the oracle, cached -------------------------------------------------------------------------
    def _key(self, i, k, prizes, mv, forbidden, required):
        return (i, k, float(mv), prizes.tobytes(),
                None if forbidden is None else np.packbits(forbidden).tobytes(),
                None if required is None else np.packbits(required).tobytes())

    def best_prized(self, robots, prizes, k: int = 1, min_value=None, forbidden=None, required=None,
                    max_len: int | None = None) -> list[list[tuple[Route, float, float]]]:
        """The ``k`` best routes of each robot under its prizes: ``(route, value, energy)`` lists.

        ``prizes`` is ``(R, M)``; ``min_value`` ``(R,)`` or ``None``; ``forbidden`` and ``required``
        ``(R, M)`` boolean masks or ``None``. Cached answers first; the rest in one oracle call
        (one planner batch per level for all of them).
        """
        robots = [int(i) for i in robots]
        R = len(robots)
        prizes = np.ascontiguousarray(np.asarray(prizes, dtype=float).reshape(R, self.M))
        mv = np.full(R, -np.inf) if min_value is None else np.asarray(min_value, dtype=float).reshape(R)
        out: list = [None] * R
        miss = []
        for r, i in enumerate(robots):
            fb = None if forbidden is None else forbidden[r]
            rq = None if required is None else required[r]
            key = self._key(i, k, prizes[r], mv[r], fb, rq) + (max_len,)
            hit = self._cache.get(key)
            if hit is None and np.isfinite(mv[r]):
                full = self._cache.get(self._key(i, k, prizes[r], -np.inf, fb, rq) + (max_len,))
                if full is not None:
                    hit = [x for x in full if x[1] >= mv[r]]
            if hit is None:
                miss.append((r, key))
            else:
                out[r] = hit
        self.counters["cache_hits"] += R - len(miss)
        if miss:
            if self.deadline is not None and self.deadline.expired():
                raise OutOfTime("time limit reached before an oracle query")
            rows = [r for r, _ in miss]
            t0 = time.perf_counter()
            try:  # the deadline also goes down into the search (each level, each planner chunk)
                answers = self.oracle.best_routes(
                    [robots[r] for r in rows], prizes[rows], k=k, min_value=mv[rows],
                    forbidden=None if forbidden is None else np.asarray(forbidden)[rows],
                    required=None if required is None else np.asarray(required)[rows], max_len=max_len,
                    deadline=self.deadline)
            except PricingTimeout as exc:
                self.counters["oracle_s"] += time.perf_counter() - t0
                raise OutOfTime(f"time limit reached inside an oracle query ({exc})") from exc
            self.counters["oracle_s"] += time.perf_counter() - t0
            self.counters["oracle_calls"] += 1
            self.counters["robots_priced"] += len(rows)
            if len(self._cache) + len(rows) > CACHE_LIMIT:
                self._cache.clear()
            for (r, key), routes in zip(miss, answers):
                found = [(tuple(int(s) for s in x.seq), float(x.value), float(x.energy_j)) for x in routes]
                for seq, _, e in found:
                    self._energy[robots[r]].setdefault(seq, e)
                self._cache[key] = found
                out[r] = found
        return out

    # -- the marginal utility and its relatives: values linear in per-sensor terms ---------------------
    def linear_values(self, robots, routes, terms: np.ndarray, C: float) -> np.ndarray:
        """``-E_i(x) + C sum_{s in x} terms[row, s]`` of ``routes[row]`` for ``robots[row]``.

        Summed as the table game sums (the terms in visiting order, then times ``C``).
        """
        energy = self.route_energies(robots, routes)
        out = np.empty(len(energy))
        for row, x in enumerate(routes):
            s = 0.0
            for v in terms[row, list(x)].tolist() if x else ():
                s += v
            out[row] = -energy[row] + C * s
        if self.budgeted:
            out[energy > self.batteries_j[np.asarray(robots, dtype=np.int64)]] = OVER_BUDGET
        return out

    def best_linear(self, a, terms: np.ndarray, C: float, robots=None):
        """Best replies under ``U_i(x) = -E_i(x) + C sum_{s in x} terms[i, s]`` and the current values.

        Parameters
        ----------
        a
            The joint action (the current routes).
        terms
            ``(N, M)`` per-sensor terms (``g``, or their averages or expectations).
        C
            The penalty the terms are scaled by.
        robots
            The robots to answer for (default all), priced in one oracle call.

        Returns
        -------
        list of (best_route, best_value, current_value)
            One per robot of ``robots``. The oracle is asked only for routes at least as good as
            the current one (less :data:`MIN_VALUE_MARGIN`, relative): exact, and a strong
            pruning threshold from the start. The current route is the best one when nothing
            better comes back.
        """
        robots = list(range(self.N)) if robots is None else [int(i) for i in robots]
        rows = np.asarray(robots, dtype=np.int64)
        cur = self.linear_values(robots, [a[i] for i in robots], terms[rows], C)
        mv = cur - MIN_VALUE_MARGIN * np.maximum(1.0, np.abs(cur))
        answers = self.best_prized(robots, C * terms[rows], k=1, min_value=mv)
        out = []
        for j, i in enumerate(robots):
            if answers[j]:
                seq, value, _ = answers[j][0]
                out.append((seq, value, float(cur[j])))
            else:
                out.append((tuple(a[i]), float(cur[j]), float(cur[j])))
        return out

    def top_linear(self, robots, terms: np.ndarray, C: float, k: int):
        """The ``k`` best routes and values of each robot under linear terms (one oracle call).

        ``terms`` has one row per robot of ``robots``.
        """
        robots = [int(i) for i in robots]
        answers = self.best_prized(robots, C * np.asarray(terms, dtype=float), k=k)
        return [[(seq, value) for seq, value, _ in ans] for ans in answers]

    # -- the paper's readings -------------------------------------------------------------------------
    @property
    def P(self) -> np.ndarray:
        """``(N,)`` ``P_i = max_x E_i(x)``: exact up to :data:`P_EXACT_LIMIT` actions, else ``P_hat``."""
        if self._P is None:
            if self.n <= P_EXACT_LIMIT:
                seqs = enumerate_sequences(self.M, self.m_max).astype(np.int64)
                E = self.oracle.tour_energies(np.repeat(np.arange(self.N), len(seqs)),
                                              np.tile(seqs, (self.N, 1))).reshape(self.N, len(seqs))
                self._P, self.P_exact = E.max(axis=1), True
            else:
                self._P, self.P_exact = self._greedy_max_energy(), False
        return self._P

    def _greedy_max_energy(self) -> np.ndarray:
        """Exact energies of greedy routes that append the sensor maximising the tour's bound."""
        M = self.M
        H, NONE = home_code(M), none_code(M)
        out = np.zeros(self.N)
        for i in range(self.N):
            route: list[int] = []
            fixed = 0.0  # bounds of the segments already determined
            for _ in range(min(self.m_max, M)):
                cand = np.array([s for s in range(M) if s not in route], dtype=np.int64)
                ones = np.ones(len(cand), dtype=np.int64)
                if route:  # the segment into the last sensor is fixed by the next one
                    before = route[-2] if len(route) > 1 else H
                    into = self.oracle.segment_bound(i, before * ones, route[-1] * ones, cand)
                    out_to = self.oracle.segment_bound(i, route[-1] * ones, cand, H * ones)
                else:
                    into = np.zeros(len(cand))
                    out_to = self.oracle.segment_bound(i, H * ones, cand, H * ones)
                back = self.oracle.segment_bound(i, cand, H * ones, NONE * ones)
                j = int(np.argmax(fixed + into + out_to + back))
                fixed += float(into[j])
                route.append(int(cand[j]))
            out[i] = self.energy_of(i, tuple(route))
        return out

    def ratio(self, i: int, route) -> float:
        """``r_i(x) = P_i / E_i(x)`` (0 for the empty route)."""
        if not route:
            return 0.0
        return float(self.P[i]) / self.energy_of(i, route)

    def others_ratio(self, i: int, a) -> float:
        """``sum_{j != i} r_j(a_j)``."""
        return float(sum(self.ratio(j, a[j]) for j in range(self.N) if j != i))

    def _completion(self, c_other: np.ndarray):
        """The sensors an acceptable completion must visit (sorted), or ``None`` if none can exist."""
        if np.any(c_other > 1):
            return None
        free = np.flatnonzero(c_other == 0)
        return free if len(free) <= self.m_max else None

    def utility_of(self, i: int, route, a, c_other: np.ndarray | None = None) -> float:
        """``U_i(route, a_{-i})`` under the game's reading and penalty (``P_hat`` where needed)."""
        route = tuple(route)
        c_other = self.others(i, a) if c_other is None else c_other
        name = self.rule.name
        if self.over_budget(i, route):
            return OVER_BUDGET
        if name == "marginal":
            return float(self.linear_values([i], [route], self.sensor_terms(c_other)[None, :], self.penalty)[0])
        if name == "paper":
            if route and np.any(c_other[list(route)] > 0):
                return -self.energy_of(i, route)
            return self.ratio(i, route)
        x = np.zeros(self.M, dtype=np.int64)
        if route:
            x[list(route)] = 1
        acceptable = bool(np.all(c_other + x == 1))
        if name == "paper-gated":
            return self.ratio(i, route) if acceptable else -self.energy_of(i, route)
        return self.others_ratio(i, a) + self.ratio(i, route) if acceptable else -self.penalty

    def best_reply(self, i: int, a, c_other: np.ndarray | None = None) -> tuple[Route, float, float]:
        """``(best route, its value, the current route's value)`` of robot ``i`` (exact, module docstring).

        Under the marginal reading this is one oracle query; prefer :meth:`best_replies` for
        several robots (one query for all).
        """
        if self.rule.name == "marginal":
            return self.best_replies(a, [i])[0]
        c_other = self.others(i, a) if c_other is None else c_other
        cur = self.utility_of(i, a[i], a, c_other)
        name = self.rule.name
        if name == "paper":
            best = self._cheapest_avoiding(i, c_other > 0)
        else:
            free = self._completion(c_other)
            if free is None:  # nothing completes an acceptable joint action
                best = tuple(a[i]) if name == "paper-global" else ()
            elif len(free) == 0:
                best = ()
            else:
                best = self.oracle.cheapest_order(i, free.tolist())[1]
                if self.over_budget(i, best):
                    # no completion within the budget: every route is unacceptable, worth -E (gated,
                    # the empty route is best) or -C (global, the current route is as good as any)
                    best = tuple(a[i]) if name == "paper-global" else ()
        return best, self.utility_of(i, best, a, c_other), cur

    def _cheapest_avoiding(self, i: int, occupied: np.ndarray) -> Route:
        """Robot ``i``'s cheapest non-empty route avoiding ``occupied`` sensors (``()`` if none is free).

        The cheapest single-sensor tour's energy bounds the answer from above, so the oracle is
        asked (zero prizes: a route's value is ``-E``) only for routes at least that cheap: the
        empty route and the cheapest non-empty one, exact, with a pruning threshold from the start.
        """
        free = np.flatnonzero(~occupied)
        if len(free) == 0:
            return ()
        cap = float(self.route_energies([i] * len(free), [(int(s),) for s in free]).min())
        mv = np.array([-cap - MIN_VALUE_MARGIN * max(1.0, cap)])
        found = self.best_prized([i], np.zeros((1, self.M)), k=2, min_value=mv, forbidden=occupied[None, :])[0]
        # with budgets, every free single-sensor tour may be over the robot's: then only the empty route is
        return next((seq for seq, _, _ in found if seq), ())

    def best_replies(self, a, robots=None) -> list[tuple[Route, float, float]]:
        """:meth:`best_reply` of every robot in ``robots`` (default all) to the joint action ``a``."""
        robots = list(range(self.N)) if robots is None else [int(i) for i in robots]
        if self.rule.name == "marginal":
            terms = self.sensor_terms(self.others_all(a))
            return self.best_linear(a, terms, self.penalty, robots)
        c = self.counts(a)
        return [self.best_reply(i, a, self.others(i, a, c)) for i in robots]

    def is_nash(self, a, tol: float = 1e-9) -> bool:
        """No robot gains more than ``tol`` (relative) by changing its route alone (exact)."""
        return all(best <= cur + tol * max(1.0, abs(cur)) for _, best, cur in self.best_replies(a))

    def top_routes(self, i: int, a, k: int) -> list[tuple[Route, float]]:
        """The ``k`` best routes of robot ``i`` against ``a_{-i}`` with their values (module docstring)."""
        c_other = self.others(i, a)
        name = self.rule.name
        if name == "marginal":
            return self.top_linear([i], self.sensor_terms(c_other)[None, :], self.penalty, k)[0]
        zero = np.zeros((1, self.M))
        if name == "paper":
            occupied = c_other > 0
            free = self.best_prized([i], zero, k=k + 1, forbidden=occupied[None, :])[0]
            ranked = [seq for seq, _, _ in free if seq] + [()]
            if len(ranked) < k:  # every non-overlapping route is in: add the cheapest overlapping ones
                more = self.best_prized([i], zero, k=k + len(ranked))[0]
                ranked += [seq for seq, _, _ in more if seq and occupied[list(seq)].any()]
        else:
            free = self._completion(c_other)
            ranked = []
            if free is not None and len(free):
                inside = np.zeros((1, self.M), dtype=bool)
                inside[0, free] = True
                ranked = [seq for seq, _, _ in self.best_prized([i], zero, k=k, forbidden=~inside,
                                                                 required=inside)[0]]
            cover = set(free.tolist()) if free is not None else None
            more = self.best_prized([i], zero, k=k + len(ranked))[0]
            ranked += [seq for seq, _, _ in more if not (cover is not None and len(cover) and set(seq) == cover)]
        ranked = ranked[:k]
        return [(seq, self.utility_of(i, seq, a, c_other)) for seq in ranked]

    # -- team-level quantities -------------------------------------------------------------------------
    def welfare(self, a, penalty: float | None = None) -> float:
        """``W(a) = -energy - C (#unvisited + #visited more than once)``."""
        C = self.penalty if penalty is None else penalty
        c = self.counts(a)
        return -self.energy(a) - C * float(np.sum(c == 0) + np.sum(c > 1))

    def potential(self, a) -> float:
        """``W`` (marginal); the global reward (paper-global); ``sum_i U_i`` otherwise (``P_hat``)."""
        name = self.rule.name
        if name == "marginal":
            return self.welfare(a)
        if name == "paper-global":
            if not self.acceptable(a):
                return -self.penalty
            return float(sum(self.ratio(j, a[j]) for j in range(self.N)))
        c = self.counts(a)
        return float(sum(self.utility_of(i, a[i], a, self.others(i, a, c)) for i in range(self.N)))

    def stats(self) -> dict:
        """Oracle use: calls, robots priced, cache hits, seconds, and whether ``P`` is exact."""
        return {**self.counters, "P_exact": self.P_exact}
