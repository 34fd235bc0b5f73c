"""Memory: what a cell will need, estimated before it runs, and what a process holds.

A cell that would need more than the run's memory limit (``RunConfig.memory_limit_bytes``,
``--memory-limit``, default :data:`DEFAULT_MEMORY_LIMIT`) is not run: its row is ``skipped``
with the estimate and the limit in the reason. An action table that would not fit is not
built (the solvers that need it are skipped with the reason).

Estimates are meant as upper bounds: per-element costs with margins, compared with the
peak resident memory (``/proc/self/status`` ``VmHWM``) of fresh processes on small
instances (``benchmarks/test_bench_limits.py`` measures them). They depend only on the
sizes (robots ``N``, sensors ``M``, ``m_max`` ``K``), so they are known before anything is
built:

* building the action table: the heading rule's segment triples of every action
  (``n (K + 1)`` of them, with their codes, sort and index arrays) dominate;
* a built table: sequences ``n K`` int32 and energies ``N n`` float64, plus the segment
  table and the oracle's memo;
* a solver: its :meth:`~mes_bench.solving.base.SolverBase.memory_bytes` where it gives one (the
  MILPs, the LP bound, brute force: the formulas live beside their models), else a rule by what it reads: the table and the views the learners
  and heuristics build on it (bitmasks, incidence, utilities of all actions), or the route
  oracle only.

The estimate of a cell counts what the cell's process holds for it: the table if the solver
reads it, and the solver's working memory. Native libraries (HiGHS through cvxpy) allocate
outside Python's view, which is why the figures are measured peaks, not sums of array sizes.
Code is not counted: the interpreter with the imported stack, and the planner's compiled
kernels (numba/LLVM, about 130 MiB, loaded once per process by the first segment planned; a
run warms them before a cell's clock), are the process's baseline, as imports are.
"""

from __future__ import annotations

import math
import os
import re

from mes_bench.solving.sizes import PLAN_PER_SEGMENT, Sizes, planning_bytes

#: Default per-cell memory limit: 4 GiB, well under a 16-32 GiB machine running two cells.
DEFAULT_MEMORY_LIMIT = 4 * 1024 ** 3

GiB, MiB = 1024 ** 3, 1024 ** 2

# Fitted constants (bytes); measured peaks in docs/design-measurements.md, with margins.
#: table build: per segment slot ``n (K + 1)`` (triples, codes, unique, index, per-robot sums):
#: measured 68-84 B beyond the other terms (1 x 9 to 4 x 20, m_max 5-9; docs/design-measurements.md)
BUILD_PER_SLOT = 120
#: table build: per energy entry ``N n`` (the energy matrix and one robot's temporaries)
BUILD_PER_ENTRY = 24
#: segment planning: per segment planned in one batch (``PLAN_PER_SEGMENT``, in ``solving/sizes.py``)
#: a table-reading learner or heuristic: per segment slot (bitmasks, incidence, sets)
VIEWS_PER_SLOT = 160
#: a table-reading learner or heuristic: per energy entry (utilities, best replies)
WORK_PER_ENTRY = 128
#: ``mes-bench actions --csv``: per row of the table's CSV (the frame's labels and the text; measured
#: 243-316 B)
CSV_PER_ROW = 400
#: a process's fixed share for one cell (solver state, small arrays, allocator slack)
CELL_FIXED = 64 * MiB


#: Most memo entries (segment energies and segment bounds together) a solve stores per second of its
#: time limit, in the hash-mapped tables: measured at most 40,000/s (branch-price and coalition-br,
#: a cold 167 x 500 oracle, 20 s, 2026-12-24: 0.30 and 0.78 million entries), with a margin of 6.
MEMO_ENTRIES_PER_S = 250_000
#: Bytes per entry of a hash-mapped memo table (a Python dict of int -> float, with its objects).
HASH_ENTRY_BYTES = 112


def memo_bytes(s: Sizes, time_limit_s: float | None = None) -> int:
    """The route oracle's two memos (segment energies and segment bounds).

    Tables up to :data:`~mes_bench.routes.segments.DENSE_LIMIT` entries are dense (``float64``
    and a ``bool`` mask, zeroed pages touched as entries are stored: counted whole); larger ones
    are hash maps holding only what a solve stores: at most every possible segment in each memo,
    and under a time limit at most :data:`MEMO_ENTRIES_PER_S` per second of it.
    """
    from mes_bench.routes.segments import DENSE_LIMIT

    N, M = s.n_robots, s.n_sensors
    tables = (M ** 3, N * M * (M + 1), N * M * M, N * M)
    dense = sum(9 * t for t in tables if t <= DENSE_LIMIT)
    entries = 2 * s.segments if any(t > DENSE_LIMIT for t in tables) else 0
    if time_limit_s is not None:
        entries = min(entries, int(MEMO_ENTRIES_PER_S * float(time_limit_s)))
    return int(2 * dense + HASH_ENTRY_BYTES * entries)


def table_bytes(s: Sizes) -> int:
    """A built action table held in memory: sequences, energies, the index of its rows (sorted int64
    codes and their rows, :meth:`~mes_bench.actions.ActionTable.build_index`, and the argsort's
    int64 while it is built), segment table, memo."""
    return int(4 * s.n_actions * s.m_max + 8 * s.n_robots * s.n_actions + 24 * s.n_actions
               + s.segments * (12 + 8 * s.n_robots) + memo_bytes(s))


