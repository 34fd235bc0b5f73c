"""The utility readings of the data-collection game, as small strategy objects.

A joint action ``a`` gives each sensor a visit count; utilities depend on the opponents only
through their counts ``c_{-i}`` (and, for ``paper-global``, the others' share of the potential),
so each rule evaluates *all* of a player's actions at once (:meth:`Utility.values`).

``E_i(x)`` is robot ``i``'s energy for action ``x``, ``P_i = max_x E_i(x)`` and ``r_i(x) = P_i /
E_i(x)`` (0 for the empty action). ``C`` is the penalty (J per sensor).

``paper``
    The seed paper's reward as written: ``r_i(x)`` if the sensors of ``x`` overlap no other
    robot's, else ``-E_i(x)``.
``paper-gated``
    The positive reward only when the joint action is acceptable (every sensor visited exactly
    once): ``r_i(x)`` then, else ``-E_i(x)``.
``paper-global``
    Every robot is paid the paper's *global reward*: ``-C`` unless the joint action is
    acceptable, else ``phi = sum_j r_j(a_j)``. Identical interests, so an exact potential game
    with potential ``phi``.
``marginal``
    Wonderful-life utility ``U_i(a) = W(a) - W(empty_i, a_{-i})`` with welfare
    ``W = -(total energy) - C (#unvisited + #visited more than once)``, i.e.
    ``U_i(x) = -E_i(x) + C sum_{s in x} g(s)`` with ``g(s) = +1`` if no one else visits ``s``,
    ``-1`` if exactly one other robot does, ``0`` if two or more do. Linear in per-sensor terms,
    an exact potential game with potential ``W``.

Battery budgets (v2 ``battery_j``): an action over its robot's budget is no action of the robot.
Every reading gives it :data:`OVER_BUDGET`, below any utility an action within budget can have
(the empty action always is), so no best reply, softmax draw or average picks it; ``P_i`` stays
the normaliser it is without budgets (the most expensive action, within budget or not).
"""

from __future__ import annotations

import numpy as np

#: The utility of an action over its robot's battery budget: below every other, and finite, so that
#: averaged utilities (JSFP's memory) and softmax weights stay defined (``-inf - -inf`` is ``nan``).
OVER_BUDGET = -1e300


def sensor_terms(c_other: np.ndarray) -> np.ndarray:
    """``g(s)`` of the marginal utility: +1 if no one else visits ``s``, -1 if exactly one does, else 0."""
    c_other = np.asarray(c_other)
    return np.where(c_other == 0, 1.0, np.where(c_other == 1, -1.0, 0.0))


class Utility:
    """One reading of the players' payoff.

    Attributes
    ----------
    name
        The reading's name (``--utility``).
    linear
        ``U_i(x) = -E_i(x) + C sum_{s in x} g(s)`` with per-sensor terms ``g`` that depend on
        the others' counts only (learners average or take expectations of ``g`` instead of
        whole utility vectors).
    shared
        Every player is paid the same (identical interests).
    """

    name = ""
    linear = False
    shared = False

    def values(self, game, i: int, c_other: np.ndarray, C: float, others_ratio: float) -> np.ndarray:
        """Utility of every action of player ``i`` against the others' counts ``c_other``."""
        raise NotImplementedError

    def potential(self, game, a: np.ndarray) -> float:
        """The reading's potential (``phi = sum_i U_i`` where no better one is known)."""
        c = game.counts(a)
        return float(sum(game.utilities(i, a, c)[int(a[i])] for i in range(game.N)))

    def __repr__(self) -> str:
        return f"Utility({self.name!r})"


class Marginal(Utility):
    name = "marginal"
    linear = True

    def values(self, game, i, c_other, C, others_ratio):
        return game.marginal_from_terms(i, game.sensor_terms(c_other), C)

    def potential(self, game, a):
        return game.welfare(a)


class Paper(Utility):
    name = "paper"

    def values(self, game, i, c_other, C, others_ratio):
        return np.where(game.overlaps(c_other > 0), -game.E[i], game.ratio[i])


class PaperGated(Utility):
    name = "paper-gated"

    def values(self, game, i, c_other, C, others_ratio):
        return np.where(game.acceptable_with(c_other), game.ratio[i], -game.E[i])


class PaperGlobal(Utility):
    name = "paper-global"
    shared = True

    def values(self, game, i, c_other, C, others_ratio):
        return np.where(game.acceptable_with(c_other), others_ratio + game.ratio[i], -C)

    def potential(self, game, a):
        return game.global_reward(a)


#: name -> rule, in the order the CLI lists them.
RULES: dict[str, Utility] = {u.name: u for u in (Paper(), PaperGated(), PaperGlobal(), Marginal())}
#: The names of the readings (``--utility`` choices).
UTILITIES = tuple(RULES)


def utility_rule(name: str) -> Utility:
    """The rule called ``name`` (``ValueError`` listing the known names otherwise)."""
    try:
        return RULES[name]
    except KeyError:
        raise ValueError(f"unknown utility {name!r}; known: {', '.join(UTILITIES)}") from None
