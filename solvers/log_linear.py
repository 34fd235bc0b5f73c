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
"""

from __future__ import annotations

import numpy as np

from mes_bench.problem import sensor_cost_scale
from mes_bench.solving.learner import LEARNER_DEFAULTS, Learner, argmax_keep


class LogLinear(Learner):
    stop_at_equilibrium = True
    name = "log-linear"
    description = "log-linear learning (asynchronous logit revisions, annealed temperature)"
    defaults = {**LEARNER_DEFAULTS, "temp_start": 0.05, "temp_end": 0.0005}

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
