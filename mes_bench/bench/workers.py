"""Cells in child processes the runner watches, and kills when they overrun.

A :class:`WorkerPool` keeps ``size`` worker processes (``spawn``: fresh interpreters, no
state or threads inherited from the runner). Each receives the units it needs once (the
pickled :class:`~mes_bench.bench.cell.Prepared`), then cells one at a time, and sends back
each cell's row; the pool outlives one call, so studies that run cells in many batches pay
the workers' start-up (imports, solver warm-up) once. The runner waits on the workers' pipes and process handles together and,
every :data:`POLL_S`:

* a worker whose cell has run (from the moment the worker starts it, after reading its unit)
  past :func:`hard_stop_s` (the time limit x
  :data:`HARD_STOP_FACTOR` + :data:`HARD_STOP_GRACE_S`) is killed: the solver ignored its
  time limit; the cell's row is ``error`` ("killed: ran ... past its time limit"), with no
  plan. ``error``, not ``time_limit``: ``time_limit`` promises the best plan found within the
  budget, and a killed solver broke the contract;
* a worker whose resident memory grew by more than the memory limit (plus
  :data:`MEMORY_SLACK`) over what it held before the cell is killed; the row is ``error``
  ("killed: memory ...");
* a worker that died on its own (a segmentation fault, ``std::bad_alloc`` aborting the
  process, the kernel's out-of-memory killer) gives an ``error`` row saying so, with the
  last lines it wrote to standard error.

The other cells go on, in a new worker where needed. Rows of dead cells are logged like any
other, so a resumed run does not hit the same cell again. Workers exit with the runner:
``PR_SET_PDEATHSIG`` on Linux, and everywhere a thread that exits when the parent changes.
A worker's standard error goes to a file the runner copies to its own after each cell.
"""

from __future__ import annotations

import os
import signal
import sys
import tempfile
import threading
import time
import traceback
from collections import deque
from pathlib import Path

from mes_bench.bench.memory import MiB, fmt_bytes, rss_bytes

#: A cell is killed after ``time_limit x HARD_STOP_FACTOR + HARD_STOP_GRACE_S`` seconds.
HARD_STOP_FACTOR = 1.5
HARD_STOP_GRACE_S = 10.0
#: How often the runner looks at its workers (s).
POLL_S = 0.1
#: Growth of a worker's memory above the limit tolerated before it is killed (allocator slack).
MEMORY_SLACK = 256 * MiB
#: How long a worker may take to start (imports, warm-up) before it counts as dead (s).
START_TIMEOUT_S = 300.0


def hard_stop_s(time_limit_s: float | None) -> float | None:
    """Seconds after which a cell is killed (``None``: no time limit, never)."""
    if time_limit_s is None:
        return None
    return float(time_limit_s) * HARD_STOP_FACTOR + HARD_STOP_GRACE_S


# -- the worker process ---------------------------------------------------------------------------------
def _die_with_parent(parent_pid: int) -> None:
    """Exit when the runner does: the kernel's parent-death signal, and a watching thread."""
    if sys.platform.startswith("linux"):
        try:
            import ctypes

            libc = ctypes.CDLL(None, use_errno=True)
            libc.prctl(1, int(signal.SIGKILL), 0, 0, 0)  # PR_SET_PDEATHSIG
        except (OSError, AttributeError):
            pass
    if os.getppid() != parent_pid:  # the runner died before the signal was armed
        os._exit(1)

    def watch() -> None:
        while True:
            time.sleep(0.5)
            if os.getppid() != parent_pid:
                os._exit(1)

    threading.Thread(target=watch, name="mes-bench-parent-watch", daemon=True).start()


def runtime_registration(name: str) -> tuple | None:
    """``(name, module, qualname, preset)`` of a solver registered at run time (not a built-in
    or an entry point), which a fresh worker process must register too; ``None`` otherwise."""
    from mes_bench.registry import BUILTIN, solver_spec

    if name in BUILTIN:
        return None
    spec = solver_spec(name)
    module = spec.cls.__module__
    if module == "__main__":  # a spawned process cannot import the runner's main script by name
        return None
    return name, module, spec.cls.__qualname__, dict(spec.preset)


def _register(name: str, module: str, qualname: str, preset: dict) -> None:
    """Register, in a worker, a solver the runner registered at run time (errors: its cell says so)."""
    from importlib import import_module

    from mes_bench.registry import register, solver_names

    try:
        if name in solver_names():
            return
        obj = import_module(module)
        for part in qualname.split("."):
            obj = getattr(obj, part)
        register(obj, name, **preset)
    except Exception:
        traceback.print_exc(limit=4)


