"""Benchmark runs: cells (instance x solver x seed), where they execute, resume, results.

* :mod:`~mes_bench.bench.config`: :class:`RunConfig`, what to run;
* :mod:`~mes_bench.bench.cell`: one unit to solve (:class:`Prepared`) and one cell's row;
* :mod:`~mes_bench.bench.execute`: in this process, local worker processes or Dask;
* :mod:`~mes_bench.bench.store`: the cell logs that make runs resumable;
* :mod:`~mes_bench.bench.results`: gaps, team rows of partitioned instances, the tidy table;
* :mod:`~mes_bench.bench.runner`: orchestration only (validate, prepare, run, write).
"""
