"""Importers: standard vehicle-routing instance files as mes-bench instances.

* :mod:`mes_bench.importers.cordeau`: Cordeau's multi-depot VRP files (``p01``-``p23``,
  ``pr01``-``pr10``), read by our own parser.
* :mod:`mes_bench.importers.vrplib_files`: VRPLIB files (CVRP and friends), read through the
  optional ``vrplib`` package (``pip install "mes-bench[peers]"``).

Both map depots to robot start poses and customers to sensors, keep the coordinates as
metres (optionally scaled), choose headings by a documented rule
(:func:`mes_bench.importers.common.depot_headings`), refuse what cannot be mapped with an
:class:`~mes_bench.errors.InputError` naming the file, the field and the reason, validate the
instance they build and write it atomically (:func:`mes_bench.importers.common.write_instance`).
Demands, capacities, durations and time windows are dropped: the benchmark's only tour
constraint is ``m_max``.
"""

from mes_bench.importers.common import HEADING_RULES, ImportResult, MissingDependencyError, write_instance

__all__ = ["HEADING_RULES", "ImportResult", "MissingDependencyError", "write_instance"]
