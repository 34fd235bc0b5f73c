"""Two-robot coalitional best response: pairs pool their sensors and re-split them optimally.

A run starts from the nearest-robot sets (``start = "nearest"``, one run more, first) or a
seeded random acceptable partition, then descends: the candidate pairs of robots (each robot's
``neighbours`` nearest homes) are priced, the best improving re-split of a pair's pooled sensors
is applied (every subset for one robot, the rest for the other, each within ``m_max`` and in its
cheapest ordering: every relocation and exchange between the two), until no pair improves. It is
the two-route exchange of local search seen as a game: under the ``marginal`` utility with
coverage kept, a pair's joint gain is its energy saving, so the move is the pair's coalitional
best response. ``kicks`` perturb-and-descend steps follow (a small coalition's sensors dealt out
again at random, then descent; kept when cheaper), ``restarts`` independent runs keep the
cheapest plan, and ``keep_kicking = "auto"`` trades restarts that would not finish in time for
more kicks on the best plan.

Parts, in the manner of PyVRP's ``search``/``stop`` packages:

* :mod:`~mes_bench.solvers.coalition_br.params`: the options as frozen dataclasses, validated once;
* :mod:`~mes_bench.solvers.coalition_br.table`: the table pricer (sets as 64-bit masks, at most
  62 sensors) and its compiled pair pricing and descent;
* :mod:`~mes_bench.solvers.coalition_br.oracle`: the oracle pricer (sets as sorted tuples, exact
  cheapest orderings through :class:`mes_bench.routes.sets.SetCosts`; splits bounded first by a
  heading-free DP, examined in bound order). Both pricers pick the same split (same tie rule),
  so both modes give the same plan for the same seed;
* :mod:`~mes_bench.solvers.coalition_br.run`: one run (start, optional presolve, descent, kicks)
  and the time projection behind ``keep_kicking``; the clock is :class:`mes_bench.solving.stop.Deadline`;
* :mod:`~mes_bench.solvers.coalition_br.solver`: the restarts and :class:`CoalitionBR`.

``presolve``: ``none`` (default); ``bounds`` (pair descent on the heading-free bounds first,
nothing planned); ``auto`` (``bounds`` in oracle mode); ``ruin`` (:mod:`mes_bench.solvers._ruin`:
annealing chains of ruin and recreate on the bounds before the exact descent; the registered
``coalition-rr`` is coalition-br with it and ``restarts = 0``). With ``ruin`` and no restarts, the clock
is split into ``ruin_runs`` independent runs from the nearest start (``auto``: from the limit and the
sensors, ending once two runs agree), the best exact plan kept.

``info``: ``actions``, ``restarts_run``, ``nearest_runs``, ``moves``, ``presolve_moves``, ``presolve``, ``kicks_run``,
``kicks_accepted``, ``pairs``, ``kept_kicking``, ``start``, the ruin stage's counters, ``nash``
(no robot gains by a lone deviation under the marginal utility; ``None`` where not checked) and,
in oracle mode, the pricer's counters. How each default was chosen, with the measurements:
``docs/coalition-br.md``.
"""

from mes_bench.solvers.coalition_br.common import neighbour_pairs
from mes_bench.solvers.coalition_br.oracle import OraclePricer
from mes_bench.solvers.coalition_br.solver import CoalitionBR
from mes_bench.solvers.coalition_br.table import TablePricer

__all__ = ["CoalitionBR", "OraclePricer", "TablePricer", "neighbour_pairs"]