def worker_main(conn, parent_pid: int, stderr_path: str, warm: tuple[str, ...] = ()) -> None:
    """A worker's loop: ``("unit", token, prep)``, ``("keep", tokens)``, ``("register", name, module,
    qualname, preset)``, ``("cell", token, cell, config)``, ``("stop",)``.

    The solvers named in ``warm`` are warmed up (imports, solver start-up) before the worker
    says it is ready, so no cell's clock counts them.
    """
    _die_with_parent(parent_pid)
    try:
        fd = os.open(stderr_path, os.O_WRONLY | os.O_APPEND | os.O_CREAT, 0o600)
        os.dup2(fd, 2)
        os.close(fd)
    except OSError:
        pass
    from mes_bench.bench.cell import run_job as _job
    from mes_bench.registry import solver_class

    for name in warm:
        try:
            solver_class(name).warmup()
        except Exception:  # not registered here yet, or a failing warm-up: its cell says so
            pass

    units: dict = {}
    conn.send(("ready", os.getpid(), rss_bytes()))
    while True:
        try:
            msg = conn.recv()
        except (EOFError, OSError):
            os._exit(0)
        if msg[0] == "stop":
            break
        if msg[0] == "unit":
            units[msg[1]] = msg[2]
            continue
        if msg[0] == "keep":
            units = {k: v for k, v in units.items() if k in msg[1]}
            continue
        if msg[0] == "register":
            _register(*msg[1:])
            continue
        token, cell, config = msg[1], msg[2], msg[3]
        try:
            conn.send(("start", cell))  # the cell's clock starts now, not while its messages were read
            row = _job(units[token], cell[1], cell[2], config)
            reply = ("row", cell, row)
        except BaseException:  # run_cell catches solver errors; this is anything else
            reply = ("fail", cell, traceback.format_exc(limit=8))
        sys.stderr.flush()
        try:
            conn.send(reply)
        except Exception:
            conn.send(("fail", cell, traceback.format_exc(limit=8)))
    conn.close()


# -- the runner's side ------------------------------------------------------------------------------------
class _Worker:
    """One worker process and what the runner knows about it."""

    def __init__(self, ctx, stderr_dir: str, warm: tuple[str, ...]):
        self.conn, child = ctx.Pipe(duplex=True)
        fd, self.stderr_path = tempfile.mkstemp(prefix="worker-", suffix=".err", dir=stderr_dir)
        os.close(fd)
        self.process = ctx.Process(target=worker_main, args=(child, os.getpid(), self.stderr_path, warm),
                                   name="mes-bench-worker", daemon=True)
        self.process.start()
        child.close()
        self.started = time.perf_counter()
        self.ready = False
        self.baseline: int | None = None
        self.units: set[str] = set()
        self.registered: set[str] = set()
        self.eof = False  # its pipe was closed (a closed pipe polls readable for ever)
        self.cell: tuple | None = None
        self.cell_start = 0.0
        self.cell_running = False  # the worker said it started the cell (its clock runs)
        self.cell_rss0: int | None = None
        self.err_offset = 0
        self.cell_err_offset = 0

    @property
    def pid(self) -> int:
        return self.process.pid

    def stderr_since(self, offset: int) -> str:
        try:
            with open(self.stderr_path, "rb") as f:
                f.seek(offset)
                return f.read().decode("utf-8", "replace")
        except OSError:
            return ""

    def forward_stderr(self) -> None:
        """Copy what the worker wrote to standard error since last time to ours."""
        text = self.stderr_since(self.err_offset)
        if text:
            self.err_offset += len(text.encode("utf-8", "replace"))
            sys.stderr.write(text)
            sys.stderr.flush()

    def kill(self) -> None:
        if self.process.is_alive():
            try:
                os.kill(self.pid, signal.SIGKILL)
            except (ProcessLookupError, PermissionError):
                pass
        self.process.join(5)
        self.conn.close()

    def close(self) -> None:
        try:
            self.conn.send(("stop",))
        except (OSError, ValueError):
            pass
        self.process.join(2)
        if self.process.is_alive():
            self.kill()
        else:
            self.conn.close()
        Path(self.stderr_path).unlink(missing_ok=True)


def _readable(conn) -> bool:
    try:
        return conn.poll()
    except (OSError, EOFError, ValueError):
        return False


