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
  each worker pays its own warm-up (imports, solver start-up) before its first timing. The
  hard stop holds there too: each cell reports its start (a Dask event on
  :data:`DASK_TOPIC`), and a cell still running :func:`~mes_bench.bench.workers.hard_stop_s`
  after the runner saw it start is cancelled and its worker restarted by the worker's nanny
  (the row is ``error``, "killed: ..."). Workers without a nanny (``processes=False``
  clusters: threads of one process) cannot be stopped; the runner warns once and waits.
  Memory is Dask's to watch (its nanny's ``memory_limit``).

Timings from parallel runs are measured while other cells run beside them; rows carry
``workers`` (how many ran at once) so the report can say so, and ``isolated`` (whether the
cell ran in a worker process).
"""

from __future__ import annotations

import dataclasses
import time
from typing import Callable, Iterable, Iterator

from mes_bench.bench.cell import failed_row, run_job, uses_table
from mes_bench.bench.memory import MiB, solver_bytes
from mes_bench.solving.sizes import Sizes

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
    return solver_bytes(solver, Sizes.of(problem), has_table=uses_table(solver, prep, config),
                        time_limit_s=config.time_limit_for(prep.instance)) >= ISOLATE_ABOVE_BYTES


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


#: The Dask event topic on which each cell reports that it started (its worker's address).
DASK_TOPIC = "mes-bench-cell-start"
#: How often the runner looks at the Dask cells' events and clocks (s).
DASK_POLL_S = 0.25


def _tagged(cell, prep, config, token: str | None = None, registration: tuple | None = None):
    """A cell on a Dask worker: register a run-time solver if needed, say it started, run it."""
    if registration is not None:
        from mes_bench.bench.workers import _register

        _register(*registration)
    if token is not None:
        try:
            from distributed import get_worker

            get_worker().log_event(DASK_TOPIC, {"token": token, "worker": get_worker().address})
        except Exception:  # not on a Dask worker (tests call this directly): no watchdog
            pass
    return cell, _job(prep, cell[1], cell[2], config)


def _dask(cells, preps, config, scheduler):
    import uuid
    import warnings

    from dask.distributed import Client, wait
    from distributed.client import FuturesCancelledError

    from mes_bench.bench.workers import hard_stop_s, runtime_registration

    client = scheduler if isinstance(scheduler, Client) else Client(scheduler)
    run_id = uuid.uuid4().hex[:12]

    def stop_of(cell):
        return hard_stop_s(config.time_limit_for(preps[cell[0]].instance))

    try:
        scattered: dict = {}
        regs = {name: runtime_registration(name) for name in {c[1] for c in cells}}
        futures, tokens, tries = {}, {}, {}

        def submit(n: int, cell) -> None:
            i = cell[0]
            if i not in scattered or scattered[i].status != "finished":  # first time, or lost with a restart
                scattered[i] = client.scatter(preps[i], broadcast=True)
            token = f"{run_id}-{n}-{tries.get(n, 0)}"
            f = client.submit(_tagged, cell, scattered[i], config, token, regs[cell[1]], pure=False, retries=0)
            futures[f], tokens[token] = (n, cell), f
            pending.add(f)

        pending: set = set()
        for n, cell in enumerate(cells):
            submit(n, cell)
        started: dict = {}  # future -> (worker address, when this process saw it start)
        seen_events = 0
        warned = False
        while pending:
            try:
                done, pending = wait(pending, timeout=DASK_POLL_S, return_when="FIRST_COMPLETED")
            except TimeoutError:  # nothing finished within the poll
                done = set()
            except FuturesCancelledError:  # its unit's data went with a restarted worker: submit it again
                done = set()
                for f in [f for f in pending if f.cancelled()]:
                    pending.discard(f)
                    n, cell = futures.pop(f)
                    tries[n] = tries.get(n, 0) + 1
                    if tries[n] > 3:
                        yield tuple(cell), failed_row(preps[cell[0]], cell[1], cell[2], config,
                                                      error="died: its Dask task was cancelled three times",
                                                      info={"died": True})
                    else:
                        submit(n, cell)
            for f in done:
                yield _dask_row(f, futures[f][1], preps, config, started)
            if not pending or all(stop_of(futures[f][1]) is None for f in pending):
                continue
            events = client.get_events(DASK_TOPIC)
            now = time.perf_counter()
            for _, msg in list(events)[seen_events:]:
                f = tokens.get(msg.get("token")) if isinstance(msg, dict) else None
                if f is not None and f in pending and f not in started:
                    started[f] = (msg.get("worker"), now)
            seen_events = len(events)
            late = [f for f in pending if f in started and stop_of(futures[f][1]) is not None
                    and now - started[f][1] > stop_of(futures[f][1])]
            for f in late:
                worker, t0 = started[f]
                cell = futures[f][1]
                limit_s = stop_of(cell)
                if not _has_nanny(client, worker):
                    if not warned:
                        warnings.warn(f"a cell ran past its hard stop ({limit_s:.1f} s) on Dask worker {worker}, "
                                      "which has no nanny and cannot be restarted: waiting for it", RuntimeWarning,
                                      stacklevel=2)
                        warned = True
                    started[f] = (worker, float("inf"))  # warned once; wait for it
                    continue
                f.cancel()
                client.restart_workers([worker], raise_for_error=False)
                pending.discard(f)
                elapsed = now - t0
                yield cell, failed_row(preps[cell[0]], cell[1], cell[2], config,
                                       error=f"killed: ran {elapsed:.1f} s, past its time limit of "
                                             f"{config.time_limit_for(preps[cell[0]].instance):g} s "
                                             f"(hard stop at {limit_s:.1f} s; "
                                             f"Dask worker {worker} restarted)",
                                       info={"killed": "time", "hard_stop_s": limit_s, "dask_worker": worker},
                                       wall_s=elapsed)
    finally:
        if client is not scheduler:
            client.close()


def _dask_row(future, cell, preps, config, started):
    """The row of a finished Dask future: its own, or an ``error`` row if the task failed outside the solver."""
    cell = tuple(cell)
    try:
        got, row = future.result()
        return tuple(got), row
    except Exception as exc:  # the worker died (KilledWorker), a pickling error, ...
        worker, t0 = started.get(future, (None, None))
        wall = time.perf_counter() - t0 if t0 is not None and t0 != float("inf") else float("nan")
        return cell, failed_row(preps[cell[0]], cell[1], cell[2], config,
                                error=f"died: the Dask task failed outside the solver: {type(exc).__name__}: {exc}",
                                info={"died": True, "dask_worker": worker}, wall_s=wall)


def _has_nanny(client, worker) -> bool:
    try:
        return bool(client.scheduler_info()["workers"][worker].get("nanny"))
    except Exception:
        return False


#: Seconds to wait for a Dask scheduler to answer before a run refuses it (before any table is built).
SCHEDULER_TIMEOUT_S = 5.0


def scheduler_problem(scheduler, timeout_s: float = SCHEDULER_TIMEOUT_S) -> str | None:
    """Why the Dask ``scheduler`` (an address) cannot be used, or ``None``: checked before any work,
    so an unreachable one is a clear error and not a wait and a traceback after every table was built."""
    if scheduler is None or not isinstance(scheduler, str):
        return None
    try:
        from dask.distributed import Client
    except ImportError:
        return "needs dask.distributed, which is not installed (pip install \"dask[distributed]\")"
    try:
        client = Client(scheduler, timeout=timeout_s)
    except (OSError, TimeoutError, ValueError) as exc:
        return f"cannot reach the scheduler within {timeout_s:g} s ({type(exc).__name__}: {exc})"
    try:
        if not client.nthreads():
            return "the scheduler has no workers"
    finally:
        client.close()
    return None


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