def table_build_bytes(s: Sizes) -> int:
    """Peak memory of building the action table (and what it holds afterwards)."""
    return int(BUILD_PER_SLOT * s.slots + BUILD_PER_ENTRY * s.n_robots * s.n_actions
               + PLAN_PER_SEGMENT * s.segments + table_bytes(s) + CELL_FIXED)


def table_views_bytes(s: Sizes) -> int:
    """Working memory of a learner or heuristic on the table (views and utilities)."""
    return int(VIEWS_PER_SLOT * s.slots + WORK_PER_ENTRY * s.n_robots * s.n_actions
               + 16 * s.n_actions * s.words)


def oracle_bytes(s: Sizes) -> int:
    """A solver that reads only the route oracle, beyond the memos: planning batches, labels, small
    per-robot arrays."""
    return int(planning_bytes(s) + CELL_FIXED)


def reads_table(solver, has_table: bool) -> bool:
    """Whether ``solver`` will read the action table (it needs it, or prefers it and it is there)."""
    return bool(getattr(solver, "needs_table", True) or (getattr(solver, "prefers_table", False) and has_table))


def solver_bytes(solver, s: Sizes, *, has_table: bool = True, time_limit_s: float | None = None) -> int:
    """Estimated peak memory of one cell of ``solver`` on a unit of sizes ``s``.

    A solver's :meth:`~mes_bench.solving.base.SolverBase.memory_bytes` gives its working memory
    beyond a table it reads (which this function adds); where it gives ``None``, table-reading
    solvers get :func:`table_views_bytes` and the others :func:`oracle_bytes`, each plus the solver's
    :meth:`~mes_bench.solving.base.SolverBase.extra_memory_bytes`. A solver without
    the table holds the oracle's memos (:func:`memo_bytes`), which grow with its ``time_limit_s``.
    """
    table = reads_table(solver, has_table)
    hook = getattr(solver, "memory_bytes", None)  # SolverBase declares it; a bare object may not
    own = hook(s, table=table) if hook is not None else None
    if own is not None:
        own = int(own)
    else:
        own = table_views_bytes(s) if table else oracle_bytes(s)
        extra = getattr(solver, "extra_memory_bytes", None)
        own += int(extra(s, table=table)) if extra is not None else 0
    return int((table_bytes(s) if table else memo_bytes(s, time_limit_s)) + own + CELL_FIXED)


def fmt_bytes(n: float | None) -> str:
    """``n`` bytes as KiB/MiB/GiB with 3 significant digits (``unlimited`` for ``None``)."""
    if n is None:
        return "unlimited"
    n = float(n)
    for unit, size in (("GiB", GiB), ("MiB", MiB), ("KiB", 1024)):
        if n >= size:
            return f"{n / size:.3g} {unit}"
    return f"{n:.0f} B"


_UNITS = {"": 1, "b": 1, "k": 1024, "kb": 1000, "kib": 1024, "m": MiB, "mb": 1000 ** 2, "mib": MiB,
          "g": GiB, "gb": 1000 ** 3, "gib": GiB, "t": 1024 ** 4, "tb": 1000 ** 4, "tib": 1024 ** 4}


def parse_bytes(text: str) -> int | None:
    """``"4G"``, ``"512MiB"``, ``"1.5GB"``, ``"2000000"`` -> bytes; ``none``/``off`` -> ``None``.

    Raises
    ------
    ValueError
        Anything else, zero, negative or not finite.
    """
    t = str(text).strip().lower()
    if t in ("none", "off", "unlimited"):
        return None
    m = re.fullmatch(r"([0-9]*\.?[0-9]+(?:e[0-9]+)?)\s*([a-z]*)", t)
    if not m or m.group(2) not in _UNITS:
        raise ValueError(f"expected a size such as 4G, 512M or 'none', got {text!r}")
    value = float(m.group(1)) * _UNITS[m.group(2)]
    if not (math.isfinite(value) and value >= 1):
        raise ValueError(f"expected a positive size, got {text!r}")
    return int(value)


def skip_reason(need: int, limit: int | None, what: str) -> str | None:
    """The ``skipped`` reason when ``need`` bytes exceed ``limit`` (``None`` when it fits)."""
    if limit is None or need <= limit:
        return None
    return (f"{what} needs about {fmt_bytes(need)}, above the memory limit of {fmt_bytes(limit)} "
            f"(--memory-limit); lower m_max, split the team (--partition) or raise the limit")


# -- what a process holds ------------------------------------------------------------------------
def rss_bytes(pid: int | None = None) -> int | None:
    """Resident memory of process ``pid`` (this one by default), or ``None`` where unknown."""
    try:
        with open(f"/proc/{pid or 'self'}/statm", encoding="ascii") as f:
            return int(f.read().split()[1]) * os.sysconf("SC_PAGE_SIZE")
    except (OSError, ValueError, IndexError):
        return None


def peak_rss_bytes() -> int | None:
    """Peak resident memory of this process (``VmHWM``), or ``None`` where unknown."""
    try:
        with open("/proc/self/status", encoding="ascii") as f:
            for line in f:
                if line.startswith("VmHWM:"):
                    return int(line.split()[1]) * 1024
    except (OSError, ValueError, IndexError):
        pass
    return None


def reset_peak_rss() -> bool:
    """Reset this process's ``VmHWM`` (Linux); whether it could."""
    try:
        with open("/proc/self/clear_refs", "w", encoding="ascii") as f:
            f.write("5")
        return True
    except OSError:
        return False
