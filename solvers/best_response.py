"""Best response: every player best-responds, simultaneously, to the last joint action.

The paper's simplest learner. Ties keep the current action if it is a best reply,
else a seeded random maximiser. Simultaneous moves can cycle (two robots both grab a
free sensor, both drop it, ...), which is why the paper reports it never reaching an
acceptable plan in its cases. Under the ``marginal`` utility such a run is finished by
better replies one robot at a time (option ``finish``, :mod:`mes_bench.solving.learner`): at
50 x 200 the simultaneous moves lock into a two-cycle from the second iteration on (98 sensors
unvisited, 50 visited twice) and the finish turns it into an acceptable plan in about seven
rounds; ``finish="none"`` is the paper's learner as written.

Oracle mode (``actions``, :mod:`mes_bench.solving.learner`): each robot's best reply is exact
through the route oracle, under every utility reading (:class:`mes_bench.game.RouteGame`; under
``marginal`` all robots are priced in one oracle call). The current route is kept when its value
is within the tie tolerance of the best (as in table mode); among several other maximisers the
oracle's own tie order (value, then fewer sensors, then the sensor indices) replaces the table's
seeded random choice, so both modes follow the same trajectory unless a robot has two best
replies other than its current one.
"""

from __future__ import annotations

import numpy as np

from mes_bench.solving.learner import Learner, argmax_keep, keep_or_switch


class BestResponse(Learner):
    name = "best-response"
    description = "simultaneous best response to the last joint action"

    def step(self, game, a, state, t, rng):
        c = game.counts(a)
        return np.array([argmax_keep(game.utilities(i, a, c), int(a[i]), rng) for i in range(game.N)])

    def step_routes(self, game, a, state, t, rng):
        return tuple(keep_or_switch(a[i], cur, best, value)
                     for i, (best, value, cur) in enumerate(game.best_replies(a)))
