"""Fictitious play and geometric fictitious play (the seed paper's FP and GFP).

Each player keeps an estimate ``sigma_j`` of every opponent's mixed strategy and plays a
best reply to the product of the opponents' estimates.

* ``fictitious-play``: empirical frequencies, ``kappa_t = kappa_{t-1} + 1[a_j(t)]`` and
  ``sigma_t = (1 - 1/t) sigma_{t-1} + (1/t) 1[a_j(t)]`` (the paper's eqs. kappa and fp).
* ``geometric-fp-<gamma>`` (presets of the same class, option ``gamma``):
  ``sigma_t = (1 - gamma) sigma_{t-1} + gamma 1[a_j(t)]``; weights below 1e-12 are dropped
  (they cannot change a best reply).

The start, option ``prior`` (the paper leaves it open; ``docs/paper-map.md``):

``uniform`` (default)
    The paper's experiments: "the initial weights ... were chosen to be equal", a uniform
    belief ``sigma_0`` over each opponent's actions. The first move is every player's best
    reply to uniform opponents; then the recursions above run from ``t = 1``, so for
    fictitious play ``sigma_1`` is the first observed play (eq. fp with ``1/t = 1``) and for
    geometric fictitious play the prior decays as ``(1 - gamma)^t``. The random start joint
    action only breaks ties of the first best reply.
``random-play``
    ``kappa_0 = 0`` and the seeded random start joint action counted as the first
    observation, so the first move is a best reply to it (the first round's reading).

Expected utilities against ``prod_j sigma_j``:

* ``marginal`` utility: exact for any support. It is linear in per-sensor terms
  ``g(s)`` that depend only on how many opponents visit ``s``, and opponents are
  independent, so ``E[g(s)] = P(nobody else) - P(exactly one other)`` with the
  Poisson-binomial probabilities of ``p_j(s) = sigma_j(actions visiting s)``.
* ``paper`` and ``paper-gated``: exact enumeration of the opponents' joint support
  while its size is at most ``exact_limit`` (default 256); beyond it, the average over
  ``samples`` (default 64) joint profiles drawn from ``prod_j sigma_j`` with the
  solver's seeded generator.
"""

from __future__ import annotations

import itertools

import numpy as np

from mes_bench.game.routes import expected_sensor_terms, uniform_visit_probability
from mes_bench.solving.learner import LEARNER_DEFAULTS, Learner, argmax_keep, keep_or_switch

SUPPORT_EPS = 1e-12
#: Initial beliefs (module docstring).
PRIORS = ("uniform", "random-play")


