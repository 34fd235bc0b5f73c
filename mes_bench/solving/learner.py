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

Penalty ``C`` of the marginal utility: ``penalty`` is a multiple of the instance's
*sensor cost scale* ``s`` (:func:`sensor_cost_scale`: the energy of the dearest sensor's
cheapest single-sensor tour), so it means the same on small and large maps. ``penalty_schedule="anneal"`` ramps ``C`` linearly from
``penalty_start x s`` to ``penalty x s`` over the first ``penalty_ramp`` iterations (at
most half of ``max_iter``); a large final ``C`` keeps coverage while a small early one
lets robots trade sensors.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from mes_bench.solving.base import SolverBase
from mes_bench.solving.contract import Budget, Stopwatch, make_solution
from mes_bench.solving.restarts import best_of_runs, plan_better
from mes_bench.solving.stop import Deadline, StoppingRule
from mes_bench.game import UTILITIES, Game
from mes_bench.problem import Problem, sensor_cost_scale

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
}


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
    stop_at_equilibrium = False
    defaults = dict(LEARNER_DEFAULTS)

    def __init__(self, **options):
        super().__init__(**options)
        o = self.options
        if o.get("utility", "marginal") not in UTILITIES:
            raise ValueError(f"solver {self.name!r}: unknown utility {o['utility']!r}; known: {', '.join(UTILITIES)}")
        if o["penalty_schedule"] not in ("anneal", "fixed"):
            raise ValueError(f"solver {self.name!r}: penalty_schedule must be 'anneal' or 'fixed'")
        for key in ("max_iter", "patience", "restarts"):
            if int(o[key]) < 1:
                raise ValueError(f"solver {self.name!r}: {key} must be >= 1, got {o[key]}")
        if not float(o["penalty"]) >= 0:
            raise ValueError(f"solver {self.name!r}: penalty must be >= 0")

    # -- to implement ------------------------------------------------------------------------
    def start(self, game: Game, a0: np.ndarray, rng: np.random.Generator, *, max_iter: int) -> dict:
        """Learner state for a run starting at joint action ``a0`` (``max_iter``: the run's cap)."""
        return {}

    def step(self, game: Game, a: np.ndarray, state: dict, t: int, rng: np.random.Generator) -> np.ndarray:
        """The next joint action (iteration ``t = 1, 2, ...``)."""
        raise NotImplementedError

    def run_stats(self, state: dict) -> dict:
        """Statistics of a finished run for ``info`` (the kept run's)."""
        return {}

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

    def initial(self, game: Game, rng: np.random.Generator) -> np.ndarray:
        return rng.integers(game.n, size=game.N)

    def run_once(self, game: Game, rng: np.random.Generator, max_iter: int, patience: int,
                 scale: float, deadline: Deadline) -> Run:
        game.penalty = self.penalty_at(0, scale, max_iter)
        a = self.initial(game, rng)
        state = self.start(game, a, rng, max_iter=max_iter)
        run = Run(a.copy(), 0, 0, False)
        rule = StoppingRule(max_iter, patience, deadline, settle=self.settle_iteration(max_iter),
                            equilibrium=(lambda: game.is_nash(a)) if self.stop_at_equilibrium else None)
        for t in range(1, max_iter + 1):
            game.penalty = self.penalty_at(t, scale, max_iter)
            new = np.asarray(self.step(game, a, state, t, rng), dtype=np.int64)
            run.trace_energy.append(game.energy(new))
            run.trace_acceptable.append(game.acceptable(new))
            changed = not np.array_equal(new, a)
            if changed:
                run.converged_at = t
            a = new
            run.iterations = t
            run.status = rule.update(t, changed)
            if run.status is not None:
                break
        run.converged = run.status == "converged"
        run.stats = self.run_stats(state)
        run.actions = a
        run.energy = game.energy(a)
        run.acceptable = game.acceptable(a)
        return run

    def solve(self, problem: Problem, *, seed: int, budget: Budget):
        o = self.options
        max_iter = int(budget.max_iter or o["max_iter"])
        rng = np.random.default_rng(seed)
        deadline = Deadline(budget.time_limit_s)
        with Stopwatch() as sw:
            scale = sensor_cost_scale(problem)
            game = Game(problem, o["utility"], penalty=0.0)
            build_s = sw.elapsed()
            best, runs = best_of_runs(
                int(o["restarts"]),
                lambda k: self.run_once(game, np.random.default_rng(rng.integers(2**63)), max_iter,
                                        int(o["patience"]), scale, deadline),
                lambda new, old: plan_better(new.acceptable, new.energy, old.acceptable, old.energy),
                deadline)
        game.penalty = self.penalty_at(max_iter, scale, max_iter)
        info = {"utility": o["utility"], "nash": game.is_nash(best.actions), "restarts_run": len(runs),
                "restarts_acceptable": int(sum(r.acceptable for r in runs)),
                "penalty_final_j": self.penalty_at(max_iter, scale, max_iter),
                "sensor_cost_scale_j": scale, "total_iterations": int(sum(r.iterations for r in runs)),
                **best.stats}
        return make_solution(self, problem, best.status, best.actions, iterations=best.iterations,
                             converged_at=best.converged_at, trace_energy=np.array(best.trace_energy),
                             trace_acceptable=np.array(best.trace_acceptable, dtype=bool),
                             build_s=build_s, solve_s=sw.s - build_s, info=info)


def argmax_keep(u: np.ndarray, current: int, rng: np.random.Generator, tol: float = 1e-12) -> int:
    """Best reply: keep ``current`` if it is among the maximisers, else a random maximiser."""
    best = u.max()
    thresh = best - tol * max(1.0, abs(best))
    if u[current] >= thresh:
        return int(current)
    ties = np.flatnonzero(u >= thresh)
    return int(ties[0] if len(ties) == 1 else rng.choice(ties))
