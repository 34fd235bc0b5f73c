"""Reliability (issue 12): bounded memory and time, a cache that cannot lie, resume that trusts
nothing, output paths checked before any work, a full disk, a locked run folder.

Every instance here is tiny (2 robots, 4-6 sensors, the turn-line planner) so the whole file
stays cheap; the one test that runs cells in worker processes starts them once, in parallel.
"""

from __future__ import annotations

import errno
import fcntl
import json
import os
import signal
import subprocess
import sys
import time
import warnings
from pathlib import Path

import numpy as np
import pytest

from mes_bench.actions import CacheWarning, build_action_table, content_checksum
from mes_bench.bench import workers
from mes_bench.bench.config import RunConfig
from mes_bench.bench.memory import GiB, MiB, parse_bytes, solver_bytes, table_build_bytes
from mes_bench.solving.sizes import Sizes
from mes_bench.bench.runner import OutputPathError, ResumeWarning, run
from mes_bench.bench.store import FolderBusyError, read_running
from mes_bench.cli import main
from mes_bench.fileio import OutputWriteError
from mes_bench.generate import generate_instance
from mes_bench.paths import make_planner
from mes_bench.registry import get_solver
from tests.bench import misbehave

ROOT = os.geteuid() == 0


def write_instance(folder: Path, n_robots=2, n_sensors=4, m_max=2, seed=3, name=None) -> Path:
    inst = generate_instance(n_robots, n_sensors, m_max, seed, name=name)
    path = folder / f"{inst.name.replace('/', '_')}.json"
    path.write_text(inst.to_json())
    return path


def config(**kw) -> RunConfig:
    base = dict(planner="turn-line", figures=False, time_limit_s=20.0, isolate="never")
    return RunConfig(**{**base, **kw})


def tables(cache: Path) -> list[Path]:
    return sorted((cache / "tables").glob("*.npz")) if (cache / "tables").exists() else []


@pytest.fixture
def misbehaving():
    """The test-* solvers of :mod:`tests.bench.misbehave`, registered for one test only."""
    from mes_bench import registry

    registry.solver_names()  # the built-ins first
    for cls in misbehave.SOLVERS:
        registry.register(cls)
    yield
    for cls in misbehave.SOLVERS:
        registry._SPECS.pop(cls.name, None)


# -- 1. memory -------------------------------------------------------------------------------------------
def test_estimates_catch_the_instances_that_passed_the_entry_count_and_needed_10_to_12_gb():
    full = get_solver("milp-full")
    assert solver_bytes(full, Sizes(3, 16, 6)) > 4 * GiB     # milp-full aborted with std::bad_alloc
    assert table_build_bytes(Sizes(1, 10, 10)) > 4 * GiB       # 9.9 million actions of up to 10 sensors
    # and the estimate does not refuse what runs comfortably: the paper's sizes
    assert table_build_bytes(Sizes(4, 8, 3)) < 256 * MiB
    assert solver_bytes(get_solver("milp"), Sizes(4, 8, 3)) < 256 * MiB
    # m_max counts: the same team and sensors, longer tours, much more memory
    assert table_build_bytes(Sizes(3, 16, 6)) > 50 * table_build_bytes(Sizes(3, 16, 4))


@pytest.mark.parametrize("text, expected", [("4G", 4 * GiB), ("512M", 512 * MiB), ("1.5GB", 1_500_000_000),
                                            ("2000000", 2_000_000), ("none", None)])
def test_memory_limit_sizes_parse(text, expected):
    assert parse_bytes(text) == expected


@pytest.mark.parametrize("text", ["0", "-1G", "4X", "", "nan", "1e400"])
def test_memory_limit_rejects_nonsense(text):
    with pytest.raises(ValueError):
        parse_bytes(text)


