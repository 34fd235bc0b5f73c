"""The solver layer's core: the contract every solver meets and the bases they build on.

* :mod:`~mes_bench.solving.contract`: :class:`Budget`, :class:`Solution`, the statuses;
* :mod:`~mes_bench.solving.base`: :class:`SolverBase` (capabilities, options, presets, ``skip``);
* :mod:`~mes_bench.solving.stop`: stopping criteria; :mod:`~mes_bench.solving.restarts`: best of runs;
* :mod:`~mes_bench.solving.learner`: the learners' shared loop (penalty schedule, trace).

Concrete solvers live in the top-level ``solvers/`` folder, installed as ``mes_bench.solvers``;
:mod:`mes_bench.registry` (above both) maps names to them.
"""
