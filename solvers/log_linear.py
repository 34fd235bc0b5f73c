"""Log-linear learning: one player at a time revises with a logit (Gibbs) choice.

An iteration is a sweep: every player revises once, in a seeded random order, each
seeing the revisions made before it. The reviser picks ``x`` with probability
proportional to ``exp(U_i(x, a_{-i}) / T_t)``. Temperature schedule: geometric from
``temp_start x s`` to ``temp_end x s`` over ``max_iter`` sweeps, ``s`` the instance's
sensor cost scale (:func:`mes_bench.problem.sensor_cost_scale`), over the first 80% of
the sweeps: hot enough early to leave poor partitions; the last 20% are at zero
temperature (best replies, the current action kept on ties), so the run freezes at a
pure Nash equilibrium instead of flipping between near-ties. In an exact potential game (the
``marginal`` utility) the stationary distribution at temperature ``T`` is the Gibbs
distribution of the potential, so as ``T -> 0`` the stochastically stable states are
the potential's maximisers (Blume 1993; Marden and Shamma 2012).

Oracle mode (``actions``, :mod:`mes_bench.solving.learner`), every utility reading.
**Approximation** (option ``top_k``, default 8): the logit choice is over the reviser's
``top_k`` best routes against the others' current routes (exact, from the route oracle:
:meth:`mes_bench.game.RouteGame.top_routes`) and its current route, not over every action; the
mass of the other actions is lost, which matters while the temperature is high. The candidates
are taken in table-row order (:func:`mes_bench.game.routes.rank`) and the draw uses one uniform
number, as ``rng.choice`` over all rows does, so both modes make the same draw whenever the
candidates hold nearly all of the Gibbs mass, and the later draws stay in step (the sweep order
is the same ``rng.permutation``). The zero-temperature sweeps are exact best replies (current
route kept on ties; the oracle's tie order among other maximisers). Under the paper's readings
the values use ``P_hat`` where ``P_i`` is not computed exactly (:mod:`mes_bench.game.routes`).
"""

from __future__ import annotations

import numpy as np

from mes_bench.game.routes import rank
from mes_bench.problem import sensor_cost_scale
from mes_bench.solving.learner import LEARNER_DEFAULTS, Learner, argmax_keep, keep_or_switch


class LogLinear(Learner):
    stop_at_equilibrium = True
    name = "log-linear"
    description = "log-linear learning (asynchronous logit revisions, annealed temperature)"
    defaults = {**LEARNER_DEFAULTS, "temp_start": 0.05, "temp_end": 0.0005, "top_k": 8}

    def __init__(self, **options):
        super().__init__(**options)
        top_k = self.options["top_k"]
        if isinstance(top_k, bool) or not isinstance(top_k, int) or top_k < 1:
            raise ValueError(f"solver {self.name!r}: top_k must be an integer >= 1, got {top_k!r}")

    def start(self, game, a0, rng, *, max_iter):
        return {"scale": sensor_cost_scale(game.problem), "max_iter": max_iter}

    def temperature(self, t: int, scale: float, max_iter: int) -> float:
        """Temperature (J) of sweep ``t`` of ``max_iter``; 0 in the final 20% of the sweeps."""
        o = self.options
        anneal = max(int(0.8 * int(max_iter)), 2)
        if t > anneal:
            return 0.0
        frac = (t - 1) / (anneal - 1)
        return scale * float(o["temp_start"]) * (float(o["temp_end"]) / float(o["temp_start"])) ** frac

    def step(self, game, a, state, t, rng):
        a = a.copy()
        T = self.temperature(t, state["scale"], state["max_iter"])
        for i in rng.permutation(game.N):
            u = game.utilities(i, a)
            if T == 0.0:
                a[i] = argmax_keep(u, int(a[i]), rng)
                continue
            z = np.exp((u - u.max()) / T)
            a[i] = int(rng.choice(game.n, p=z / z.sum()))
        return a

    def step_routes(self, game, a, state, t, rng):
        a = list(a)
        T = self.temperature(t, state["scale"], state["max_iter"])
        k = int(self.options["top_k"])
        order = [int(i) for i in rng.permutation(game.N)]
        window, fetched_to, hits0, size = state.get("window", 1), 0, None, 0
        for pos, i in enumerate(order):
            if game.rule.linear and pos == fetched_to:
                if hits0 is not None:  # were the last prefetched answers used?
                    window = min(game.N, 2 * window) if game.counters["cache_hits"] - hits0 >= size else 1
                size = len(order[pos:pos + window])
                self._prefetch(game, a, order[pos:pos + window], 0 if T == 0.0 else k)
                hits0, fetched_to = game.counters["cache_hits"], pos + size
            if T == 0.0:
                best, value, cur = game.best_reply(i, a)
                a[i] = keep_or_switch(a[i], cur, best, value)
                continue
            cands = dict(game.top_routes(i, a, k))
            if a[i] not in cands:
                cands[a[i]] = game.utility_of(i, a[i], a)
            routes = sorted(cands, key=lambda r: rank(r, game.M, game.m_max))
            u = np.array([cands[r] for r in routes])
            z = np.exp((u - u.max()) / T)
            a[i] = routes[int(rng.choice(len(routes), p=z / z.sum()))]
        state["window"] = window
        return tuple(a)

    @staticmethod
    def _prefetch(game, a, robots, k: int) -> None:
        """Price the next revisers of the sweep in one oracle call, against the current routes.

        The queries are exactly those the revisers will make (best replies when ``k = 0``, else
        the top ``k``), and answers are cached by prize vector: a prefetched answer is used
        exactly when the reviser's prizes are still the prefetched ones, nothing is
        approximated. A reviser's prizes change when an earlier one's move changes its ``g``
        terms, so the window (the revisers priced together) doubles while the prefetched
        answers are all used and falls back to one reviser when some are not.
        """
        terms = game.sensor_terms(game.others_all(a))
        if k == 0:
            game.best_linear(a, terms, game.penalty, robots)
        else:
            game.top_linear(robots, terms[robots], game.penalty, k)