def test_a_cell_over_the_memory_limit_is_skipped_with_its_estimate_and_reruns_when_the_limit_rises(tmp_path):
    f = write_instance(tmp_path, 2, 8, 4)
    s = Sizes(2, 8, 4)
    lo, hi = solver_bytes(get_solver("milp"), s), solver_bytes(get_solver("milp-full"), s)
    fits = max(lo, table_build_bytes(s))  # the table is built and milp runs
    assert fits < hi
    limit = (fits + hi) // 2
    out = tmp_path / "out"
    df = run([f], config(solvers=["milp", "milp-full"], memory_limit_bytes=limit), out, progress=False).results
    rows = df.set_index("solver")
    assert rows.loc["milp", "status"] == "optimal"
    assert rows.loc["milp-full", "status"] == "skipped"
    info = json.loads(rows.loc["milp-full", "info"])
    assert info["memory_estimate_bytes"] == hi and info["memory_limit_bytes"] == limit
    assert "memory limit" in info["reason"] and "--memory-limit" in info["reason"]
    again = run([f], config(solvers=["milp", "milp-full"], memory_limit_bytes=None), out, progress=False).results
    again = again.set_index("solver")
    assert bool(again.loc["milp", "resumed"]) and not bool(again.loc["milp-full", "resumed"])
    assert again.loc["milp-full", "status"] == "optimal"
    assert again.loc["milp-full", "energy_j"] == pytest.approx(rows.loc["milp", "energy_j"], rel=1e-9)


def test_no_table_is_built_when_building_it_would_exceed_the_limit(tmp_path):
    f = write_instance(tmp_path)
    cache = tmp_path / "cache"
    df = run([f], config(solvers=["milp", "branch-price"], memory_limit_bytes=8 * MiB, cache_dir=cache),
             tmp_path / "out", progress=False).results
    assert not tables(cache)
    milp = df.set_index("solver").loc["milp"]
    assert milp["status"] == "skipped" and "memory limit of 8 MiB" in json.loads(milp["info"])["reason"]


# -- 1 and 3: cells in worker processes --------------------------------------------------------------------
@pytest.mark.slow
def test_cells_that_crash_overrun_or_outgrow_are_error_rows_the_run_finishes_and_a_resume_reruns_none(
        tmp_path, monkeypatch, misbehaving):
    """Essential and the slowest here (a few seconds): real processes die and are killed."""
    monkeypatch.setattr(workers, "HARD_STOP_GRACE_S", 4.0)
    monkeypatch.setattr(workers, "MEMORY_SLACK", 0)  # the hog grows by 256 MiB, past 160 MiB
    f = write_instance(tmp_path)
    out = tmp_path / "out"
    solvers = ["test-segfault", "test-sleeper", "test-hog", "brute-force"]  # brute force: no warm-up to pay
    cfg = config(solvers=solvers, time_limit_s=0.5, memory_limit_bytes=160 * MiB, jobs=2)
    t0 = time.perf_counter()
    df = run([f], cfg, out, progress=False).results.set_index("solver")
    assert time.perf_counter() - t0 < 60
    assert set(df.index) == set(solvers)
    assert df.loc["brute-force", "status"] == "optimal"
    for name in ("test-segfault", "test-sleeper", "test-hog"):
        assert df.loc[name, "status"] == "error" and df.loc[name, "routes"] == ""
    assert "SIGSEGV" in df.loc["test-segfault", "error"]
    assert json.loads(df.loc["test-segfault", "info"])["exitcode"] == -signal.SIGSEGV
    assert df.loc["test-sleeper", "error"].startswith("killed: ran")
    assert json.loads(df.loc["test-sleeper", "info"])["killed"] == "time"
    assert "memory" in df.loc["test-hog", "error"] and json.loads(df.loc["test-hog", "info"])["killed"] == "memory"
    assert df["isolated"].astype(bool).all()
    # the dead cells are logged like any other: a resume runs none of them again
    again = run([f], cfg, out, progress=False).results
    assert again["resumed"].astype(bool).all()


