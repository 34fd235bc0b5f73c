"""The coalition-br solver: restarts of pair descent with kicks, in table or oracle mode."""

from __future__ import annotations

import math

import numpy as np

from mes_bench.problem import nearest_sets, sensor_cost_scale
from mes_bench.routes import turns as turns_mod
from mes_bench.routes.budgets import Penalty
from mes_bench.routes.sets import warmup_kernels
from mes_bench.solving.actions import actions_mode, actions_skip, check_actions_option
from mes_bench.solving.base import SolverBase, skip_reason
from mes_bench.solving.contract import Budget, Stopwatch, make_solution
from mes_bench.solving.learner import LEARNER_DEFAULTS
from mes_bench.solving.restarts import best_of_runs
from mes_bench.solving.stop import Deadline
from mes_bench.solvers import _ruin
from mes_bench.solvers.coalition_br.common import GAIN_TOL, neighbour_pairs, pair_layout
from mes_bench.solvers.coalition_br.oracle import OraclePricer
from mes_bench.solvers.coalition_br.oracle_kernel import warmup as oracle_warmup
from mes_bench.solvers.coalition_br.store import warmup as store_warmup
from mes_bench.solvers.coalition_br.params import RUIN_REGRET, RUIN_STRINGS, Params
from mes_bench.solvers.coalition_br.run import Run, projection
from mes_bench.solvers.coalition_br.table import TABLE_MAX_SENSORS, TablePricer, table_descend, table_price


#: Where each option's default comes from (``info["parameters_from"]``): the ruin stage's temperatures,
#: share and removal sizes were chosen by a committed script on some library families and checked on the
#: others; the rest
#: are the solver's own defaults, not tuned on an instance.
PARAMETER_SOURCES = {
    "ruin_t0": "scripts/tune_ruin.py (tuned on clustered, uniform, heavy, light; checked on depot, ring, tight, "
               "long: docs/ruin-tuning.md)",
    "ruin_t1": "scripts/tune_ruin.py (as ruin_t0)",
    "ruin_share": "docs/coalition-br.md, one chain that fills the clock (measured on clustered_67x200, "
                  "uniform_67x200: training families); scripts/tune_ruin.py --removal with ruin_q (the training "
                  "families' choice lost on the test families: docs/ruin-removal.md)",
    "ruin_q": "scripts/tune_ruin.py --removal (as ruin_share: docs/ruin-removal.md)",
    "ruin_fill": "docs/coalition-br.md (as ruin_share)",
    "ruin_runs": "docs/coalition-br.md: runs on the time left (an equal split, tuned by scripts/tune_ruin.py --runs "
                 "on clustered, uniform, heavy, light, did not beat one run on depot, ring, tight, long: docs/ruin-runs.md)",
    "ruin_granular": "scripts/tune_ruin.py --costs (tuned on clustered, uniform, heavy, light at 80-250 sensors; "
                     "checked on depot, ring, tight, long: docs/ruin-costs.md)",
    "ruin_costs": "scripts/tune_ruin.py --stages with ruin_turns_from (tuned on clustered, uniform, heavy, light "
                  "at 80-250 sensors; checked on depot, ring, tight, long, budget, mule: docs/ruin-stages.md)",
    "ruin_turns_from": "scripts/tune_ruin.py --stages (as ruin_costs: docs/ruin-stages.md; tuned again, the training "
                       "choice 0.5 lost on the test families: docs/ruin-stages-retune.md)",
    "ruin_race": "scripts/tune_ruin.py --race (two raced chains won on clustered, uniform, heavy, light and lost on "
                 "depot, ring, tight, long, budget, mule: one chain kept; docs/ruin-race.md)",
    "ruin_race_at": "docs/ruin-race.md (not tuned: used only with ruin_race > 1)",
    "ruin_steps": "scripts/tune_ruin.py --steps (2,000 a sensor won on clustered, uniform, heavy, light at 80-250 "
                  "sensors and held on depot, ring, tight, long, budget, mule: docs/ruin-steps.md; 1,000 and 500 did not beat it: "
                  "docs/ruin-steps-short.md)",
    "ruin_removal": "scripts/tune_ruin.py --strings (strings on half of the steps tied the radial ruin's median on "
                    "clustered, uniform, heavy, light and halved its worst gap, 1.43% against 3.20%; on depot, ring, "
                    "tight, long, budget, mule median 0.52% against 0.48%, worst 1.78% against 2.23%: "
                    "docs/ruin-strings.md)",
    "ruin_recreate": "scripts/tune_ruin.py --recreate (regret-2 and the mix lost on clustered, uniform, heavy, light: "
                     "median 0.15% and 0.12% against 0.04%: docs/ruin-recreate.md)",
    "ruin_budgets": "scripts/tune_ruin.py --budgets (soft budgets lost on the budget family, 1.32% against 0.87%: "
                    "docs/ruin-budgets.md)",
}
#: Bytes per sensor pair the ruin stage holds at most: the oracle's pair bounds and their finite copy
#: (:meth:`~mes_bench.routes.sets.SetCosts.pair_bounds`), the copy with the stops, the neighbour sort's
#: copy and its int64 order (:func:`~mes_bench.solvers._ruin.nearest_first`), float64 each, with a margin
#: for the bounds' temporaries (checked against a tracemalloc peak: tests/solvers/test_ruin.py).
RUIN_PAIR_BYTES = 64
#: ``ruin_runs = "auto"``: the most runs from the nearest start, each on the time the runs before it left
#: (the first has the whole clock; a run that ends early leaves the rest to the next).
MAX_RUNS = 16
#: ``"auto"``: the runs end once this many in a row end on the best plan found before them (one was not
#: enough: on clustered_27x80 and heavy_27x80 at 10 s the second run re-found the first's plan, 0.31-0.41%
#: above the best-known one, where five runs of an equal split reached 0.09-0.12%).
AGREE = 2
#: ``ruin_costs = "auto"`` builds the turn table (:mod:`mes_bench.routes.turns`) where the planner predicts it
#: within this share of the ruin stage's time (its own ``segment_s`` is a cautious estimate: 1e-4 s a
#: segment predicts 0.1 s for a table that takes about 25 ms, so it is built from a budget of about 1 s)
TURNS_SHARE = 0.15
#: ... and, without a time limit, within this many seconds.
TURNS_MAX_S = 2.0