class FictitiousPlay(Learner):
    """Fictitious play (``gamma = None``) or geometric fictitious play (``0 < gamma < 1``)."""

    name = "fictitious-play"
    description = "fictitious play: best reply to empirical (gamma None) or discounted (geometric) beliefs"
    stop_at_equilibrium = True
    defaults = {**LEARNER_DEFAULTS, "samples": 64, "exact_limit": 256, "gamma": None, "prior": "uniform"}
    oracle_utilities = ("marginal",)
    oracle_reason = ("expected utilities under the paper's readings are not linear in the sensors "
                     "(the table mode enumerates or samples the opponents' joint support)")

    def __init__(self, **options):
        super().__init__(**options)
        gamma = self.options["gamma"]
        if gamma is not None and not 0 < float(gamma) < 1:
            raise ValueError(f"solver {self.name!r}: gamma must lie in (0, 1) or be None, got {gamma!r}")
        if self.options["prior"] not in PRIORS:
            raise ValueError(f"solver {self.name!r}: prior must be one of {', '.join(PRIORS)}, "
                             f"got {self.options['prior']!r}")

    def start(self, game, a0, rng, *, max_iter):
        B = game.problem.incidence  # (n, M) sparse
        if self.options["prior"] == "uniform":
            return {"sigma": np.full((game.N, game.n), 1.0 / game.n), "t": 0, "B": B}
        sigma = np.zeros((game.N, game.n))
        sigma[np.arange(game.N), a0] = 1.0
        return {"sigma": sigma, "t": 1, "B": B}

    def _expected(self, game, i, sigma, B, rng):
        game.check_time()
        if game.rule.linear:
            p = np.asarray((B.T @ sigma.T).T)  # (N, M): P(opponent j visits s)
            others = np.delete(np.arange(game.N), i)
            q = 1.0 - p[others]                  # (N-1, M)
            q0 = np.prod(q, axis=0)
            # P(exactly one) = sum_j p_j prod_{k != j} q_k
            q1 = np.zeros(game.M)
            for k in range(len(others)):
                q1 += p[others[k]] * np.prod(np.delete(q, k, axis=0), axis=0)
            return game.marginal_from_terms(i, q0 - q1)
        others = [j for j in range(game.N) if j != i]
        supports = [np.flatnonzero(sigma[j] > SUPPORT_EPS) for j in others]
        size = int(np.prod([len(s) for s in supports], dtype=float))
        if size <= int(self.options["exact_limit"]):
            combos = np.array(list(itertools.product(*supports)), dtype=np.int64).reshape(-1, len(others))
            weights = sigma[np.asarray(others)[None, :], combos].prod(axis=1)
        else:
            S = int(self.options["samples"])
            cols = []
            for j in others:
                cdf = np.cumsum(sigma[j])
                cols.append(np.searchsorted(cdf, rng.random(S) * cdf[-1], side="right").clip(0, game.n - 1))
            combos = np.column_stack(cols).astype(np.int64) if cols else np.zeros((S, 0), dtype=np.int64)
            weights = np.full(S, 1.0 / S)
        # the utility depends on the opponents only through their visit counts (and, for a
        # shared reward, affinely through the sum of their ratios): one evaluation per
        # distinct count vector, at the group's weight and weighted mean ratio
        C, M = len(combos), game.M
        counts = np.zeros((C, M + 1), dtype=np.int64)
        if combos.shape[1]:
            visits = game.seqs[combos].reshape(C, -1)
            np.add.at(counts, (np.repeat(np.arange(C), visits.shape[1]), visits.reshape(-1)), 1)
        uniq, inv = np.unique(counts[:, :M], axis=0, return_inverse=True)
        inv = inv.reshape(-1)
        w_group = np.bincount(inv, weights=weights, minlength=len(uniq))
        if game.rule.shared and combos.shape[1]:
            extra = game.ratio[np.asarray(others)[None, :], combos].sum(axis=1)
            mean_extra = np.bincount(inv, weights=weights * extra, minlength=len(uniq)) / np.where(
                w_group > 0, w_group, 1.0)
        else:
            mean_extra = np.zeros(len(uniq))
        total = np.zeros(game.n)
        for g in np.flatnonzero(w_group > 0):
            total += w_group[g] * game.utilities_given(i, uniq[g], others_ratio=float(mean_extra[g]))
        return total / weights.sum()

    def step(self, game, a, state, t, rng):
        sigma, B = state["sigma"], state["B"]
        new = np.array([argmax_keep(self._expected(game, i, sigma, B, rng), int(a[i]), rng)
                        for i in range(game.N)])
        state["t"] += 1
        played = np.zeros_like(sigma)
        played[np.arange(game.N), new] = 1.0
        gamma = self.options["gamma"]
        if gamma is None:
            sigma += (played - sigma) / state["t"]
        else:
            sigma *= 1.0 - float(gamma)
            sigma += float(gamma) * played
            sigma[sigma < SUPPORT_EPS] = 0.0
        return new

    # -- oracle mode ---------------------------------------------------------------------------
    def start_routes(self, game, a0, rng, *, max_iter):
        if self.options["prior"] == "uniform":
            q = uniform_visit_probability(game.M, game.m_max)
            return {"p": np.full((game.N, game.M), q), "q": q, "w0": 1.0, "t": 0,
                    "weights": [{} for _ in range(game.N)]}
        return {"p": game.own(a0).astype(float), "q": 0.0, "w0": 0.0, "t": 1,
                "weights": [{tuple(r): 1.0} for r in a0]}

    def step_routes(self, game, a, state, t, rng):
        terms = expected_sensor_terms(state["p"])
        new = tuple(keep_or_switch(a[i], cur, best, value)
                    for i, (best, value, cur) in enumerate(game.best_linear(a, terms, game.penalty)))
        self._update_routes(game, state, new)
        return new

    def _update_routes(self, game, state, new) -> None:
        """The belief recursions of :meth:`step` on ``p`` and the sparse weights (module docstring)."""
        state["t"] += 1
        p, weights = state["p"], state["weights"]
        played = game.own(new).astype(float)
        gamma = self.options["gamma"]
        if gamma is None:
            t = state["t"]
            p += (played - p) / t
            state["w0"] += (0.0 - state["w0"]) / t
            for j, route in enumerate(new):
                w = weights[j]
                for r in w:
                    w[r] += ((r == route) - w[r]) / t
                w.setdefault(route, 1.0 / t)
            return
        g = float(gamma)
        p *= 1.0 - g
        p += g * played
        state["w0"] *= 1.0 - g
        for j, route in enumerate(new):
            w = weights[j]
            for r in w:
                w[r] *= 1.0 - g
            w[route] = w.get(route, 0.0) + g
        u = state["w0"] / game.n  # the prior's weight per action
        if state["w0"] > 0 and u >= SUPPORT_EPS:
            return  # every entry holds at least the prior's share: nothing is dropped
        if state["w0"] > 0:  # unplayed entries vanish; played ones keep the prior's share
            for j in range(game.N):
                p[j] -= state["w0"] * state["q"]
                for r in weights[j]:
                    weights[j][r] += u
                    if r:
                        p[j, list(r)] += u
            state["w0"] = 0.0
        for j in range(game.N):
            for r in [r for r, w in weights[j].items() if w < SUPPORT_EPS]:
                if r:
                    p[j, list(r)] -= weights[j][r]
                del weights[j][r]
        np.clip(p, 0.0, 1.0, out=p)

    def run_stats(self, state):
        if "weights" not in state:
            return {}
        return {"belief_support_max": max((len(w) for w in state["weights"]), default=0)}