@pytest.mark.slow
def test_on_dask_a_cell_past_its_hard_stop_is_killed_and_its_worker_restarted(tmp_path, monkeypatch, misbehaving):
    """The hard stop on a Dask cluster: one worker process under a nanny (what restarting needs)."""
    distributed = pytest.importorskip("dask.distributed")
    monkeypatch.setattr(workers, "HARD_STOP_GRACE_S", 2.0)
    f = write_instance(tmp_path)
    solvers = ["test-sleeper", "brute-force"]
    with distributed.LocalCluster(n_workers=1, threads_per_worker=1, processes=True, dashboard_address=None,
                                  silence_logs=50) as cluster, distributed.Client(cluster) as client:
        cfg = config(solvers=solvers, time_limit_s=0.5, scheduler=client)
        t0 = time.perf_counter()
        df = run([f], cfg, tmp_path / "out", progress=False).results.set_index("solver")
        wall = time.perf_counter() - t0
        assert len(client.scheduler_info()["workers"]) == 1  # restarted, not lost
    assert wall < 60  # the sleeper sleeps 120 s
    assert df.loc["brute-force", "status"] == "optimal"
    sleeper = df.loc["test-sleeper"]
    assert sleeper["status"] == "error" and sleeper["routes"] == "" and sleeper["error"].startswith("killed: ran")
    assert json.loads(sleeper["info"])["killed"] == "time"


def test_a_cell_that_was_running_when_the_runner_died_runs_in_a_worker_next_time(tmp_path):
    from mes_bench.bench.cell import cell_key
    from mes_bench.bench.runner import cells_for, load_instances, prepare
    from mes_bench.bench.store import mark_running

    f = write_instance(tmp_path)
    out = tmp_path / "out"
    out.mkdir()
    cfg = config(solvers=["greedy", "milp"], isolate="auto")
    prepared = prepare(load_instances([f]), cfg)
    cell = next(c for c in cells_for(prepared, ["milp", "greedy"], cfg) if c[1] == "greedy")
    mark_running(out, cell_key(prepared[0], "greedy", cell[2], cfg))  # what a native crash leaves behind
    df = run([f], cfg, out, progress=False).results.set_index("solver")
    assert bool(df.loc["greedy", "isolated"]) and not bool(df.loc["milp", "isolated"])
    assert df.loc["greedy", "status"] in ("done", "converged")
    assert read_running(out) is None


def test_worker_processes_exit_with_their_parent(tmp_path):
    script = ("import sys, time\n"
              "from mes_bench.bench.workers import WorkerPool\n"
              "pool = WorkerPool(1)\n"
              "w = pool._spawn()\n"
              "print(w.pid, flush=True)\n"
              "time.sleep(120)\n")
    # the killed parent cannot remove its pool's folder: it goes under tmp_path, not the machine's /tmp
    env = {**os.environ, "TMPDIR": str(tmp_path)}
    parent = subprocess.Popen([sys.executable, "-c", script], stdout=subprocess.PIPE, text=True, env=env)
    try:
        pid = int(parent.stdout.readline())
        parent.kill()
        parent.wait(10)

        def alive() -> bool:
            try:
                state = Path(f"/proc/{pid}/stat").read_text().split(")")[-1].split()[0]
            except OSError:
                return False
            return state not in ("Z", "X")

        deadline = time.monotonic() + 20
        while alive() and time.monotonic() < deadline:
            time.sleep(0.1)
        assert not alive()
    finally:
        parent.kill()


# -- 2. the cache ------------------------------------------------------------------------------------------
def _cached(tmp_path):
    inst = generate_instance(2, 4, 2, 3)
    planner = make_planner("turn-line", inst)
    cache = tmp_path / "cache"
    first = build_action_table(inst, planner, cache_dir=cache)
    (path,) = tables(cache)
    return inst, planner, cache, first, path


def _rebuilt(inst, planner, cache, first, path):
    with pytest.warns(CacheWarning, match=str(path.name)):
        table = build_action_table(inst, planner, cache_dir=cache)
    assert not table.cached and np.array_equal(table.energy_j, first.energy_j)
    with warnings.catch_warnings():
        warnings.simplefilter("error", CacheWarning)
        again = build_action_table(inst, planner, cache_dir=cache)  # the file was replaced: it reads clean
    assert again.cached and np.array_equal(again.energy_j, first.energy_j)


