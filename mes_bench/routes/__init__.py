"""The route oracle: segment energies planned on demand, bounds, tours, orderings, best routes.

One :class:`RouteOracle` per instance and planner is the only place that knows
segments (node triples with the paper's heading rule, :mod:`mes_bench.tours`):

* :meth:`~RouteOracle.segment_energy`: planned on first use in one planner batch per
  request, memoised (:mod:`mes_bench.routes.segments`);
* :meth:`~RouteOracle.segment_bound`: an admissible lower bound costing microseconds
  (:mod:`mes_bench.routes.bounds`, with the proof);
* :meth:`~RouteOracle.tour_energy` / :meth:`~RouteOracle.tour_energies`;
* :meth:`~RouteOracle.cheapest_order` / :meth:`~RouteOracle.cheapest_orders`: exact,
  Held-Karp over (visited set, last two nodes) or enumeration
  (:mod:`mes_bench.routes.orders`);
* :meth:`~RouteOracle.best_routes`: the ``k`` best elementary routes under node prizes,
  exact labelling with dominance and bound-based pruning
  (:mod:`mes_bench.routes.pricing`), for column generation and best responses;
* :meth:`~RouteOracle.stats`: segments planned (and their share of all possible),
  planning time, labels.

The action table (:mod:`mes_bench.actions`) is the oracle materialised for every
sequence; :meth:`RouteOracle.from_table` seeds an oracle from a (cached) table.
"""

from mes_bench.routes.oracle import RouteOracle
from mes_bench.routes.pricing import Cuts, LabelLimitError, PricingTimeout, Route

__all__ = ["Cuts", "LabelLimitError", "PricingTimeout", "Route", "RouteOracle"]
