"""Where cells run: in this process, in worker processes the runner watches, or on Dask.

Cells (instance x solver x seed) are independent, so the runner hands a list of them to an
executor and receives each finished row as soon as it exists, in whatever order they
finish; the runner writes every row at once (``cells.jsonl``) and sorts the merged table
itself, so the results do not depend on the executor or the number of workers.

* ``jobs = 1`` without a scheduler: one after another. Cells the runner marks ``isolated``
  (large memory estimates, ``--isolate always``, cells that crashed the process before) run
  in one worker process (:class:`~mes_bench.bench.workers.WorkerPool`) that can be killed
  when the cell overruns its time or memory, or dies on its own; the others in this process
  (the fast path: no start-up, nothing pickled);
* ``jobs = N``: N worker processes, every cell isolated;
* ``scheduler = "tcp://host:port"`` (or a ``dask.distributed.Client``): Dask distributed;
  each worker pays its own warm-up (imports, solver start-up) before its first timing, and
  Dask's own worker management applies (no hard stop of ours).

Timings from parallel runs are measured while other cells run beside them; rows carry
``workers`` (how many ran at once) so the report can say so, and ``isolated`` (whether the
cell ran in a worker process).
"""

from __future__ import annotations

import dataclasses
from typing import Callable, Iterable, Iterator

from mes_bench.bench.cell import failed_row, run_job
from mes_bench.bench.memory import MiB, Sizes, solver_bytes

#: With ``isolate = "auto"``, cells estimated to need at least this much memory run in a worker.
ISOLATE_ABOVE_BYTES = 256 * MiB


_job = run_job  # the name workers and tests have used


def wants_isolation(prep, solver, config) -> bool:
    """Whether ``solver``'s cell on ``prep`` runs in a worker process under ``config.isolate``."""
    if config.isolate == "always" or config.jobs > 1:
        return True
    if config.isolate == "never":
        return False
    problem = prep.problem
    return solver_bytes(solver, Sizes.of(problem), has_table=problem.has_table) >= ISOLATE_ABOVE_BYTES


def execute(cells: Iterable[tuple], preps: list, config, *, jobs: int = 1, scheduler=None,
            isolated: Iterable[tuple] = (), on_start: Callable[[tuple], None] | None = None,
            on_end: Callable[[tuple], None] | None = None) -> Iterator[tuple[tuple, dict]]:
    """Run ``cells`` (``(unit index, solver, seed)``), yielding ``(cell, row)`` as each finishes.

    ``isolated`` cells run in a worker process (all of them with ``jobs > 1``); ``on_start`` and
    ``on_end`` are called around each cell run in this process (the runner marks it, so a crash
    of this process is known on the next resume).
    """
    cells = list(cells)
    config = dataclasses.replace(config, scheduler=None)  # a Client does not travel to workers
    if scheduler is not None:
        yield from _dask(cells, preps, config, scheduler)
        return
    if jobs > 1:
        yield from _pool(cells, preps, config, jobs)
        return
    iso = set(map(tuple, isolated))
    for cell in cells:
        if tuple(cell) in iso:
            continue
        i, name, seed = cell
        if on_start:
            on_start(cell)
        row = _job(preps[i], name, seed, config)
        if on_end:
            on_end(cell)
        yield cell, row
    rest = [c for c in cells if tuple(c) in iso]
    if rest:
        yield from _pool(rest, preps, config, 1)


_POOLS: dict[int, object] = {}


def shared_pool(size: int):
    """The process's :class:`~mes_bench.bench.workers.WorkerPool` of ``size`` workers (started lazily)."""
    pool = _POOLS.get(size)
    if pool is None:
        import atexit

        from mes_bench.bench.workers import WorkerPool

        pool = _POOLS[size] = WorkerPool(size)
        atexit.register(pool.close)
    return pool


def close_pools() -> None:
    """Stop every worker process of this process's pools."""
    for pool in _POOLS.values():
        pool.close()


def _pool(cells, preps, config, size: int):
    def failed(cell, error, info, wall):
        return failed_row(preps[cell[0]], cell[1], cell[2], config, error=error, info=info, wall_s=wall)

    for cell, row in shared_pool(size).run(cells, preps, config, failed):
        row["isolated"] = True
        yield tuple(cell), row


def _tagged(cell, prep, config):
    return cell, _job(prep, cell[1], cell[2], config)


def _dask(cells, preps, config, scheduler):
    from dask.distributed import Client, as_completed

    client = scheduler if isinstance(scheduler, Client) else Client(scheduler)
    try:
        scattered = {i: client.scatter(preps[i], broadcast=True) for i in sorted({c[0] for c in cells})}
        futures = {client.submit(_tagged, cell, scattered[cell[0]], config, pure=False): cell for cell in cells}
        for future in as_completed(futures):
            cell, row = future.result()
            yield tuple(cell), row
    finally:
        if client is not scheduler:
            client.close()


def worker_count(jobs: int, scheduler) -> int:
    """How many cells run at once under these settings."""
    if scheduler is None:
        return max(1, jobs)
    from dask.distributed import Client

    client = scheduler if isinstance(scheduler, Client) else None
    if client is None:
        client = Client(scheduler)
        try:
            return max(1, sum(client.nthreads().values()))
        finally:
            client.close()
    return max(1, sum(client.nthreads().values()))