@pytest.mark.parametrize("damage", ["empty", "truncated", "bit-flip", "garbage", "folder"])
def test_a_damaged_cache_file_is_a_warning_and_a_rebuild(tmp_path, damage):
    inst, planner, cache, first, path = _cached(tmp_path)
    data = bytearray(path.read_bytes())
    if damage == "empty":
        path.write_bytes(b"")
    elif damage == "truncated":
        path.write_bytes(data[: len(data) // 2])
    elif damage == "bit-flip":
        data[len(data) // 3] ^= 0x10
        path.write_bytes(bytes(data))
    elif damage == "garbage":
        path.write_bytes(os.urandom(len(data)))
    else:
        path.unlink()
        path.mkdir()
        with pytest.warns(CacheWarning):
            table = build_action_table(inst, planner, cache_dir=cache)
        assert np.array_equal(table.energy_j, first.energy_j)  # a folder in the way: built, not cached
        return
    _rebuilt(inst, planner, cache, first, path)


def _rewrite(path: Path, change) -> None:
    with np.load(path, allow_pickle=False) as z:
        arrays = {k: np.array(z[k]) for k in z.files}
    meta = json.loads(str(arrays.pop("meta")))
    change(arrays, meta)
    np.savez(path.with_suffix(".tmp.npz"), **arrays, meta=np.array(json.dumps(meta)))
    os.replace(path.with_suffix(".tmp.npz"), path)


def test_edited_energies_are_caught_by_the_checksum(tmp_path):
    inst, planner, cache, first, path = _cached(tmp_path)
    _rewrite(path, lambda a, m: a["energy_j"].__imul__(0.5))
    _rebuilt(inst, planner, cache, first, path)


def test_wrong_energies_with_a_matching_checksum_are_caught_by_the_spot_check(tmp_path):
    """A consistent file (segments, actions and checksum agree) with energies halved: re-planning catches it."""
    inst, planner, cache, first, path = _cached(tmp_path)

    def halve(a, m):
        a["energy_j"] *= 0.5
        a["segment_energy_j"] *= 0.5
        m["checksum"] = content_checksum(a)

    _rewrite(path, halve)
    _rebuilt(inst, planner, cache, first, path)


def test_a_file_built_for_another_key_is_not_used(tmp_path):
    inst, planner, cache, first, path = _cached(tmp_path)
    _rewrite(path, lambda a, m: m.update(key="0" * 32))
    _rebuilt(inst, planner, cache, first, path)


# -- 4. resume ---------------------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def finished_run(tmp_path_factory):
    folder = tmp_path_factory.mktemp("finished")
    f = write_instance(folder)
    out = folder / "out"
    cfg = config(solvers=["milp"], cache_dir=folder / "cache")
    df = run([f], cfg, out, progress=False).results
    return f, out, cfg, df


def _stored(out: Path) -> dict:
    return json.loads((out / "cells.jsonl").read_text().splitlines()[0])


@pytest.mark.parametrize("damage", ["key-and-solver-only", "null", "list", "not-utf8", "bad-status",
                                    "wrong-energy", "wrong-seed-type", "options-differ"])
def test_a_stored_cell_that_fails_validation_runs_again(tmp_path, finished_run, damage):
    import shutil

    f, src, cfg, df = finished_run
    out = tmp_path / "out"
    shutil.copytree(src, out)
    row = _stored(out)
    lines = {
        "key-and-solver-only": json.dumps({"_key": row["_key"], "solver": "milp"}),
        "null": "null",
        "list": json.dumps([row]),
        "bad-status": json.dumps({**row, "status": "finished"}),
        "wrong-energy": json.dumps({**row, "energy_j": row["energy_j"] / 2}),
        "wrong-seed-type": json.dumps({**row, "seed": "0"}),
        "options-differ": json.dumps({**row, "options": json.dumps({"presolve": "on"})}),
    }
    if damage == "not-utf8":
        (out / "cells.jsonl").write_bytes(b"\xff\xfe" + json.dumps(row).encode()[2:] + b"\n")
    else:
        (out / "cells.jsonl").write_text(lines[damage] + "\n")
    with pytest.warns(ResumeWarning):
        again = run([f], cfg, out, progress=False).results
    assert len(again) == 1 and not bool(again.loc[0, "resumed"])
    assert again.loc[0, "status"] == "optimal"
    assert again.loc[0, "energy_j"] == pytest.approx(df.loc[0, "energy_j"], rel=1e-12)


def test_a_sound_stored_cell_is_reused_without_a_warning(tmp_path, finished_run):
    import shutil

    f, src, cfg, df = finished_run
    out = tmp_path / "out"
    shutil.copytree(src, out)
    with warnings.catch_warnings():
        warnings.simplefilter("error", ResumeWarning)
        again = run([f], cfg, out, progress=False).results
    assert bool(again.loc[0, "resumed"]) and again.loc[0, "energy_j"] == df.loc[0, "energy_j"]


@pytest.mark.parametrize("name", ["cells.jsonl", "traces.jsonl", "results.csv"])
def test_a_log_that_is_a_folder_is_a_clear_error_before_any_work(tmp_path, capsys, name):
    f = write_instance(tmp_path)
    out = tmp_path / "out"
    (out / name).mkdir(parents=True)
    cache = tmp_path / "cache"
    with pytest.raises(OutputPathError, match="not a regular file"):
        run([f], config(solvers=["milp"], cache_dir=cache), out, progress=False)
    assert main(["run", str(f), "--out", str(out), "--planner", "turn-line", "--solvers", "milp",
                 "--cache-dir", str(cache), "--quiet"]) == 2
    assert name in capsys.readouterr().err
    assert not tables(cache)


# -- 5. output paths and a full disk ---------------------------------------------------------------------
def _bad_outs(tmp_path: Path) -> dict[str, Path]:
    a_file = tmp_path / "a_file"
    a_file.write_text("x")
    outs = {"an existing file": a_file, "/dev/null": Path("/dev/null"), "under a file": a_file / "sub"}
    if not ROOT:  # root writes into read-only folders, so the case only exists for other users
        ro = tmp_path / "ro"
        ro.mkdir(mode=0o555)
        outs["a read-only folder"] = ro / "run"
    return outs


def test_run_refuses_bad_output_folders_before_any_work(tmp_path, capsys):
    f = write_instance(tmp_path)
    cache = tmp_path / "cache"
    for what, out in _bad_outs(tmp_path).items():
        code = main(["run", str(f), "--out", str(out), "--planner", "turn-line", "--solvers", "milp",
                     "--cache-dir", str(cache), "--quiet"])
        err = capsys.readouterr().err
        assert code == 2, what
        assert str(out) in err and "--out" in err and "Traceback" not in err, what
    assert not tables(cache)  # no table was built first


def test_actions_generate_and_schema_refuse_bad_outputs_before_any_work(tmp_path, capsys):
    f = write_instance(tmp_path)
    cache = tmp_path / "cache"
    for what, out in _bad_outs(tmp_path).items():
        if what == "an existing file":
            continue  # a file is a fine target for these: it is replaced
        assert main(["actions", str(f), "--planner", "turn-line", "--cache-dir", str(cache),
                     "--csv", str(out)]) == 2, what
        assert "--csv" in capsys.readouterr().err
        assert main(["generate", "--robots", "2", "--sensors", "4", "--m-max", "2", "--seed", "1",
                     "--out", str(out)]) == 2, what
        assert main(["schema", "--out", str(out)]) == 2, what
        assert str(out) in capsys.readouterr().err
    assert main(["actions", str(f), "--planner", "turn-line", "--cache-dir", str(cache), "--csv", str(tmp_path)]) == 2
    assert not tables(cache)


def _enospc(*a, **k):
    raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))


def test_a_full_disk_at_the_end_keeps_every_cell_and_says_so(tmp_path, monkeypatch, capsys):
    import mes_bench.bench.runner as runner

    f = write_instance(tmp_path)
    out = tmp_path / "out"
    args = ["run", str(f), "--out", str(out), "--planner", "turn-line", "--solvers", "milp,greedy",
            "--no-figures", "--quiet", "--isolate", "never"]
    monkeypatch.setattr(runner, "atomic_write_text", _enospc)
    assert main(args) == 3
    err = capsys.readouterr().err
    assert "no space left on device" in err and "cells.jsonl" in err and "Traceback" not in err
    assert not (out / "results.csv").exists()
    assert len((out / "cells.jsonl").read_text().splitlines()) == 2
    monkeypatch.undo()  # space freed: the same command writes the results and runs no cell again
    assert main(args) == 0
    import pandas as pd

    assert pd.read_csv(out / "results.csv")["resumed"].all()


def test_a_full_disk_while_logging_cells_says_what_was_kept(tmp_path, monkeypatch):
    import mes_bench.bench.store as store

    f = write_instance(tmp_path)
    out = tmp_path / "out"
    calls = {"n": 0}
    real = os.fsync

    def fsync(fd):
        calls["n"] += 1
        if calls["n"] > 1:
            _enospc()
        real(fd)

    monkeypatch.setattr(store.os, "fsync", fsync)
    with pytest.raises(OutputWriteError, match=r"no space left on device; kept: every cell logged before \(1 in"):
        run([f], config(solvers=["milp", "greedy"]), out, progress=False)
    monkeypatch.undo()
    df = run([f], config(solvers=["milp", "greedy"]), out, progress=False).results
    assert df["resumed"].astype(bool).sum() >= 1 and len(df) == 2


# -- 6. smaller ----------------------------------------------------------------------------------------
def test_two_runs_into_one_folder_the_second_refuses(tmp_path, capsys):
    f = write_instance(tmp_path)
    out = tmp_path / "out"
    out.mkdir()
    with open(out / ".lock", "a+") as held:  # another run's lock (a separate open file: flock conflicts)
        fcntl.flock(held.fileno(), fcntl.LOCK_EX | fcntl.LOCK_NB)
        with pytest.raises(FolderBusyError, match="another mes-bench run"):
            run([f], config(solvers=["milp"]), out, progress=False)
        assert main(["run", str(f), "--out", str(out), "--planner", "turn-line", "--solvers", "milp",
                     "--quiet"]) == 2
        assert "--out" in capsys.readouterr().err
        assert not (out / "cells.jsonl").exists()
    assert run([f], config(solvers=["milp"]), out, progress=False).results.loc[0, "status"] == "optimal"


@pytest.mark.parametrize("value", ["0", "abc", "-5G"])
def test_cli_rejects_a_bad_memory_limit(tmp_path, value, capsys):
    f = write_instance(tmp_path)
    with pytest.raises(SystemExit) as exc:
        main(["run", str(f), "--memory-limit", value, "--out", str(tmp_path / "o")])
    assert exc.value.code == 2 and "--memory-limit" in capsys.readouterr().err


def test_the_oracle_memo_estimate_grows_with_the_time_limit_up_to_every_possible_segment():
    from mes_bench.bench.memory import MEMO_ENTRIES_PER_S, memo_bytes

    huge, small = Sizes(334, 1000, 4), Sizes(10, 20, 3)
    worst = memo_bytes(huge)
    short, longer = memo_bytes(huge, 5.0), memo_bytes(huge, 50.0)
    assert short < longer < worst  # hash-mapped tables hold what a solve stores in its time
    assert longer - short == pytest.approx(112 * MEMO_ENTRIES_PER_S * 45, rel=1e-9)
    assert memo_bytes(huge, 1e9) == worst  # never above every possible segment
    assert memo_bytes(small, 1.0) == memo_bytes(small) > 0  # dense tables only: no time term
    # a cell's estimate follows its own limit: the 1,000-sensor oracle solvers fit 4 GiB at 20 s
    bp = get_solver("branch-price")
    assert solver_bytes(bp, huge, has_table=False, time_limit_s=20.0) < 4 * GiB < solver_bytes(bp, huge, has_table=False)
