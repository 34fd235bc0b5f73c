"""Best response: every player best-responds, simultaneously, to the last joint action.

The paper's simplest learner. Ties keep the current action if it is a best reply,
else a seeded random maximiser. Simultaneous moves can cycle (two robots both grab a
free sensor, both drop it, ...), which is why the paper reports it never reaching an
acceptable plan in its cases.
"""

from __future__ import annotations

import numpy as np

from mes_bench.solving.learner import Learner, argmax_keep


class BestResponse(Learner):
    name = "best-response"
    description = "simultaneous best response to the last joint action"

    def step(self, game, a, state, t, rng):
        c = game.counts(a)
        return np.array([argmax_keep(game.utilities(i, a, c), int(a[i]), rng) for i in range(game.N)])
