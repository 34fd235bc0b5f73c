"""coalition-br's options as frozen parameters, validated once when the solver is made."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

#: Values of the string options.
PRESOLVE = ("auto", "none", "bounds", "ruin")
STARTS = ("nearest", "random")
KEEP_KICKING = ("auto", "no")
#: What the ruin stage prices tours with (:mod:`mes_bench.routes.turns`).
RUIN_COSTS = ("auto", "turns", "bounds")
#: How the ruin stage's chains price battery budgets: ``"charge"``, :class:`~mes_bench.routes.budgets.Penalty`'s
#: fixed charge and weight; ``"soft"``, a weight alone that follows the share of steps within the budgets, the
#: best plan only among those within them (``solvers._ruin.ruin_and_recreate``'s ``soft``).
RUIN_BUDGETS = ("charge", "soft")
#: What a ruin step removes: ``"radial"``, the seed sensor and its nearest; ``"strings"``, strings of the tours
#: near the seed (SISR, ``solvers._ruin.sisr_sizes``); ``"mixed"``, strings on half of the steps (drawn per
#: step). The share of steps with strings (``solvers._ruin.ruin_and_recreate``'s ``strings``):
RUIN_STRINGS = {"radial": 0.0, "mixed": 0.5, "strings": 1.0}
RUIN_REMOVAL = tuple(RUIN_STRINGS)
#: How a ruin step puts the removed sensors back: ``"greedy"``, in a random order each to its cheapest insertion;
#: ``"regret"``, regret-2 (the sensor whose second-best robot costs most above its best goes first,
#: ``solvers._ruin._regret``); ``"mixed"``, regret on half of the steps (drawn per step). The share of steps with
#: regret (``solvers._ruin.ruin_and_recreate``'s ``regret``):
RUIN_REGRET = {"greedy": 0.0, "mixed": 0.5, "regret": 1.0}
RUIN_RECREATE = tuple(RUIN_REGRET)
#: ``ruin_granular = "auto"``: a removed sensor is offered to the owners of its ``GRANULAR_TOURS x m_max``
#: nearest sensors (about that many tours' worth) and to the robots of its ``GRANULAR_TOURS`` nearest homes:
#: chosen by ``scripts/tune_ruin.py --costs`` (docs/ruin-costs.md)
GRANULAR_TOURS = 2

_REAL = (int, float, np.integer, np.floating)


def _is_int(x) -> bool:
    return isinstance(x, (int, np.integer)) and not isinstance(x, bool)


def _check_choice(name: str, o: dict, key: str, values: tuple) -> None:
    """``ValueError`` naming option ``key`` unless its value is one of ``values``."""
    if isinstance(o[key], bool) or o[key] not in values:
        raise ValueError(f"solver {name!r}: {key} must be one of {', '.join(values)}, got {o[key]!r}")


@dataclass(frozen=True)
class RuinParams:
    """The ruin-and-recreate stage (``presolve = "ruin"``): chains, steps per sensor, the
    temperatures (in units of the mean single-sensor tour bound), the removal sizes and the
    share of the time left it may take."""

    steps: int
    chains: int
    t0: float
    t1: float
    q: tuple[int, int]
    share: float
    fill: bool = False
    #: independent runs from the nearest start the clock is split into equally (``None``: runs on the
    #: time left, :meth:`~mes_bench.solvers.coalition_br.solver.CoalitionBR.nearest_runs`)
    runs: int | None = 1
    #: ``"turns"``, ``"bounds"`` or ``"auto"`` (:data:`RUIN_COSTS`)
    costs: str = "bounds"
    #: the granular recreate's nearest sensors (``solvers._ruin.granular_lists``; 0: every robot; ``None``:
    #: ``"auto"``, :data:`GRANULAR_TOURS` x ``m_max``)
    granular: int | None = 0
    #: with turn surcharges: the share of each chain's schedule on the bounds alone before they take over
    turns_from: float = 0.0
    #: chains raced from the start in each chain's place: each runs ``race_at`` of its schedule, the one
    #: with the cheapest plan goes on (1: no race)
    race: int = 1
    race_at: float = 0.3
    #: how the chains price battery budgets (:data:`RUIN_BUDGETS`)
    budgets: str = "charge"
    #: what a step removes (:data:`RUIN_REMOVAL`)
    removal: str = "radial"
    #: how a step puts the sensors back (:data:`RUIN_RECREATE`)
    recreate: str = "greedy"

    def granular_for(self, m_max: int) -> int:
        """The granular recreate's nearest sensors on an instance of ``m_max``."""
        return GRANULAR_TOURS * int(m_max) if self.granular is None else self.granular


