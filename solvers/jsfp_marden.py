"""JSFP with inertia of Marden, Arslan and Shamma (IEEE TAC 2009), and its fading-memory variant.

Each player keeps ``V_i(x)``, the average utility action ``x`` would have earned against
the others' actual play: ``V <- (t-1)/t V + 1/t U_i(x, a_{-i}(t))``, or with fading
memory ``V <- rho U + (1 - rho) V`` (see :func:`average_utilities` for how the memory
follows a ramping penalty). If its last action is a best reply to ``V`` it
repeats it; otherwise, with probability ``alpha``, it switches to a best reply (ties:
seeded random) and keeps its action with probability ``1 - alpha``. Marden et al. prove
almost-sure convergence to a pure Nash equilibrium in generalized ordinal potential
games (no ties among utilities), for ``0 < alpha < 1``; both variants share it.

Oracle mode (``actions``, :mod:`mes_bench.solving.learner`), ``marginal`` utility only: the memory
is the table mode's average per-sensor terms (:func:`average_terms`, the same update), and
``V_i`` is a prize-collecting route value with prizes ``C_t avg g``, so each robot's best reply
to its memory is exact through the route oracle (all robots in one call). The draws are the
table mode's (one uniform per robot not at a best reply, in robot order), so both modes follow
the same trajectory for a seed, ties apart (among several best replies other than the current
one the oracle's tie order replaces the seeded random choice, which also shifts the later
draws). The paper's readings have no oracle mode (the averaged utilities are not linear in the
sensors); :meth:`skip` says so.
"""

from __future__ import annotations

import numpy as np

from mes_bench.solving.learner import LEARNER_DEFAULTS, Learner

TIE = 1e-12
#: Why the JSFPs have no oracle mode under the paper's readings.
ORACLE_REASON = ("averaged utilities under the paper's readings are not linear in the sensors "
                 "(the table mode averages whole utility vectors)")


def average_utilities(game, a, state, weight: float) -> list[np.ndarray]:
    """Update the players' utility memory with joint action ``a``; return each player's ``V``.

    ``V_i(x)`` is the weighted average of ``U_i(x, a_{-i}(t))`` over the past plays. For the
    ``marginal`` utility the memory holds the average per-sensor terms ``g(s)`` instead
    and ``V_i = -E_i + C_t sum_{s in x} avg g(s)`` is formed with the *current* penalty:
    identical to averaging utilities while ``C`` is constant, and it keeps the memory
    meaningful while the penalty ramps up (utilities earned under a smaller ``C`` would
    otherwise linger in the average).
    """
    c = game.counts(a)
    marginal = game.rule.linear
    if state["memory"] is None:
        state["memory"] = np.zeros((game.N, game.M if marginal else game.n))
    mem = state["memory"]
    values = []
    for i in range(game.N):
        if marginal:
            mem[i] += weight * (game.sensor_terms(game.others(i, a, c)) - mem[i])
            values.append(game.marginal_from_terms(i, mem[i]))
        else:
            mem[i] += weight * (game.utilities(i, a, c) - mem[i])
            values.append(mem[i])
    return values


def average_terms(game, a, state, weight: float) -> np.ndarray:
    """Oracle mode's :func:`average_utilities` (``marginal``): update and return the ``(N, M)`` average terms.

    Row ``i`` is the weighted average over the past plays of ``g(s)`` against ``a_{-i}``; the
    update is the table mode's, elementwise, for all robots at once.
    """
    g = game.sensor_terms(game.others_all(a))
    if state["memory"] is None:
        state["memory"] = np.zeros((game.N, game.M))
    mem = state["memory"]
    mem += weight * (g - mem)
    return mem


class JsfpMarden(Learner):
    stop_at_equilibrium = True
    oracle_utilities = ("marginal",)
    oracle_reason = ORACLE_REASON
    name = "jsfp-marden"
    description = "JSFP with inertia (Marden, Arslan, Shamma 2009); empirical averages, or fading memory rho"
    defaults = {**LEARNER_DEFAULTS, "alpha": 0.5, "rho": None}

    def __init__(self, **options):
        super().__init__(**options)
        if not 0 < float(self.options["alpha"]) < 1:
            raise ValueError(f"solver {self.name!r}: alpha must lie in (0, 1)")
        rho = self.options["rho"]
        if rho is not None and not 0 < float(rho) <= 1:
            raise ValueError(f"solver {self.name!r}: rho must lie in (0, 1]")

    def start(self, game, a0, rng, *, max_iter):
        return {"memory": None}

    def step(self, game, a, state, t, rng):
        rho = self.options["rho"]
        weight = 1.0 / t if rho is None else float(rho)
        if t == 1:
            weight = 1.0  # the first observation replaces the empty memory
        values = average_utilities(game, a, state, weight)
        new = a.copy()
        alpha = float(self.options["alpha"])
        for i in range(game.N):
            V = values[i]
            best = V.max()
            thresh = best - TIE * max(1.0, abs(best))
            if V[int(a[i])] >= thresh:
                continue
            if rng.random() < alpha:
                ties = np.flatnonzero(V >= thresh)
                new[i] = int(ties[0] if len(ties) == 1 else rng.choice(ties))
        return new

    def step_routes(self, game, a, state, t, rng):
        rho = self.options["rho"]
        weight = 1.0 / t if rho is None else float(rho)
        if t == 1:
            weight = 1.0
        mem = average_terms(game, a, state, weight)
        new = list(a)
        alpha = float(self.options["alpha"])
        for i, (best, value, cur) in enumerate(game.best_linear(a, mem, game.penalty)):
            if cur >= value - TIE * max(1.0, abs(value)):
                continue
            if rng.random() < alpha:
                new[i] = best
        return tuple(new)
