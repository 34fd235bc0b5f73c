"""Reports: they read results tables, never a solver.

* :mod:`~mes_bench.report.run`: the markdown report of a run;
* :mod:`~mes_bench.report.bench`: pytest-benchmark JSON as markdown;
* :mod:`~mes_bench.report.format`: shared formatting.
"""
