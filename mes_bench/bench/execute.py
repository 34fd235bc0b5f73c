"""Where cells run: in this process, in local worker processes (joblib), or on Dask.

Cells (instance x solver x seed) are independent, so the runner hands a list of them to an
executor and receives each finished row as soon as it exists, in whatever order they
finish; the runner writes every row at once (``cells.jsonl``) and sorts the merged table
itself, so the results do not depend on the executor or the number of workers.

* ``jobs = 1`` without a scheduler: one after another in this process;
* ``jobs = N``: N local processes (joblib's ``loky`` backend);
* ``scheduler = "tcp://host:port"`` (or a ``dask.distributed.Client``): Dask distributed;
  each worker pays its own warm-up (imports, solver start-up) before its first timing.

Timings from parallel runs are measured while other cells run beside them; rows carry
``workers`` (how many ran at once) so the report can say so.
"""

from __future__ import annotations

import dataclasses
from typing import Iterable, Iterator

from mes_bench.bench.cell import run_cell
from mes_bench.registry import solver_class


def _job(prep, solver: str, seed: int, config) -> dict:
    solver_class(solver).warmup()  # once per worker process; a no-op afterwards
    return run_cell(prep, solver, seed, config)


def execute(cells: Iterable[tuple], preps: list, config, *, jobs: int = 1, scheduler=None) -> Iterator[tuple[tuple, dict]]:
    """Run ``cells`` (``(unit index, solver, seed)``), yielding ``(cell, row)`` as each finishes."""
    cells = list(cells)
    config = dataclasses.replace(config, scheduler=None)  # a Client does not travel to workers
    if scheduler is not None:
        yield from _dask(cells, preps, config, scheduler)
    elif jobs > 1:
        yield from _joblib(cells, preps, config, jobs)
    else:
        for cell in cells:
            i, name, seed = cell
            yield cell, _job(preps[i], name, seed, config)


def _joblib(cells, preps, config, jobs: int):
    from joblib import Parallel, delayed

    parallel = Parallel(n_jobs=jobs, backend="loky", return_as="generator_unordered")
    tagged = parallel(delayed(_tagged)(cell, preps[cell[0]], config) for cell in cells)
    for cell, row in tagged:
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