@dataclass(frozen=True)
class Params:
    """Every option of one coalition-br solver (the package docstring says what each does).

    ``ruin`` is ``None`` unless ``presolve == "ruin"``: its options mean nothing otherwise (they
    are still checked, so a bad value is refused whatever the presolve).
    """

    penalty: float
    max_iter: int
    restarts: int
    kicks: int
    kick_robots: int
    neighbours: int
    presolve: str
    start: str
    nearest_kicks: int
    keep_kicking: str
    ruin: RuinParams | None

    @classmethod
    def from_options(cls, name: str, o: dict) -> "Params":
        """Check ``o`` (the solver's effective options) once; ``ValueError`` naming the option."""
        _check_choice(name, o, "start", STARTS)
        lows = {"max_iter": 1, "restarts": 0 if o["start"] == "nearest" else 1,  # 0: the nearest run alone
                "neighbours": 1, "kicks": 0, "kick_robots": 2, "ruin_steps": 0, "ruin_chains": 1}
        for key, low in lows.items():
            if not _is_int(o[key]) or o[key] < low:
                raise ValueError(f"solver {name!r}: {key} must be an integer >= {low}, got {o[key]!r}")
        if not float(o["penalty"]) >= 0:
            raise ValueError(f"solver {name!r}: penalty must be >= 0")
        k = o["nearest_kicks"]
        if k is not None and (not _is_int(k) or k < 0):
            raise ValueError(f"solver {name!r}: nearest_kicks must be an integer >= 0 or None, got {k!r}")
        _check_choice(name, o, "keep_kicking", KEEP_KICKING)
        _check_choice(name, o, "presolve", PRESOLVE)
        t0, t1 = o["ruin_t0"], o["ruin_t1"]
        if not (isinstance(t0, _REAL) and isinstance(t1, _REAL) and not isinstance(t0, bool)
                and not isinstance(t1, bool) and 0 < t1 <= t0 < math.inf):
            raise ValueError(f"solver {name!r}: ruin_t0 and ruin_t1 must be numbers with 0 < ruin_t1 <= ruin_t0, "
                             f"got {t0!r} and {t1!r}")
        q = o["ruin_q"]
        if not (isinstance(q, (tuple, list)) and len(q) == 2 and all(_is_int(x) for x in q) and 1 <= q[0] <= q[1]):
            raise ValueError(f"solver {name!r}: ruin_q must be two integers 1 <= q_min <= q_max, got {q!r}")
        share = o["ruin_share"]
        if not (isinstance(share, _REAL) and not isinstance(share, bool) and 0 < share <= 1):
            raise ValueError(f"solver {name!r}: ruin_share must be a number in (0, 1], got {share!r}")
        if not isinstance(o["ruin_fill"], (bool, np.bool_)):
            raise ValueError(f"solver {name!r}: ruin_fill must be true or false, got {o['ruin_fill']!r}")
        runs = o["ruin_runs"]
        if not (runs == "auto" or (_is_int(runs) and runs >= 1)):
            raise ValueError(f"solver {name!r}: ruin_runs must be 'auto' or an integer >= 1, got {runs!r}")
        _check_choice(name, o, "ruin_costs", RUIN_COSTS)
        g = o["ruin_granular"]
        if not (g == "auto" or (_is_int(g) and g >= 0)):
            raise ValueError(f"solver {name!r}: ruin_granular must be 'auto' or an integer >= 0, got {g!r}")
        tf = o["ruin_turns_from"]
        if not (isinstance(tf, _REAL) and not isinstance(tf, bool) and 0 <= tf < 1):
            raise ValueError(f"solver {name!r}: ruin_turns_from must be a number in [0, 1), got {tf!r}")
        race, race_at = o["ruin_race"], o["ruin_race_at"]
        if not (_is_int(race) and race >= 1):
            raise ValueError(f"solver {name!r}: ruin_race must be an integer >= 1, got {race!r}")
        if not (isinstance(race_at, _REAL) and not isinstance(race_at, bool) and 0 < race_at < 1):
            raise ValueError(f"solver {name!r}: ruin_race_at must be a number in (0, 1), got {race_at!r}")
        _check_choice(name, o, "ruin_budgets", RUIN_BUDGETS)
        _check_choice(name, o, "ruin_removal", RUIN_REMOVAL)
        _check_choice(name, o, "ruin_recreate", RUIN_RECREATE)
        ruin = RuinParams(int(o["ruin_steps"]), int(o["ruin_chains"]), float(t0), float(t1),
                          (int(q[0]), int(q[1])), float(share), bool(o["ruin_fill"]),
                          None if runs == "auto" else int(runs), o["ruin_costs"],
                          None if g == "auto" else int(g), float(tf), int(race), float(race_at),
                          o["ruin_budgets"], o["ruin_removal"], o["ruin_recreate"]) \
            if o["presolve"] == "ruin" else None
        return cls(penalty=float(o["penalty"]), max_iter=int(o["max_iter"]), restarts=int(o["restarts"]),
                   kicks=int(o["kicks"]), kick_robots=int(o["kick_robots"]), neighbours=int(o["neighbours"]),
                   presolve=o["presolve"], start=o["start"],
                   nearest_kicks=int(o["kicks"]) if k is None else int(k), keep_kicking=o["keep_kicking"],
                   ruin=ruin)

    def presolve_used(self, mode: str) -> bool:
        """Whether the bound presolve runs: ``presolve = "bounds"``, or ``"auto"`` in oracle mode."""
        return self.presolve == "bounds" or (self.presolve == "auto" and mode == "oracle")
