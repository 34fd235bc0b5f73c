"""Benchmark runs: cells (instance x solver x seed), where they execute, resume, results.

* :mod:`~mes_bench.bench.config`: :class:`RunConfig`, what to run;
* :mod:`~mes_bench.bench.cell`: one unit to solve (:class:`Prepared`) and one cell's row;
* :mod:`~mes_bench.bench.execute`: in this process, local worker processes or Dask;
* :mod:`~mes_bench.bench.store`: the cell logs that make runs resumable;
* :mod:`~mes_bench.bench.runner`: orchestration only (validate, prepare, run, write
  the results table and what a report draws; the report is written by its caller).

The table's schema and gaps are :mod:`mes_bench.results`'s.
"""