def ruin_penalty(problem, D, H, turns=None) -> Penalty | None:
    """The budgets as the ruin stage prices them on the bounds (with ``turns``, on the turn-aware costs), or
    ``None`` without budgets: each scaled by the instance's ratio of that cost to exact energy
    (:func:`~mes_bench.solvers._ruin.bound_ratio`), since
    budgets compared with the bounds as they are would let the stage end on plans whose exact tours break
    them, which the exact pair descent often cannot repair (a robot over budget whose partners are all
    near theirs)."""
    penalty = Penalty.of(problem)
    if penalty is None:
        return None
    return Penalty(penalty.budget * _ruin.bound_ratio(problem, D, H, turns), penalty.charge, penalty.weight)


def calibrated_penalty(problem, previous: Penalty, sets, energies, turns=None) -> Penalty:
    """The ruin stage's budgets after a run, calibrated on the run's exact plan: robot ``r`` flying a tour
    gets ``B_r`` times that tour's own ratio of bound to exact energy (at most 1), the others keep theirs.

    :func:`ruin_penalty`'s single ratio is the nearest plan's mean; a tour whose ratio is above it (few
    turns) is held below its budget on the bounds, one whose ratio is below it is let over (on
    ``budget_27x80`` every seed ended on the same plan 1.77% above the optimum). The next run prices
    each robot's budget as its last tour did: a statistic of the plan, not a tuned constant. With ``turns``
    the ratio is the turn-aware cost's (not clipped at 1: that cost is no bound)."""
    D, H = problem.oracle.set_costs.pair_bounds()
    _, bound = _ruin.insertion_bounds(problem, D, H, sets, turns)
    B = problem.batteries_j
    flown = np.array([len(t) > 0 for t in sets]) & np.isfinite(B) & (energies > 0)
    budget = previous.budget.copy()
    ratio = bound[flown] / energies[flown]
    budget[flown] = B[flown] * (ratio if turns is not None else np.minimum(1.0, ratio))
    return Penalty(budget, previous.charge, previous.weight)