def _death_reason(exitcode: int | None) -> str:
    if exitcode is None:
        return "its process stopped answering"
    if exitcode < 0:
        sig = -exitcode
        try:
            name = signal.Signals(sig).name
        except ValueError:
            name = f"signal {sig}"
        what = {signal.SIGSEGV: "a segmentation fault in native code",
                signal.SIGABRT: "an abort (for example std::bad_alloc: out of memory in native code)",
                signal.SIGKILL: "killed from outside (the kernel's out-of-memory killer, or a user)",
                signal.SIGBUS: "a bus error in native code",
                signal.SIGFPE: "a floating-point exception in native code"}.get(sig, "a signal")
        return f"its process died of {name}: {what}"
    return f"its process exited with status {exitcode} without a result"


def _tail(text: str, lines: int = 6, chars: int = 1500) -> str:
    kept = [ln for ln in text.strip().splitlines() if ln.strip()][-lines:]
    return "\n".join(kept)[-chars:]


def unit_token(prep) -> str:
    """What identifies a unit's content in a worker: its name, energies' key and whether it has a table."""
    return f"{prep.name}|{prep.key}|{int(prep.problem.has_table)}"


class WorkerPool:
    """``size`` worker processes running cells (module docstring); reusable across runs.

    Parameters
    ----------
    size
        Workers at once.
    """

    def __init__(self, size: int):
        import multiprocessing

        self.size = max(1, int(size))
        self.ctx = multiprocessing.get_context("spawn")
        self.stderr_dir = tempfile.mkdtemp(prefix="mes-bench-workers-")
        self.workers: list[_Worker] = []
        self.started = 0
        self.warm: tuple[str, ...] = ()

    # -- lifecycle ----------------------------------------------------------------------
    def _spawn(self) -> _Worker:
        os.makedirs(self.stderr_dir, exist_ok=True)
        w = _Worker(self.ctx, self.stderr_dir, self.warm)
        self.workers.append(w)
        self.started += 1
        return w

    def _drop(self, w: _Worker, *, kill: bool) -> None:
        if kill:
            w.kill()
        w.forward_stderr()
        Path(w.stderr_path).unlink(missing_ok=True)
        if w in self.workers:
            self.workers.remove(w)

    def close(self) -> None:
        """Stop every worker (killing those that do not stop) and remove their files."""
        for w in list(self.workers):
            w.close()
        self.workers.clear()
        try:
            os.rmdir(self.stderr_dir)
        except OSError:
            pass

    # -- running ------------------------------------------------------------------------
    def _assign(self, w: _Worker, cell: tuple, preps: list, config) -> None:
        token = unit_token(preps[cell[0]])
        if token not in w.units:
            w.conn.send(("unit", token, preps[cell[0]]))
            w.units.add(token)
        if cell[1] not in w.registered:
            reg = runtime_registration(cell[1])
            if reg is not None:
                w.conn.send(("register", *reg))
            w.registered.add(cell[1])
        w.cell = cell
        w.cell_err_offset = w.err_offset
        w.cell_rss0 = rss_bytes(w.pid) or w.baseline
        w.conn.send(("cell", token, cell, config))
        w.cell_start = time.perf_counter()
        w.cell_running = False

    def _dead_row(self, w: _Worker, failed, error: str, info: dict) -> tuple[tuple, dict]:
        cell = w.cell
        wall = time.perf_counter() - w.cell_start
        err = _tail(w.stderr_since(w.cell_err_offset))
        if err:
            info = {**info, "stderr": err}
        info = {**info, "wall_s_at_death": wall}
        w.cell = None
        return cell, failed(cell, error, info, wall)

    def run(self, cells, preps: list, config, failed):
        """Run ``cells`` of ``preps``, yielding ``(cell, row)`` as each finishes (in any order).

        ``failed(cell, error, info, wall_s) -> row`` makes the row of a cell that gave none.
        The workers stay up for the next call when every cell finished; an interruption
        (an exception, or the caller abandoning the generator) stops them all.
        """
        from multiprocessing.connection import wait

        pending = deque(cells)
        if not self.workers:
            self.warm = tuple(dict.fromkeys(c[1] for c in pending))
        tokens = {unit_token(p) for p in preps}
        for w in self.workers:  # units of earlier calls are not needed any more
            stale = w.units - tokens
            if stale:
                try:
                    w.conn.send(("keep", tokens & w.units))
                except (OSError, ValueError):
                    pass
                w.units &= tokens
        mem_limit = config.memory_limit_bytes
        finished = False
        try:
            while pending or self._busy():
                while pending and len(self.workers) < min(self.size, len(pending) + self._busy()):
                    self._spawn()
                for w in list(self.workers):
                    if w.ready and w.cell is None and pending:
                        cell = pending.popleft()
                        try:
                            self._assign(w, cell, preps, config)
                        except (OSError, ValueError):  # the worker died between cells: not this cell's fault
                            w.cell = None
                            pending.appendleft(cell)
                            self._drop(w, kill=True)
                waiting = {w.conn: w for w in self.workers}
                sentinels = {w.process.sentinel: w for w in self.workers}
                ready = wait(list(waiting) + list(sentinels), timeout=POLL_S)
                now = time.perf_counter()
                for r in ready:
                    w = waiting.get(r)
                    if w is None:
                        continue
                    try:
                        msg = w.conn.recv()
                    except (EOFError, OSError):
                        w.eof = True  # nothing more will come: its sentinel says why
                        continue
                    if msg[0] == "start" and w.cell is not None:
                        w.cell_start, w.cell_running = time.perf_counter(), True
                        w.cell_rss0 = rss_bytes(w.pid) or w.cell_rss0
                    elif msg[0] == "ready":
                        w.ready, w.baseline = True, msg[2]
                    elif msg[0] in ("row", "fail") and w.cell is not None:
                        cell = w.cell
                        w.cell = None
                        w.forward_stderr()
                        if msg[0] == "row":
                            row = msg[2]
                        else:
                            row = failed(cell, "the cell's process failed outside the solver",
                                         {"traceback": msg[2]}, now - w.cell_start)
                        yield cell, row
                for w in list(self.workers):
                    if not w.process.is_alive():
                        if w.cell is not None and not w.eof and _readable(w.conn):
                            continue  # a row sent just before exiting: read it first
                        w.process.join(1)
                        why = _death_reason(w.process.exitcode)
                        if w.cell is not None:
                            yield self._dead_row(w, failed, f"died: {why}",
                                                 {"died": True, "exitcode": w.process.exitcode})
                        elif not w.ready and pending:  # died while starting: its next cell says why
                            w.cell, w.cell_start = pending.popleft(), now
                            yield self._dead_row(w, failed, f"died while starting: {why}",
                                                 {"died": True, "exitcode": w.process.exitcode})
                        self._drop(w, kill=False)
                        continue
                    if w.cell is None:
                        if not w.ready and now - w.started > START_TIMEOUT_S and pending:
                            w.cell, w.cell_start = pending.popleft(), now
                            self._drop(w, kill=True)
                            yield self._dead_row(w, failed, f"killed: its process did not start within "
                                                            f"{START_TIMEOUT_S:.0f} s", {"killed": "start"})
                        continue
                    elapsed = now - w.cell_start
                    if not w.cell_running:  # still reading its unit or registering its solver
                        if elapsed > START_TIMEOUT_S:
                            self._drop(w, kill=True)
                            yield self._dead_row(w, failed, f"killed: its process did not start the cell "
                                                            f"within {START_TIMEOUT_S:.0f} s", {"killed": "start"})
                        continue
                    cell_limit = config.time_limit_for(preps[w.cell[0]].instance)
                    limit_s = hard_stop_s(cell_limit)
                    if limit_s is not None and elapsed > limit_s:
                        self._drop(w, kill=True)
                        yield self._dead_row(
                            w, failed, f"killed: ran {elapsed:.1f} s, past its time limit of "
                                       f"{cell_limit:g} s (hard stop at {limit_s:.1f} s)",
                            {"killed": "time", "hard_stop_s": limit_s})
                        continue
                    rss = rss_bytes(w.pid)
                    if mem_limit is not None and rss is not None and w.cell_rss0 is not None:
                        growth = rss - w.cell_rss0
                        if growth > mem_limit + MEMORY_SLACK:
                            self._drop(w, kill=True)
                            yield self._dead_row(
                                w, failed, f"killed: its memory grew by {fmt_bytes(growth)}, past the memory "
                                           f"limit of {fmt_bytes(mem_limit)} (--memory-limit)",
                                {"killed": "memory", "memory_limit_bytes": int(mem_limit),
                                 "memory_growth_bytes": int(growth)})
            finished = True
        finally:
            if not finished:
                self.close()

    def _busy(self) -> int:
        return sum(w.cell is not None for w in self.workers)
