"""mes-bench: a benchmark suite for energy-aware multi-robot data collection.

Data flows one way (the README's "Layout"; ``tests/test_layers.py`` holds the stack)::

    instance JSON -> Instance -> tours/segments -> segment energies -> RouteOracle
        -> [ActionTable] -> Problem -> Solver.solve -> Solution -> results table -> report

The public entry points are :func:`mes_bench.instance.load_instance`,
:func:`mes_bench.actions.build_action_table`, :class:`mes_bench.problem.Problem`,
:func:`mes_bench.registry.get_solver` and the ``mes-bench`` command line.
"""

__version__ = "0.1.0"
