"""Joint-strategy fictitious play with inertia, as the seed paper's Algorithm 1.

Each player keeps, for every action ``x``, the running average of the utility ``x``
would have earned against the others' actual play,
``r_{t+1}(x) = (1 - 1/(t+1)) r_t(x) + 1/(t+1) U_i(x, a_{-i}(t))`` (all actions at once),
from ``r = 0``. If the argmax of ``r`` is the player's last action it is kept; otherwise the
next action is drawn from the softmax ``exp(r / tau) / sum exp(r / tau)``.

Readings the paper leaves open (``docs/paper-map.md``), as options:

``t0`` (default 0): the value of ``t`` at the first update
    ``t0 = 0`` gives the first update the weight ``1/(0 + 1) = 1``: ``r`` is then exactly the
    mean of the utilities observed so far, the "expected reward" JSFP is defined by (and a
    loop counter starting at 0). ``t0 = 1`` (the first round's reading) gives it the weight
    1/2, so the zero initial ``r`` stays in the average and the memory is scaled by
    ``t / (t + 1)``; under the ``marginal`` utility that rescales the penalty ``C``.
``tau`` (default 1): the softmax temperature, in the utility's unit
    The paper's draw ``exp(r) / sum exp(r)`` is ``tau = 1`` with ``r`` in joules (``marginal``)
    or in multiples of ``P_i / E_i`` (the paper's readings), so how much "inertia" the draw
    has depends on the utility's scale. ``info["softmax_max_p_median"]`` records the median,
    over the kept run's draws, of the largest draw probability: near 1 the draw is a
    near-deterministic switch to the argmax (measured in ``docs/paper-map.md``).

Differences from the paper's pseudo-code, on purpose: Algorithm 1 sorts the softmax
probabilities and then indexes actions by their *sorted* position, which would pick an
unrelated action; we sample the softmax itself. Because the draw is from the whole softmax,
an equilibrium is not absorbing: a player whose last action is not the argmax may jump to
any action.

Oracle mode (``actions``, :mod:`mes_bench.solving.learner`), ``marginal`` utility only. The
memory is the table mode's average per-sensor terms (:func:`~mes_bench.solvers.jsfp_marden.average_terms`),
so the argmax of ``r`` is exact (the route oracle's best route under the prizes ``C avg g``,
all robots in one call). **Approximation** (option ``top_k``, default 8): the softmax draw is over
the ``top_k`` best routes under ``r`` (exact, from the oracle) and the current route, not over
every action; the candidates are taken in table-row order (:func:`mes_bench.game.routes.rank`)
and the draw uses one uniform number, as ``rng.choice`` over all rows does, so both modes make the
same draw whenever the candidates hold nearly all of the softmax's mass (a concentrated
softmax), and the later draws stay in step. The mass outside the candidates is lost, so
``softmax_max_p_median`` is an upper estimate of the table mode's. The kept action: table mode
keeps it when the argmax *row* is the last action; oracle mode when the last route's value is
within the tie tolerance of the best (the same, ties apart). The paper's readings have no oracle
mode; :meth:`skip` says so.
"""

from __future__ import annotations

import numpy as np

from mes_bench.game.routes import rank
from mes_bench.solving.learner import LEARNER_DEFAULTS, Learner
from mes_bench.solvers.jsfp_marden import ORACLE_REASON, TIE, average_terms, average_utilities


class JsfpInertia(Learner):
    name = "jsfp-inertia"
    description = "joint-strategy fictitious play with inertia (the paper's Algorithm 1)"
    defaults = {**LEARNER_DEFAULTS, "tau": 1.0, "t0": 0, "top_k": 8}
    oracle_utilities = ("marginal",)
    oracle_reason = ORACLE_REASON

    def __init__(self, **options):
        super().__init__(**options)
        top_k = self.options["top_k"]
        if isinstance(top_k, bool) or not isinstance(top_k, int) or top_k < 1:
            raise ValueError(f"solver {self.name!r}: top_k must be an integer >= 1, got {top_k!r}")
        if self.options["t0"] not in (0, 1) or isinstance(self.options["t0"], bool):
            raise ValueError(f"solver {self.name!r}: t0 must be 0 or 1, got {self.options['t0']!r}")
        if not float(self.options["tau"]) > 0:
            raise ValueError(f"solver {self.name!r}: tau must be > 0, got {self.options['tau']!r}")

    def start(self, game, a0, rng, *, max_iter):
        return {"memory": None, "max_p": []}

    def step(self, game, a, state, t, rng):
        # update number t = 1, 2, ... is the paper's step at time t0 + t - 1: weight 1/(t0 + t)
        r = average_utilities(game, a, state, 1.0 / (int(self.options["t0"]) + t))
        new = a.copy()
        tau = float(self.options["tau"])
        for i in range(game.N):
            best = int(np.argmax(r[i]))
            if best == int(a[i]):
                continue
            z = (r[i] - r[i].max()) / tau
            p = np.exp(z)
            p /= p.sum()
            state["max_p"].append(float(p.max()))
            new[i] = int(rng.choice(game.n, p=p))
        return new

    def step_routes(self, game, a, state, t, rng):
        mem = average_terms(game, a, state, 1.0 / (int(self.options["t0"]) + t))
        tau = float(self.options["tau"])
        drawers = [i for i, (_, value, cur) in enumerate(game.best_linear(a, mem, game.penalty))
                   if cur < value - TIE * max(1.0, abs(value))]
        new = list(a)
        if not drawers:
            return tuple(new)
        tops = game.top_linear(drawers, mem[drawers], game.penalty, int(self.options["top_k"]))
        for i, top in zip(drawers, tops):
            routes, values = softmax_candidates(game, i, a[i], top, mem, game.penalty)
            z = (values - values.max()) / tau
            p = np.exp(z)
            p /= p.sum()
            state["max_p"].append(float(p.max()))
            new[i] = routes[int(rng.choice(len(routes), p=p))]
        return tuple(new)

    def run_stats(self, state):
        draws = state["max_p"]
        return {"softmax_draws": len(draws),
                "softmax_max_p_median": float(np.median(draws)) if draws else None}


def softmax_candidates(game, i: int, current, top, terms: np.ndarray, C: float):
    """The ``top`` routes of robot ``i`` and its current one, in table-row order, and their values.

    ``top`` is ``[(route, value), ...]``; the current route's value is formed from ``terms``
    (row ``i``) and ``C`` as every other linear value.
    """
    cands = dict((tuple(r), float(v)) for r, v in top)
    current = tuple(current)
    if current not in cands:
        cands[current] = float(game.linear_values([i], [current], terms[[i]], C)[0])
    routes = sorted(cands, key=lambda r: rank(r, game.M, game.m_max))
    return routes, np.array([cands[r] for r in routes])
