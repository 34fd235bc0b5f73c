"""The project's solvers, one file each, installed as ``mes_bench.solvers``.

Each is a small class behind the contract in :mod:`mes_bench.solving`; the explicit table
:data:`mes_bench.registry.BUILTIN` names them. Nothing here imports the registry.

The folder is ``solvers/`` at the top of the repository (the project's layout), but it is
installed *inside* the ``mes_bench`` package (``package-dir`` in ``pyproject.toml``), so the
generic top-level name ``solvers`` is never claimed in a user's environment.
"""
