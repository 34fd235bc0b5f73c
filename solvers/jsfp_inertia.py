"""Joint-strategy fictitious play with inertia, as the seed paper's Algorithm 1.

Each player keeps, for every action ``x``, the running average of the utility ``x``
would have earned against the others' actual play,
``r_{t+1}(x) = (1 - 1/(t+1)) r_t(x) + 1/(t+1) U_i(x, a_{-i}(t))`` (all actions at once).
If the argmax of ``r`` is the player's last action it is kept; otherwise the next
action is drawn from the softmax ``exp(r / tau) / sum exp(r / tau)``.

Differences from the paper's pseudo-code, on purpose: Algorithm 1 sorts the softmax
probabilities and then indexes actions by their *sorted* position, which would pick an
unrelated action; we sample the softmax itself. ``tau`` (default 1, in the utility's
unit, J or J/J) is the paper's implicit temperature 1. Because the draw is from the
whole softmax, an equilibrium is not absorbing: a player whose last action is not the
argmax may jump to any action.
"""

from __future__ import annotations

import numpy as np

from mes_bench.solving.learner import LEARNER_DEFAULTS, Learner
from mes_bench.solvers.jsfp_marden import average_utilities


class JsfpInertia(Learner):
    name = "jsfp-inertia"
    description = "joint-strategy fictitious play with inertia (the paper's Algorithm 1)"
    defaults = {**LEARNER_DEFAULTS, "tau": 1.0}

    def start(self, game, a0, rng, *, max_iter):
        return {"memory": None}

    def step(self, game, a, state, t, rng):
        # the paper's r_{t+1} = (1 - 1/(t+1)) r_t + 1/(t+1) u, from r_1 = 0
        r = average_utilities(game, a, state, 1.0 / (t + 1))
        new = a.copy()
        tau = float(self.options["tau"])
        for i in range(game.N):
            best = int(np.argmax(r[i]))
            if best == int(a[i]):
                continue
            z = (r[i] - r[i].max()) / tau
            p = np.exp(z)
            new[i] = int(rng.choice(game.n, p=p / p.sum()))
        return new