class CoalitionBR(SolverBase):
    name = "coalition-br"
    kind = "local-search"
    description = "two-robot coalitional best response (pairwise re-split; two-route exchange) with kicks"
    needs_table = False
    prefers_table = True
    honours_budgets = True  # budgets penalise the costs (mes_bench.routes.budgets.Penalty); a plan over one is flagged
    defaults = {"penalty": LEARNER_DEFAULTS["penalty"], "max_iter": LEARNER_DEFAULTS["max_iter"], "restarts": 15,
                "kicks": 2, "kick_robots": 3, "neighbours": 10, "presolve": "none", "actions": "auto",
                "start": "nearest", "nearest_kicks": None, "keep_kicking": "auto", "ruin_steps": 2000,
                "ruin_chains": 1, "ruin_t0": 0.4, "ruin_t1": 0.002, "ruin_q": (5, 15), "ruin_share": 0.8,
                "ruin_fill": True, "ruin_runs": "auto", "ruin_costs": "auto",
                "ruin_granular": "auto", "ruin_turns_from": 0.75, "ruin_race": 1, "ruin_race_at": 0.3,
                "ruin_budgets": "charge", "ruin_removal": "mixed", "ruin_recreate": "greedy"}

    def extra_memory_bytes(self, sizes, *, table: bool = True) -> int:
        """With the ruin stage, beyond the run's rule for what the solver reads: the stage's sensor-pair
        arrays (:data:`RUIN_PAIR_BYTES`), its chunks of uniforms (:func:`~mes_bench.solvers._ruin.chunk_bytes`),
        the regret recreate's scratch rows (:func:`~mes_bench.solvers._ruin.regret_bytes`) and, unless it prices on the bounds alone, the turn table's node-pair arrays
        (:func:`mes_bench.routes.turns.table_bytes`)."""
        rp = self.params.ruin
        if rp is None:
            return 0
        N, M = sizes.n_robots, sizes.n_sensors
        turns = 0 if rp.costs == "bounds" else turns_mod.table_bytes(N, M)
        strings, regret = RUIN_STRINGS[rp.removal], RUIN_REGRET[rp.recreate]
        draws = _ruin.chunk_bytes(rp.q[0], rp.q[1], sizes.m_max, M, strings, regret)
        scratch = _ruin.regret_bytes(rp.q[0], rp.q[1], sizes.m_max, M, N, strings, regret, rp.granular_for(sizes.m_max))
        return int(RUIN_PAIR_BYTES * M * M + draws + scratch + turns)

    def __init__(self, **options):
        super().__init__(**options)
        #: the options, checked once (:class:`~mes_bench.solvers.coalition_br.params.Params`)
        self.params = Params.from_options(self.name, self.options)
        check_actions_option(self)

    @classmethod
    def warmup(cls) -> None:
        warmup_kernels()  # the compiled pool bounds of the oracle pricer, its store and its descent
        store_warmup()
        oracle_warmup()
        _ruin.warmup()
        z = np.zeros(1, dtype=np.int64)  # the table pricer's kernels, both lookups
        for dense in (True, False):
            look = (np.zeros((1, 2)), dense, np.array([0, 1], dtype=np.int32), np.array([0, 1], dtype=np.int64),
                    np.array([0, 1], dtype=np.int64))
            table_price(z, z, np.ones(1, dtype=np.int64), np.zeros(1), *look, 1, 1, np.zeros(1), z.copy(), z.copy())
            table_descend(z, z, np.ones(1, dtype=np.int64), np.zeros(1), np.zeros(1), z.copy(), z.copy(), *look, 1, 1,
                           GAIN_TOL, 1, 1, z.copy(), z.copy(), np.zeros(1), np.zeros(1))

    def skip(self, problem):
        reason = actions_skip(self, problem)
        if reason is not None:
            return reason
        if actions_mode(self, problem) == "table" and problem.n_sensors > TABLE_MAX_SENSORS:
            return (f"coalition-br in table mode handles at most {TABLE_MAX_SENSORS} sensors (64-bit sensor "
                    f"sets), got {problem.n_sensors}; use actions=oracle")
        if self.params.presolve in ("bounds", "ruin") and problem.oracle is None:
            return (f"coalition-br with presolve={self.params.presolve} needs the route oracle (segment bounds), "
                    "which this problem has not")
        if self.params.ruin is not None and self.params.ruin.costs == "turns" \
                and math.isinf(turns_mod.predicted_s(problem.oracle)):
            return (f"ruin_costs = turns needs a planner of {', '.join(turns_mod.POSE_PLANNERS)} (turn surcharges "
                    f"from relative poses), got {getattr(problem.oracle.planner, 'name', '?')}; use ruin_costs = bounds")
        return None

    def ruin_turns(self, problem, deadline):
        """``(table, why)``: the :class:`~mes_bench.routes.turns.TurnTable` the ruin stage prices tours with, or
        ``None`` (the bounds alone), and why. ``ruin_costs = "auto"``: the table where the planner prices
        poses (:data:`~mes_bench.routes.turns.POSE_PLANNERS`) and predicts it (``segment_s`` a segment) within
        :data:`TURNS_SHARE` of the stage's time, or within :data:`TURNS_MAX_S` without a limit: a decision
        from the planner's own estimate and the budget, not the clock."""
        rp = self.params.ruin
        if rp is None or rp.costs == "bounds":
            return None, "ruin_costs = bounds" if rp is not None else "no ruin stage"
        predicted = turns_mod.predicted_s(problem.oracle)
        if math.isinf(predicted):
            return None, (f"the {getattr(problem.oracle.planner, 'name', '?')} planner: turn surcharges need one of "
                          f"{', '.join(turns_mod.POSE_PLANNERS)}")
        left = deadline.remaining()
        room = TURNS_MAX_S if math.isinf(left) else TURNS_SHARE * rp.share * left
        if rp.costs == "auto" and predicted > room:
            return None, f"the table is predicted to take {predicted:.3g} s, more than {room:.3g} s"
        return turns_mod.turn_table(problem.oracle), "turn surcharges"

    def staged(self, turns) -> bool:
        """Whether the ruin stage's chains begin on the bounds alone and take the turn surcharges later."""
        return turns is not None and self.params.ruin is not None and self.params.ruin.turns_from > 0

    def ruin_penalties(self, problem, turns=None) -> tuple:
        """The budgets the ruin stage prices, one per kind of its steps' costs: ``(first, turn-aware)``
        (:func:`ruin_penalty`; the second ``None`` unless the chains are staged, :meth:`staged`)."""
        D, H = problem.oracle.set_costs.pair_bounds()
        if self.staged(turns):
            return ruin_penalty(problem, D, H), ruin_penalty(problem, D, H, turns)
        return ruin_penalty(problem, D, H, turns), None

    def calibrated_penalties(self, problem, previous: tuple, sets, energies, turns=None) -> tuple:
        """:func:`calibrated_penalty` of each of :meth:`ruin_penalties`' budgets (there are budgets), on its own
        costs."""
        first, later = previous
        if later is None:
            return calibrated_penalty(problem, first, sets, energies, turns), None
        return (calibrated_penalty(problem, first, sets, energies),
                calibrated_penalty(problem, later, sets, energies, turns))

    def ruin(self, problem, deadline, penalty=None, turns=None):
        """The ``presolve = "ruin"`` stage, ``start, rng -> (sets, counters)`` (package docstring), or ``None``.

        ``penalty``: the budgets the stage prices, a pair (:meth:`ruin_penalties` by default;
        :meth:`calibrated_penalties` between the nearest runs); ``turns``: the turn surcharges it adds to
        the bounds (:meth:`ruin_turns`), from ``ruin_turns_from`` of each chain on."""
        rp = self.params.ruin
        if rp is None:
            return None
        D, H = problem.oracle.set_costs.pair_bounds()
        steps = rp.steps * problem.n_sensors
        penalty = self.ruin_penalties(problem, turns) if penalty is None else penalty
        if problem.oracle.dwell_j is not None:  # v2 stops: half of each stop on each leg at it, so a tour's cost
            w = problem.oracle.dwell_j[:problem.n_sensors]  # holds its stops (the bounds stay symmetric)
            D, H = D + 0.5 * (w[:, None] + w[None, :]), H + 0.5 * w[None, :]

        def stage(start, rng):
            # at most a share of the time left: the exact descent needs the rest
            left = deadline.remaining()
            clock = Deadline(None if math.isinf(left) else rp.share * left)
            return _ruin.ruin_and_recreate(D, H, problem.m_max, start, rng, steps, t0=rp.t0, t1=rp.t1,
                                           qmin=rp.q[0], qmax=rp.q[1], chains=rp.chains, deadline=clock, fill=rp.fill,
                                           penalty=penalty[0], turns=turns, turns_from=rp.turns_from,
                                           turns_penalty=penalty[1], granular=rp.granular_for(problem.m_max),
                                           race=rp.race, race_at=rp.race_at, soft=rp.budgets == "soft",
                                           strings=RUIN_STRINGS[rp.removal], regret=RUIN_REGRET[rp.recreate])

        stage.penalty = penalty
        return stage

    def nearest_runs(self, problem, deadline) -> int:
        """Runs from the nearest start: ``ruin_runs`` (the clock split equally), or under ``"auto"`` up to
        :data:`MAX_RUNS`, each on the time the runs before it left, ending once one ends on the best plan
        found before it (two independent runs agree: the next would most likely too). One without a
        limit, without the ruin stage, or with random restarts (which then are the runs)."""
        rp = self.params.ruin
        if rp is None:
            return 1
        if rp.runs is not None:
            return rp.runs
        return 1 if deadline.limit_s is None or self.params.restarts else MAX_RUNS

    def solve(self, problem, *, seed: int, budget: Budget):
        p = self.params
        reason = skip_reason(self, problem)
        if reason is not None:
            return make_solution(self, problem, "skipped", None, info={"reason": reason})
        mode = actions_mode(self, problem)
        N, M, K = problem.n_robots, problem.n_sensors, problem.m_max
        max_moves = int(budget.max_iter or p.max_iter) * N
        rng = np.random.default_rng(seed)
        deadline = Deadline(budget.time_limit_s)
        with Stopwatch() as sw:
            pricer = TablePricer(problem) if mode == "table" else OraclePricer(problem)
            pricer.deadline = deadline
            presolve = None
            if p.presolve_used(mode):
                presolve = pricer if mode == "oracle" else OraclePricer(problem)
            turns, turns_why = self.ruin_turns(problem, deadline)
            ruin = self.ruin(problem, deadline, turns=turns)
            I, J = neighbour_pairs(problem, p.neighbours)
            layout = pair_layout(I, J, N)
            build_s = sw.elapsed()
            # start "nearest": one run more, first, from the nearest-robot sets, with a generator of its
            # own (spawned: the random restarts draw exactly what they drew without it)
            first = nearest_sets(problem) if p.start == "nearest" else None
            extra = self.nearest_runs(problem, deadline) if first is not None else 0
            # spawned children do not move rng's stream; the first is the same as spawn(1)'s
            first_rng, more_rng = rng.spawn(2)
            # the nearest runs after the first (ruin_runs): generators of their own, first_rng's draws unchanged
            nearest_rngs = [first_rng, *first_rng.spawn(extra - 1)] if extra > 1 else [first_rng]

            restarts = p.restarts
            keep = p.keep_kicking == "auto" and deadline.limit_s is not None
            kept = []

            stages = {"penalty": getattr(ruin, "penalty", None)}  # budgets: the ruin stage's, calibrated per run

            def one_run(k):
                if k < extra:  # run k of the nearest runs: the time left ("auto") or an equal share of it
                    left = deadline.remaining()
                    split = p.ruin is not None and p.ruin.runs is not None
                    clock = deadline if extra == 1 or not split or math.isinf(left) else Deadline(left / (extra - k))
                    pricer.deadline = clock
                    out = Run(pricer, I, J, N, M, K, nearest_rngs[k], max_moves, p.nearest_kicks, p.kick_robots,
                              clock, presolve, start=first, ruin=self.ruin(problem, clock, stages["penalty"], turns),
                              layout=layout,
                              extend=projection(restarts, deadline, kept) if keep and k == extra - 1 else None
                              ).result()
                    if stages["penalty"] is not None and stages["penalty"][0] is not None and k < extra - 1 \
                            and out.get("sets") is not None:
                        sets = pricer.to_sets(out["sets"])  # the next nearest run's budgets, from this plan
                        energies = problem.oracle.set_costs.energy([(r, tuple(sorted(t))) for r, t in enumerate(sets)])
                        stages["penalty"] = self.calibrated_penalties(problem, stages["penalty"], sets, energies, turns)
                    return out
                pricer.deadline = deadline
                return Run(pricer, I, J, N, M, K, np.random.default_rng(rng.integers(2**63)), max_moves,
                           p.kicks, p.kick_robots, deadline, presolve, ruin=ruin, layout=layout).result()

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
                run = Run(pricer, I, J, N, M, K, more_rng, max_moves, 0, p.kick_robots, deadline,
                          None, start=pricer.to_sets(best["sets"]), layout=layout,
                          extend=lambda: True)  # the clock ends it
                return run.result

            def agreed(runs):
                """``ruin_runs = "auto"``: the nearest runs end once :data:`AGREE` runs in a row end on the
                best plan found before them."""
                if p.ruin is None or p.ruin.runs is not None or not AGREE < len(runs) <= extra:
                    return False
                before = min(r["energy"] for r in runs[:-AGREE])
                return all(abs(r["energy"] - before) <= 1e-9 * max(1.0, abs(before)) for r in runs[-AGREE:])

            best, runs = best_of_runs(restarts + extra, one_run, better, deadline, then=go_on, stop=agreed)
            pricer.deadline = deadline
        sets = pricer.to_sets(best["sets"])
        info = {"restarts_run": len(runs), "nearest_runs": extra, "moves": best["moves"], "presolve_moves": best["presolve_moves"],
                "presolve": presolve is not None or ruin is not None, "kicks_run": best["kicks"],
                "kicks_accepted": best["accepted"], "utility": "marginal", "actions": mode,
                "start": "nearest" if first is not None else "random",
                "kept_kicking": bool(kept), "pairs": int(len(I)), **best["ruin"],
                **({"ruin_costs": "turns" if turns is not None else "bounds", "ruin_costs_why": turns_why}
                   if p.ruin is not None else {}),
                "parameters": {k: (list(v) if isinstance(v, tuple) else v) for k, v in sorted(self.options.items())},
                "parameters_from": {k: ("given" if self.options[k] != self.defaults[k] else
                                        PARAMETER_SOURCES.get(k, "default"))
                                    for k in sorted(self.options) if k in self.defaults}}
        # the penalty only serves the Nash check (sensor_cost_scale plans every single-sensor tour: 0.5 s
        # of a cold 50 x 200 oracle, after the deadline), so it is computed only where the check runs
        if mode == "table":
            actions = pricer.tours(best["sets"])
            from mes_bench.game import Game

            penalty = p.penalty * sensor_cost_scale(problem)
            info["nash"] = Game(problem, "marginal", penalty=penalty).is_nash(actions)
            plan = {"actions": actions}
        else:
            tours = best.get("orders") or pricer.orders(sets)  # "orders": the run's clock ran out first
            # exact through best_routes, whose labelling plans many segments at scale: checked where
            # a table could exist, else None (not checked)
            info["nash"] = pricer.is_nash(sets, p.penalty * sensor_cost_scale(problem)) \
                if M <= TABLE_MAX_SENSORS and not deadline.expired() else None
            info.update(pricer.stats())
            plan = {"tours": tours}
        trace = np.array(best["trace"])
        # with budgets the trace holds penalised costs: a point is a plan within every budget only where
        # nothing was penalised, which the trace does not record, so only the final plan is judged
        return make_solution(self, problem, best["status"], **plan, iterations=len(trace),
                             converged_at=best["converged_at"], trace_energy=None if problem.has_budgets else trace,
                             trace_acceptable=None if problem.has_budgets else np.ones(len(trace), dtype=bool),
                             build_s=build_s, solve_s=sw.s - build_s, info=info)
