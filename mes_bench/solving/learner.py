"""What every learner shares: options, restarts, the stopping rule, the trace, the penalty.

A learner is an iterative process on the game of :mod:`mes_bench.game`. Each run starts
from a seeded random joint action (every robot an action drawn uniformly, as in the
paper's Algorithm 1) and iterates until

* the joint action has not changed for ``patience`` consecutive iterations, once the
  game itself has stopped changing (the penalty ramp below is over), giving status
  ``converged``; ``converged_at`` is the iteration at which that final joint action
  was first played; or
* ``max_iter`` iterations have run (status ``max_iter``), or the time budget is spent
  (status ``time_limit``; :class:`~mes_bench.solving.stop.StoppingRule`).

``restarts`` independent runs (seeds drawn from the solver's seeded generator) are made
and the best kept: acceptable before not, then least energy; all their time counts. The
trace (team energy and acceptability per iteration) is the kept run's.

The finish, option ``finish`` (``better-reply``, the default, or ``none``; ``marginal`` utility
only): a run whose learning phase stops (any status) at a joint action that does not visit every
sensor exactly once is finished by rounds of better replies, one robot at a time. Each round prices
every robot's best reply to the current joint action at once (one route-oracle call in oracle
mode), then accepts the improving ones in order of gain, skipping a robot whose current or proposed
route touches a sensor an accepted move of the round changed (priced again next round); in an
exact potential game every accepted move raises ``W``, so the rounds end, at a pure Nash
equilibrium. Where that equilibrium is still not acceptable (a free sensor that every robot with
spare capacity finds dearer than ``C``: single-robot moves are stuck), the penalty is doubled and the
rounds go on (at most :data:`FINISH_RAISES` times); with ``C`` above any insertion cost and
``robots x m_max >= sensors`` every unacceptable joint action has an improving move, so the finish
ends acceptable. Why: simultaneous best response locks into two-cycles (robots grab the same free
sensors, then all drop them: at 50 x 200 from the second iteration on, 98 sensors unvisited and
50 visited twice), and the memory-based learners (JSFP's averages, the discounted beliefs of
GFP 0.3 and 0.1) stop or run out of iterations a few sensors short. The rounds are iterations of
the run (trace, ``iterations``, ``converged_at``); the status is the learning phase's, or
``time_limit`` if the clock stopped the finish; ``info`` has ``finish_rounds``, ``finish_moves``,
``finish_penalty_raises`` and ``finish_penalty_j`` (``None`` when nothing was finished), and
``nash`` is checked at the *unraised* final penalty. Under a time limit the learning phase stops by the clock at
``1 - FINISH_RESERVE`` (80%) of it, so that the finish has time left (the iteration under way
completes; the finish stops at the limit itself). ``finish="none"`` is the paper's learners
as written. Runs that end acceptable are never touched; the paper's readings are never finished
(their best replies need not make a potential game).

Penalty ``C`` of the marginal utility: ``penalty`` is a multiple of the instance's
*sensor cost scale* ``s`` (:func:`sensor_cost_scale`: the energy of the dearest sensor's
cheapest single-sensor tour), so it means the same on small and large maps. ``penalty_schedule="anneal"`` ramps ``C`` linearly from
``penalty_start x s`` to ``penalty x s`` over the first ``penalty_ramp`` iterations (at
most half of ``max_iter``); a large final ``C`` keeps coverage while a small early one
lets robots trade sensors.

Actions, option ``actions`` (``auto``, ``table``, ``oracle``): every learner plays the game over
table rows (:class:`~mes_bench.game.Game`) or over routes (:class:`~mes_bench.game.RouteGame`,
each robot's move a query to the route oracle, where no table could exist); ``auto`` takes the
table when the problem's is built, else the oracle; ``info["actions"]`` records which. In oracle
mode the joint action is one route per robot and the solution is given as tours. The random
start is the same in both modes: the same seeded table rows, unranked into routes without the
table (:func:`mes_bench.game.routes.unrank`). The learners implement :meth:`Learner.step`
(table) and :meth:`Learner.step_routes` (oracle); where the two can differ is said in each
learner's docstring and in ``docs/paper-map.md``. A utility a learner's oracle mode cannot
best-respond to over routes (:attr:`Learner.oracle_utilities`: the paper's readings of FP, GFP
and the JSFPs, whose expected or averaged utilities are not linear in the sensors) is played
over every route of every robot, enumerated through the oracle (the action table computed from
the oracle's segments, no table read), where ``robots x routes`` is at most
:data:`ENUMERATE_LIMIT`: the same game as table mode, so the same trajectory for the same seed;
``info["enumerated"]`` says so. The enumeration's planning is inside the time limit (checked between
planner chunks: a run stopped there is ``time_limit`` with no plan). Beyond that limit the learner
is skipped with the reason.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from mes_bench.actions import build_action_table
from mes_bench.solving.actions import actions_mode, check_actions_option
from mes_bench.solving.base import SolverBase, budget_reason
from mes_bench.solving.contract import Budget, Stopwatch, make_solution
from mes_bench.solving.restarts import best_of_runs, plan_better
from mes_bench.solving.stop import Deadline, StoppingRule
from mes_bench.game import UTILITIES, Game, OutOfTime, RouteGame
from mes_bench.problem import NoTableError, Problem, sensor_cost_scale
from mes_bench.routes import PricingTimeout

#: Defaults shared by every learner (a subclass adds its own).
LEARNER_DEFAULTS = {
    "utility": "marginal",
    "penalty": 2.0,
    "penalty_schedule": "anneal",
    "penalty_start": 0.2,
    "penalty_ramp": 20,
    "max_iter": 200,
    "patience": 10,
    "restarts": 1,
    "actions": "auto",
    "finish": "better-reply",
}
#: Relative gain a ``finish`` move must exceed (the Nash check's tolerance is 1e-9; this is the tie rule's).
FINISH_TIE = 1e-12
#: Most doublings of the penalty in the ``finish`` (module docstring): ``C x 2^30`` exceeds any tour's energy.
FINISH_RAISES = 30
#: Share of a time limit the learning phase leaves to the ``finish`` (module docstring).
FINISH_RESERVE = 0.2
#: Values of the ``finish`` option (module docstring).
FINISHES = ("better-reply", "none")
#: Values of the ``actions`` option.
#: Oracle mode, a utility without a route best response: the robots' routes are enumerated
#: through the oracle when ``robots x routes`` is at most this (module docstring).
ENUMERATE_LIMIT = 200_000


@dataclass
class Run:
    """One learner run."""

    actions: np.ndarray
    iterations: int
    converged_at: int
    converged: bool
    status: str | None = None
    stats: dict = field(default_factory=dict)
    trace_energy: list = field(default_factory=list)
    trace_acceptable: list = field(default_factory=list)
    finish: dict = field(default_factory=dict)
    energy: float = np.inf
    acceptable: bool = False


class Learner(SolverBase):
    """Base class: subclasses implement :meth:`start` and :meth:`step`.

    ``stop_at_equilibrium``: for learners whose theory promises convergence to a pure Nash
    equilibrium in (generalized ordinal) potential games, "converged" also requires the
    unchanged joint action to be a pure Nash equilibrium of the current game; otherwise
    they keep iterating (memory-based learners can hold an action that is a best reply
    to their memory but not yet to the present).
    """

    kind = "learner"
    deterministic = False
    honours_budgets = True  # over-budget actions are worth OVER_BUDGET; the random start is within budget
    stop_at_equilibrium = False
    needs_table = False
    prefers_table = True
    defaults = dict(LEARNER_DEFAULTS)
    #: Utilities the oracle mode handles (a subclass narrows it; :meth:`skip` gives the reason).
    oracle_utilities = UTILITIES

    def __init__(self, **options):
        super().__init__(**options)
        o = self.options
        check_actions_option(self)
        # what the runner reads: whether a table must (or should) be built for this solver
        self.needs_table = o["actions"] == "table"
        self.prefers_table = o["actions"] == "auto"
        if o.get("utility", "marginal") not in UTILITIES:
            raise ValueError(f"solver {self.name!r}: unknown utility {o['utility']!r}; known: {', '.join(UTILITIES)}")
        if o["penalty_schedule"] not in ("anneal", "fixed"):
            raise ValueError(f"solver {self.name!r}: penalty_schedule must be 'anneal' or 'fixed'")
        for key in ("max_iter", "patience", "restarts"):
            if int(o[key]) < 1:
                raise ValueError(f"solver {self.name!r}: {key} must be >= 1, got {o[key]}")
        if not float(o["penalty"]) >= 0:
            raise ValueError(f"solver {self.name!r}: penalty must be >= 0")
        if o.get("finish", "none") not in FINISHES:
            raise ValueError(f"solver {self.name!r}: finish must be one of {', '.join(FINISHES)}, "
                             f"got {o['finish']!r}")

    # -- to implement ------------------------------------------------------------------------
    def start(self, game: Game, a0: np.ndarray, rng: np.random.Generator, *, max_iter: int) -> dict:
        """Learner state for a run starting at joint action ``a0`` (``max_iter``: the run's cap)."""
        return {}

    def step(self, game: Game, a: np.ndarray, state: dict, t: int, rng: np.random.Generator) -> np.ndarray:
        """The next joint action (iteration ``t = 1, 2, ...``)."""
        raise NotImplementedError

    def start_routes(self, game: RouteGame, a0: tuple, rng: np.random.Generator, *, max_iter: int) -> dict:
        """:meth:`start` in oracle mode (``a0``: one route per robot)."""
        return self.start(game, a0, rng, max_iter=max_iter)

    def step_routes(self, game: RouteGame, a: tuple, state: dict, t: int, rng: np.random.Generator) -> tuple:
        """:meth:`step` in oracle mode: the next joint action, one route (tuple of sensors) per robot."""
        raise NotImplementedError

    def run_stats(self, state: dict) -> dict:
        """Statistics of a finished run for ``info`` (the kept run's)."""
        return {}

    # -- table or oracle -----------------------------------------------------------------------
    def mode(self, problem: Problem) -> str:
        """``table`` or ``oracle`` for this problem (option ``actions``; ``auto``: module docstring)."""
        want = actions_mode(self, problem)
        if self.options["actions"] == "auto":
            return want
        if want == "table" and not problem.has_table:
            raise NoTableError(f"solver {self.name!r}: actions='table' but {problem.name} has no action table")
        if want == "oracle" and problem.oracle is None:
            raise ValueError(f"solver {self.name!r}: actions='oracle' but {problem.name} has no route oracle")
        return want

    def skip(self, problem: Problem) -> str | None:
        """A reason where oracle mode would be needed for a utility it does not handle."""
        try:
            mode = self.mode(problem)
        except (NoTableError, ValueError) as exc:
            return str(exc)
        if self.enumerates(problem, mode):
            size = problem.n_robots * problem.n_actions
            if size > ENUMERATE_LIMIT:
                return (f"{self.name} has no route best response for the {self.options['utility']!r} utility "
                        f"(handled: {', '.join(self.oracle_utilities)}): {self.oracle_reason}; enumerating every "
                        f"robot's routes through the oracle would take {size:,} robot-routes "
                        f"(limit {ENUMERATE_LIMIT:,})")
        return None

    def enumerates(self, problem: Problem, mode: str | None = None) -> bool:
        """Whether oracle mode plays this utility over enumerated routes (module docstring)."""
        mode = self.mode(problem) if mode is None else mode
        return mode == "oracle" and self.options.get("utility", "marginal") not in self.oracle_utilities

    #: Why :attr:`oracle_utilities` is narrower than every utility (a subclass says).
    oracle_reason = ""

    # -- shared machinery ----------------------------------------------------------------------
    def settle_iteration(self, max_iter: int) -> int:
        """First iteration at which the game stops changing (the penalty ramp has ended)."""
        if self.options["penalty_schedule"] != "anneal":
            return 1
        return max(1, min(int(self.options["penalty_ramp"]), max_iter // 2))

    def penalty_at(self, t: int, scale: float, max_iter: int) -> float:
        o = self.options
        final = float(o["penalty"]) * scale
        if o["penalty_schedule"] == "fixed":
            return final
        start = float(o["penalty_start"]) * scale
        return start + (final - start) * min(1.0, t / self.settle_iteration(max_iter))

    def initial(self, game, rng: np.random.Generator):
        """A uniformly random action per robot: table rows, unranked into routes in oracle mode.

        Both modes draw the same integers (``rng.integers(n, size=N)``), so for one seed they
        start from the same joint action. Beyond ``2^63`` actions per robot (no table could
        exist) a length is drawn with weight ``M!/(M-k)!``, then the sensors in random order.
        With battery budgets (v2), a robot whose draw is over its budget starts on the longest
        prefix of it within the budget (the empty tour always is): the same draws, the same start
        in both modes, and the start of an instance whose draws all fit is the unbudgeted one.
        """
        routes = getattr(game, "over_routes", False)
        if not routes:
            a = rng.integers(game.n, size=game.N)
        elif game.n < 2**63:
            a = game.initial(rng.integers(game.n, size=game.N))
        else:
            weights = np.array([math.perm(game.M, k) for k in range(min(game.m_max, game.M) + 1)], dtype=float)
            lengths = rng.choice(len(weights), size=game.N, p=weights / weights.sum())
            a = tuple(tuple(int(s) for s in rng.choice(game.M, size=k, replace=False)) for k in lengths)
        if not game.budgeted:
            return a
        a = list(a)
        table = None if routes else game.problem.table
        for i in np.flatnonzero(~game.within_budget(a)):
            tour = list(a[i]) if routes else list(table.sequence(int(a[i])))
            x = a[i]
            while tour and game.over_budget(i, x):
                tour.pop()
                x = tuple(tour) if routes else table.index_of(tuple(tour))
            a[i] = x
        return tuple(a) if routes else np.asarray(a, dtype=np.int64)

    def run_once(self, game, rng: np.random.Generator, max_iter: int, patience: int,
                 scale: float, deadline: Deadline) -> Run:
        routes = getattr(game, "over_routes", False)
        game.penalty = self.penalty_at(0, scale, max_iter)
        a = self.initial(game, rng)
        state = (self.start_routes if routes else self.start)(game, a, rng, max_iter=max_iter)
        run = Run(a if routes else a.copy(), 0, 0, False)
        learn_by = deadline
        if (self.options.get("finish", "none") != "none" and game.rule.name == "marginal"
                and deadline.limit_s is not None):  # the last share of the budget is kept for the finish
            learn_by = Deadline(deadline.limit_s * (1.0 - FINISH_RESERVE), start=deadline.start)
        rule = StoppingRule(max_iter, patience, learn_by, settle=self.settle_iteration(max_iter),
                            equilibrium=(lambda: game.is_nash(a)) if self.stop_at_equilibrium else None)
        for t in range(1, max_iter + 1):
            game.penalty = self.penalty_at(t, scale, max_iter)
            try:
                if routes:
                    new = tuple(tuple(int(s) for s in r) for r in self.step_routes(game, a, state, t, rng))
                else:
                    new = np.asarray(self.step(game, a, state, t, rng), dtype=np.int64)
                energy, acceptable = game.energy(new), game.acceptable(new)
                changed = (new != a) if routes else not np.array_equal(new, a)
                # the equilibrium check (is_nash(a)) only runs after an unchanged iteration: a == new
                status = rule.update(t, changed)
            except OutOfTime:  # the iteration could not finish in time: keep the last joint action
                run.status = "time_limit"
                break
            run.trace_energy.append(energy)
            run.trace_acceptable.append(acceptable)
            if changed:
                run.converged_at = t
            a = new
            run.iterations = t
            run.status = status
            if run.status is not None:
                break
        a = self.finish_run(game, a, run, rng, max_iter, scale, deadline)
        run.converged = run.status == "converged"
        run.stats = {**self.run_stats(state), **run.finish}
        run.actions = a
        run.energy = game.energy(a)
        run.acceptable = game.acceptable(a)
        return run

    def finish_run(self, game, a, run: Run, rng: np.random.Generator, max_iter: int, scale: float,
                   deadline: Deadline | None = None):
        """The ``finish`` rounds (module docstring): better replies one robot at a time, from ``a``.

        Only for the ``marginal`` utility (an exact potential game, so every accepted move raises
        the potential ``W`` and the rounds end, at a pure Nash equilibrium) and only when the
        learning phase ended at a joint action that is not acceptable. Each round prices every
        robot's best reply to the current joint action at once (one oracle call in oracle mode),
        then accepts the improving replies in order of gain (ties: robot order), skipping a robot
        whose current or proposed route touches a sensor whose visits an accepted move of this round
        changed (its reply is priced again next round). An accepted reply is therefore still an
        improvement when made: ``U_i`` of both routes depends on no changed sensor. A round without
        an accepted move ends the finish: no robot can improve, a pure Nash equilibrium of the game
        at its final penalty. Each round is one more iteration of the run (trace and counters).
        """
        run.finish = {"finish_rounds": 0, "finish_moves": 0, "finish_penalty_raises": 0, "finish_penalty_j": None}
        if (self.options.get("finish", "none") == "none" or game.rule.name != "marginal"
                or game.acceptable(a)):
            return a
        routes = getattr(game, "over_routes", False)
        game.penalty = self.penalty_at(max_iter, scale, max_iter)
        rounds = moves = raised = 0
        while rounds < max_iter:
            if rounds and deadline is not None and deadline.expired():
                run.status = "time_limit"
                break
            try:
                if routes:
                    replies = [(tuple(best), value - cur, value) for best, value, cur in game.best_replies(a)]
                else:
                    c = game.counts(a)
                    replies = []
                    for i in range(game.N):
                        u = game.utilities(i, a, c)
                        j = argmax_keep(u, int(a[i]), rng)
                        replies.append((j, float(u[j] - u[int(a[i])]), float(u[j])))
            except OutOfTime:
                run.status = "time_limit"
                break
            gains = np.array([g if _changes(game, a[i], r) and g > FINISH_TIE * max(1.0, abs(v)) else -np.inf
                              for i, (r, g, v) in enumerate(replies)])
            order = [int(i) for i in np.argsort(-gains, kind="stable") if np.isfinite(gains[i])]
            touched = np.zeros(game.M, dtype=bool)
            new = list(a) if routes else np.array(a, copy=True)
            accepted = 0
            for i in order:
                reply = replies[i][0]
                sensors = _sensors(game, a[i]) + _sensors(game, reply)
                if sensors and touched[sensors].any():
                    continue
                touched[sensors] = True
                new[i] = reply
                accepted += 1
            if not accepted:  # a pure Nash equilibrium of the game at its present penalty
                if game.acceptable(a) or raised >= FINISH_RAISES:
                    break
                game.penalty *= 2.0  # an unacceptable equilibrium: the penalty is too weak for it
                raised += 1
                continue
            a = tuple(new) if routes else new
            rounds += 1
            moves += accepted
            run.iterations += 1
            run.converged_at = run.iterations
            run.trace_energy.append(game.energy(a))
            run.trace_acceptable.append(game.acceptable(a))
        run.finish = {"finish_rounds": rounds, "finish_moves": moves, "finish_penalty_raises": raised,
                      "finish_penalty_j": game.penalty}
        return a

    def solve(self, problem: Problem, *, seed: int, budget: Budget):
        o = self.options
        max_iter = int(budget.max_iter or o["max_iter"])
        rng = np.random.default_rng(seed)
        deadline = Deadline(budget.time_limit_s)
        mode = self.mode(problem)
        reason = budget_reason(self, problem)
        if reason is not None:  # called directly (the runner skips first)
            return make_solution(self, problem, "skipped", None, info={"reason": reason})
        reason = self.skip(problem)
        if mode == "oracle" and reason is not None:
            raise ValueError(reason)
        planned0 = problem.oracle.stats()["segments_planned"] if mode == "oracle" else 0
        with Stopwatch() as sw:
            scale = sensor_cost_scale(problem)
            enumerated = self.enumerates(problem, mode)
            if mode == "table":
                game = Game(problem, o["utility"], penalty=0.0, deadline=deadline)
            elif enumerated:  # every route through the oracle: the table's game, no table read
                oracle = problem.oracle
                try:
                    with oracle.planning_deadline(deadline):
                        routes = build_action_table(oracle.instance, oracle.planner, use_cache=False, oracle=oracle)
                except PricingTimeout as exc:  # the clock stopped the enumeration: no joint action yet
                    return make_solution(self, problem, "time_limit", None, info={
                        "utility": o["utility"], "actions": mode, "enumerated": True,
                        "reason": f"time limit reached while enumerating routes through the oracle ({exc})"},
                        build_s=sw.elapsed(), solve_s=0.0)
                game = Game(Problem(routes, problem.name, oracle=oracle), o["utility"], penalty=0.0)
            else:
                game = RouteGame(problem, o["utility"], penalty=0.0, deadline=deadline)
            build_s = sw.elapsed()
            best, runs = best_of_runs(
                int(o["restarts"]),
                lambda k: self.run_once(game, np.random.default_rng(rng.integers(2**63)), max_iter,
                                        int(o["patience"]), scale, deadline),
                lambda new, old: plan_better(new.acceptable, new.energy, old.acceptable, old.energy),
                deadline)
        game.penalty = self.penalty_at(max_iter, scale, max_iter)
        try:
            nash = game.is_nash(best.actions)
        except OutOfTime:  # oracle mode past the deadline, answers not cached: not checked
            nash = None
        info = {"utility": o["utility"], "actions": mode, "nash": nash, "restarts_run": len(runs),
                "restarts_acceptable": int(sum(r.acceptable for r in runs)),
                "penalty_final_j": self.penalty_at(max_iter, scale, max_iter),
                "sensor_cost_scale_j": scale, "total_iterations": int(sum(r.iterations for r in runs)),
                **best.stats}
        if mode == "table":
            plan = {"actions": best.actions}
        elif enumerated:
            plan = {"tours": [game.problem.table.sequence(int(a)) for a in best.actions]}
            info["enumerated"] = True
            info["oracle"] = {"segments_planned": problem.oracle.stats()["segments_planned"] - planned0}
        else:
            plan = {"tours": list(best.actions)}
        if mode == "oracle" and not enumerated:
            info["oracle"] = {**game.stats(),
                              "segments_planned": problem.oracle.stats()["segments_planned"] - planned0}
        return make_solution(self, problem, best.status, iterations=best.iterations,
                             converged_at=best.converged_at, trace_energy=np.array(best.trace_energy),
                             trace_acceptable=np.array(best.trace_acceptable, dtype=bool),
                             build_s=build_s, solve_s=sw.s - build_s, info=info, **plan)


def _sensors(game, action) -> list[int]:
    """The sensors of one robot's action (a route in oracle mode, a table row otherwise)."""
    if getattr(game, "over_routes", False):
        return [int(s) for s in action]
    row = game.seqs[int(action)]
    return [int(s) for s in row[row < game.M]]


def _changes(game, current, reply) -> bool:
    if getattr(game, "over_routes", False):
        return tuple(current) != tuple(reply)
    return int(current) != int(reply)


def argmax_keep(u: np.ndarray, current: int, rng: np.random.Generator, tol: float = 1e-12) -> int:
    """Best reply: keep ``current`` if it is among the maximisers, else a random maximiser."""
    best = u.max()
    thresh = best - tol * max(1.0, abs(best))
    if u[current] >= thresh:
        return int(current)
    ties = np.flatnonzero(u >= thresh)
    return int(ties[0] if len(ties) == 1 else rng.choice(ties))


def keep_or_switch(current, current_value: float, best, best_value: float, tol: float = 1e-12):
    """Oracle mode's :func:`argmax_keep`: keep ``current`` if its value is within ``tol`` of the best.

    The relative tolerance is ``argmax_keep``'s; the best route comes from the oracle, whose tie
    order (value, then fewer sensors, then sensor indices) replaces the table's random choice.
    """
    thresh = best_value - tol * max(1.0, abs(best_value))
    return tuple(current) if current_value >= thresh else tuple(best)
