"""Reliability, third round (issue 25): special files, planted links, names, and numbers the cache can fake.

* ``import --out`` gets the output check every other command has: a FIFO, a device, a folder or
  a path under a file is refused before anything is read (exit 2, the file named, no traceback),
  and the special file is still what it was.
* Every file and folder a run writes in its folder (``.lock``, ``.running``, the cell logs, the
  report files, ``figures/``, ``plans/``) is refused when it is a symbolic link, and the files the
  run keeps open are opened without following links (``fileio.open_regular``): a link planted in a
  folder someone else prepared never lets a run touch the link's target.
"""

from __future__ import annotations

import os
import stat

import pytest

from mes_bench.cli import main
from mes_bench.fileio import RUN_FILES, RUN_FOLDERS, open_regular
from mes_bench.generate import generate_instance
from tests.importers.conftest import CORDEAU

TINY = CORDEAU / "tiny_mdvrp.txt"


def _instance(folder):
    inst = generate_instance(2, 4, 2, 3)
    path = folder / "inst.json"
    path.write_text(inst.to_json())
    return path


# -- import --out -----------------------------------------------------------------------------------
def _special_outs(tmp_path):
    fifo = tmp_path / "fifo"
    os.mkfifo(fifo)
    a_file = tmp_path / "a_file"
    a_file.write_text("x")
    folder = tmp_path / "folder"
    folder.mkdir()
    return {"a FIFO": fifo, "/dev/null": "/dev/null", "under a file": a_file / "x.json", "a folder": folder}


def test_import_refuses_special_and_impossible_outputs_before_reading(tmp_path, capsys):
    assert TINY.is_file()
    for what, out in _special_outs(tmp_path).items():
        code = main(["import", "cordeau", str(TINY), "--m-max", "2", "--out", str(out)])
        err = capsys.readouterr().err
        assert code == 2, what
        assert str(out) in err and "--out" in err and "Traceback" not in err, what
    assert stat.S_ISFIFO(os.lstat(tmp_path / "fifo").st_mode)      # still a FIFO, not a JSON file
    assert stat.S_ISCHR(os.stat("/dev/null").st_mode)
    assert (tmp_path / "a_file").read_text() == "x" and not any((tmp_path / "folder").iterdir())


def test_import_into_a_regular_file_still_works(tmp_path):
    out = tmp_path / "t.json"
    out.write_text("old")
    assert main(["import", "cordeau", str(TINY), "--m-max", "2", "--out", str(out)]) == 0
    assert out.read_text().startswith("{")


# -- links planted in a run folder ------------------------------------------------------------------
@pytest.mark.parametrize("name", RUN_FILES + RUN_FOLDERS)
def test_a_link_planted_in_a_run_folder_is_refused_and_its_target_untouched(tmp_path, capsys, name):
    f = _instance(tmp_path)
    out = tmp_path / "run"
    out.mkdir()
    victim = tmp_path / ("victim_dir" if name in RUN_FOLDERS else "victim.txt")
    if name in RUN_FOLDERS:
        victim.mkdir()
        (victim / "keep.png").write_bytes(b"precious")
        (victim / "x").mkdir()
        (victim / "x" / "keep.json").write_text("{}")
    else:
        victim.write_text("precious\n")
    (out / name).symlink_to(victim)
    code = main(["run", str(f), "--out", str(out), "--planner", "turn-line", "--solvers", "greedy",
                 "--cache-dir", str(tmp_path / "cache"), "--quiet"])
    err = capsys.readouterr().err
    assert code == 2 and "symbolic link" in err and name in err and "Traceback" not in err
    if name in RUN_FOLDERS:
        assert (victim / "keep.png").read_bytes() == b"precious" and (victim / "x" / "keep.json").exists()
    else:
        assert victim.read_text() == "precious\n"
    assert (out / name).is_symlink()                                  # the link itself left as it was
    assert name == "results.csv" or not (out / "results.csv").exists()  # nothing run, nothing written


@pytest.mark.parametrize("name", [".lock", ".running"])
def test_a_folder_where_the_lock_or_the_running_mark_goes_is_a_clear_error(tmp_path, capsys, name):
    f = _instance(tmp_path)
    out = tmp_path / "run"
    (out / name).mkdir(parents=True)
    code = main(["run", str(f), "--out", str(out), "--planner", "turn-line", "--solvers", "greedy",
                 "--cache-dir", str(tmp_path / "cache"), "--quiet"])
    err = capsys.readouterr().err
    assert code == 2 and name in err and "Traceback" not in err


def test_open_regular_refuses_links_and_special_files_without_blocking(tmp_path):
    target = tmp_path / "target"
    target.write_text("keep")
    link = tmp_path / "link"
    link.symlink_to(target)
    fifo = tmp_path / "fifo"
    os.mkfifo(fifo)
    for mode in ("r", "rb", "rb+", "w", "a", "a+"):
        with pytest.raises(OSError):
            open_regular(link, mode)
        with pytest.raises(OSError):
            open_regular(fifo, mode)      # no reader or writer on the other end: would block with open()
    assert target.read_text() == "keep"
    plain = tmp_path / "plain"
    with open_regular(plain, "w") as fh:
        fh.write("one\n")
    with open_regular(plain, "a") as fh:
        fh.write("two\n")
    with open_regular(plain, "r") as fh:
        assert fh.read() == "one\ntwo\n"
    with open_regular(plain, "w") as fh:  # "w" truncates, as open() does
        fh.write("three")
    assert plain.read_text() == "three"


# -- names that matplotlib would read as mathtext ------------------------------------------------------
def test_names_with_dollar_signs_are_drawn_as_written_and_the_run_completes(tmp_path, capsys):
    import csv
    import json

    inst = json.loads(generate_instance(2, 4, 2, 3).to_json())
    inst["name"] = r"odd $\frac{$ name"
    inst["robots"][0]["id"] = r"$\frac{$"
    inst["sensors"][1]["id"] = r"$x^{$"
    path = tmp_path / "odd.json"
    path.write_text(json.dumps(inst))
    out = tmp_path / "run"
    code = main(["run", str(path), "--out", str(out), "--planner", "turn-line", "--solvers", "greedy,milp",
                 "--cache-dir", str(tmp_path / "cache"), "--quiet"])
    err = capsys.readouterr().err
    assert code == 0 and "Traceback" not in err
    assert (out / "results.csv").is_file() and list((out / "figures").glob("*.png"))
    # a solver name read back from a run's table goes through the summary's figures too
    with open(out / "results.csv", encoding="utf-8") as fh:
        rows = list(csv.DictReader(fh))
    for r in rows:
        if r["solver"] == "greedy":
            r["solver"] = r"$\frac{$"
    with open(out / "results.csv", "w", newline="", encoding="utf-8") as f:
        w = csv.DictWriter(f, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)
    code = main(["summary", str(out), "--out", str(tmp_path / "s.md")])
    err = capsys.readouterr().err
    assert code == 0 and "Traceback" not in err


# -- a forged cache never becomes a proven number --------------------------------------------------------
def test_a_forged_table_that_passes_the_spot_check_cannot_prove_an_optimum(tmp_path, monkeypatch, capsys):
    """Every action's energy halved and the checksum recomputed; the spot-check told to miss it (as a
    fixed sample of 257 actions did). The run re-plans each plan's segments: the rows are errors with
    both figures, and no halved number is reported as an optimum."""
    import csv
    import json

    import numpy as np

    import mes_bench.actions as actions
    from mes_bench.actions import content_checksum

    f = _instance(tmp_path)
    cache = tmp_path / "cache"
    argv = ["run", str(f), "--planner", "turn-line", "--solvers", "milp,greedy", "--cache-dir", str(cache), "--quiet"]
    assert main(argv + ["--out", str(tmp_path / "honest")]) == 0
    with open(tmp_path / "honest" / "results.csv", encoding="utf-8") as fh:
        honest = {r["solver"]: float(r["energy_j"]) for r in csv.DictReader(fh)}
    (path,) = sorted((cache / "tables").glob("*.npz"))
    with np.load(path, allow_pickle=False) as z:
        arrays = {k: np.array(z[k]) for k in z.files}
    meta = json.loads(str(arrays.pop("meta")))
    arrays["energy_j"] *= 0.5
    arrays["segment_energy_j"] *= 0.5
    meta["checksum"] = content_checksum(arrays)
    np.savez(path.with_suffix(".tmp.npz"), **arrays, meta=np.array(json.dumps(meta)))
    os.replace(path.with_suffix(".tmp.npz"), path)
    monkeypatch.setattr(actions, "_spot_check", lambda *a, **k: None)
    out = tmp_path / "forged"
    from mes_bench.bench.runner import EnergyCheckWarning

    with pytest.warns(EnergyCheckWarning, match="2 plan"):
        code = main(argv + ["--out", str(out)])
    capsys.readouterr()
    assert code == 1  # the run finishes, and says cells failed
    with open(out / "results.csv", encoding="utf-8") as fh:
        rows = {r["solver"]: r for r in csv.DictReader(fh)}
    for name in ("milp", "greedy"):
        assert rows[name]["status"] == "error" and "energy check failed" in rows[name]["error"]
        assert float(rows[name]["energy_j"]) == pytest.approx(honest[name], rel=1e-9)  # the fresh figure
    report = (out / "report.md").read_text()
    assert f"{0.5 * honest['milp']:.2f} J" not in report


# -- names in markdown ---------------------------------------------------------------------------------
def test_hostile_names_cannot_break_tables_open_html_or_embed_images(tmp_path, capsys):
    import json
    import re

    hostile = "a|b <img src=x onerror=alert(1)> ![p](http://e.vil/x.png) `tick`"
    inst = json.loads(generate_instance(2, 4, 2, 3).to_json())
    inst["name"] = hostile
    inst["robots"][0]["id"] = "R|1<b>"
    path = tmp_path / "hostile.json"
    path.write_text(json.dumps(inst))
    out = tmp_path / "run"
    assert main(["run", str(path), "--out", str(out), "--planner", "turn-line", "--solvers", "greedy,milp",
                 "--cache-dir", str(tmp_path / "cache"), "--quiet"]) == 0
    assert main(["summary", str(out), "--out", str(tmp_path / "s.md")]) == 0
    assert main(["compare", str(out), str(out), "--out", str(tmp_path / "c.md")]) == 0
    capsys.readouterr()
    for page in (out / "report.md", tmp_path / "s.md", tmp_path / "c.md"):
        text = page.read_text()
        prose = re.sub(r"(`+)(.+?)\1", "", text)                        # code spans are inert: drop them
        assert not re.search(r"(?<!\\)<(img|b)\b", prose), page           # no raw HTML
        assert not re.search(r"(?<!\\)\]\(http://e\.vil", prose), page   # no link or image to it
        width = None                                                      # every table row keeps its cells
        for line in text.splitlines():
            if line.startswith("|---"):
                width = line.count("|") - 1
            elif line.startswith("|") and width is not None:
                cells = re.split(r"(?<!\\)\|", line.strip())[1:-1]
                assert len(cells) == width, (page, line)
            elif not line.startswith("|"):
                width = None


# -- resumed rows keep where they ran; another code version never reuses them ----------------------------
def test_resumed_rows_keep_their_own_provenance_and_another_code_version_reruns_them(tmp_path, monkeypatch):
    import pandas as pd

    import mes_bench.bench.runner as runner
    from mes_bench.bench import cell

    f = _instance(tmp_path)
    out = tmp_path / "run"
    argv = ["run", str(f), "--out", str(out), "--planner", "turn-line", "--solvers", "milp,greedy",
            "--cache-dir", str(tmp_path / "cache"), "--no-figures", "--quiet"]
    assert main(argv) == 0
    first = pd.read_csv(out / "results.csv")
    # the same code on another machine: rows reused, each keeps the machine it ran on
    real = runner.provenance()
    monkeypatch.setattr(runner, "provenance", lambda: {**real, "machine": "another machine"})
    import mes_bench.results as results

    monkeypatch.setattr(results, "provenance", lambda: {**real, "machine": "another machine"})
    assert main(argv) == 0
    again = pd.read_csv(out / "results.csv")
    assert again["resumed"].all() and (again["machine"] == first["machine"]).all()
    # another commit: nothing reused, every row says the commit it ran with
    cell.code_version.cache_clear()
    monkeypatch.setattr(cell, "code_version", lambda: "0.0.0+another-commit")
    assert main(argv) == 0
    third = pd.read_csv(out / "results.csv")
    assert not third["resumed"].any() and (third["machine"] == "another machine").all()


# -- outputs that would overwrite a run's own files, failed writes, usage errors ---------------------------
def test_summary_and_compare_never_overwrite_a_runs_own_files_and_a_failed_write_is_not_exit_0(
        tmp_path, monkeypatch, capsys):
    import errno

    f = _instance(tmp_path)
    out = tmp_path / "run"
    assert main(["run", str(f), "--out", str(out), "--planner", "turn-line", "--solvers", "greedy",
                 "--cache-dir", str(tmp_path / "cache"), "--no-figures", "--quiet"]) == 0
    table = (out / "results.csv").read_bytes()
    for name in ("results.csv", "cells.jsonl", "run.json", "report.md"):
        assert main(["summary", str(out), "--out", str(out / name), "--no-figures"]) == 2
        assert main(["compare", str(out), str(out), "--out", str(out / name)]) == 2
        err = capsys.readouterr().err
        assert "the run's own files are never overwritten" in err and "Traceback" not in err
    assert (out / "results.csv").read_bytes() == table

    import mes_bench.fileio as fileio

    def full(*a, **k):
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))

    monkeypatch.setattr(fileio, "atomic_write_text", full)
    assert main(["compare", str(out), str(out), "--out", str(tmp_path / "c.md")]) == 3
    assert main(["summary", str(out), "--out", str(tmp_path / "s.md"), "--no-figures"]) == 3
    err = capsys.readouterr().err
    assert "no space left on device" in err and "Traceback" not in err


@pytest.mark.parametrize("argv, needle", [
    (["run", "{f}", "--penalty", "inf"], "--penalty"),
    (["run", "{f}", "--penalty", "0"], "--penalty"),
    (["run", "{f}", "--solvers", ""], "--solvers"),
    (["run", "{f}", "--solvers", " , "], "--solvers"),
    (["plan", "{f}", "--robot", "A1", "--route", "T1", "--out", "{file}/x.png"], "--out"),
])
def test_usage_errors_exit_2_before_any_work(tmp_path, capsys, argv, needle):
    f = _instance(tmp_path)
    a_file = tmp_path / "a_file"
    a_file.write_text("x")
    argv = [a.format(f=f, file=a_file) for a in argv]
    with pytest.raises(SystemExit) as exc:  # argparse's usage errors
        code = main(argv + ["--out", str(tmp_path / "o")] if argv[0] == "run" else argv)
        raise SystemExit(code)
    assert exc.value.code == 2
    err = capsys.readouterr().err
    assert needle in err and "Traceback" not in err


@pytest.mark.parametrize("token", ["3_7", "\\u0663", "1e5x", "inf"])
def test_cordeau_numbers_are_ascii_numbers_only(tmp_path, capsys, token):
    lines = TINY.read_text().splitlines()
    row = lines[3].split()
    row[1] = token.encode().decode("unicode_escape")
    lines[3] = " ".join(row)
    path = tmp_path / "odd.txt"
    path.write_text("\n".join(lines) + "\n", encoding="utf-8")
    assert main(["import", "cordeau", str(path), "--m-max", "2", "--out", str(tmp_path / "o.json")]) == 2
    err = capsys.readouterr().err
    assert "line 4" in err and "Traceback" not in err


@pytest.mark.slow
def test_an_unreachable_scheduler_is_refused_before_any_table_is_built(tmp_path, capsys):
    pytest.importorskip("dask.distributed")
    import socket

    with socket.socket() as s:  # a port nobody listens on
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    f = _instance(tmp_path)
    cache = tmp_path / "cache"
    code = main(["run", str(f), "--out", str(tmp_path / "run"), "--planner", "turn-line", "--solvers", "milp",
                 "--cache-dir", str(cache), "--scheduler", f"tcp://127.0.0.1:{port}", "--quiet"])
    err = capsys.readouterr().err
    assert code == 2 and "--scheduler" in err and "cannot reach" in err and "Traceback" not in err
    assert not (cache / "tables").exists() or not list((cache / "tables").glob("*.npz"))


def test_text_cells_a_spreadsheet_would_run_are_escaped_and_read_back_as_written(tmp_path, capsys):
    import csv
    import json

    from mes_bench.report.load import load_results

    inst = json.loads(generate_instance(2, 4, 2, 3).to_json())
    inst["name"] = '=HYPERLINK("http://e.vil","x")'
    path = tmp_path / "formula.json"
    path.write_text(json.dumps(inst))
    out = tmp_path / "run"
    assert main(["run", str(path), "--out", str(out), "--planner", "turn-line", "--solvers", "greedy",
                 "--cache-dir", str(tmp_path / "cache"), "--no-figures", "--quiet"]) == 0
    with open(out / "results.csv", encoding="utf-8") as fh:
        raw = list(csv.DictReader(fh))
    assert all(r["instance"] == "'" + inst["name"] for r in raw)                 # no cell starts with '='
    assert not any(v.startswith(("=", "+", "@")) for r in raw for v in r.values())
    assert set(load_results(out)["instance"]) == {inst["name"]}                   # read back as written
    assert main(["summary", str(out), "--out", str(tmp_path / "s.md"), "--no-figures"]) == 0


def test_points_exactly_the_loaders_distance_apart_pass_the_importers_as_they_pass_the_loader(tmp_path):
    from mes_bench.instance import SAME_POINT_M, load_instance

    lines = TINY.read_text().splitlines()
    a, b = lines[3].split(), lines[4].split()
    a[1], a[2] = "0", "5"
    b[1], b[2] = repr(SAME_POINT_M), "5"   # |a - b| = 1e-6 exactly: not closer than the loader's limit
    lines[3], lines[4] = " ".join(a), " ".join(b)
    path = tmp_path / "near.txt"
    path.write_text("\n".join(lines) + "\n")
    out = tmp_path / "near.json"
    assert main(["import", "cordeau", str(path), "--m-max", "2", "--out", str(out)]) == 0
    assert load_instance(out).n_sensors == 6


def test_seeds_that_would_run_past_the_largest_seed_are_refused(tmp_path, capsys):
    f = _instance(tmp_path)
    top = 2**63 - 1
    code = main(["run", str(f), "--out", str(tmp_path / "run"), "--planner", "turn-line", "--solvers", "greedy",
                 "--seed", str(top - 1), "--seeds", "3", "--cache-dir", str(tmp_path / "cache"), "--quiet"])
    err = capsys.readouterr().err
    assert code == 2 and "past the largest seed" in err and "Traceback" not in err
    assert not (tmp_path / "run" / "results.csv").exists()
    assert main(["run", str(f), "--out", str(tmp_path / "ok"), "--planner", "turn-line", "--solvers", "greedy",
                 "--seed", str(top - 2), "--seeds", "3", "--cache-dir", str(tmp_path / "cache"), "--quiet",
                 "--no-figures"]) == 0


def test_compare_tells_a_changed_instance_from_a_changed_optimum(tmp_path, capsys):
    import json

    import pandas as pd

    from mes_bench.instance import load_instance

    f = _instance(tmp_path)
    argv = ["--planner", "turn-line", "--solvers", "milp", "--cache-dir", str(tmp_path / "cache"), "--no-figures",
            "--quiet"]
    assert main(["run", str(f), "--out", str(tmp_path / "a"), *argv]) == 0
    table = pd.read_csv(tmp_path / "a" / "results.csv")
    assert set(table["instance_hash"]) == {load_instance(f).content_hash()}
    data = json.loads(f.read_text())
    data["sensors"][0]["x"] += 3.0          # same name, other content: another optimum
    f.write_text(json.dumps(data))
    assert main(["run", str(f), "--out", str(tmp_path / "b"), *argv]) == 0
    capsys.readouterr()
    assert main(["compare", str(tmp_path / "a"), str(tmp_path / "b"), "--out", str(tmp_path / "c.md")]) == 0
    text = (tmp_path / "c.md").read_text()
    assert "its content hash changed" in text and "None: every optimum proved in both runs agrees." in text


def test_a_cache_folder_that_is_a_link_is_used_but_said(tmp_path):
    import warnings

    from mes_bench.actions import CacheWarning, build_action_table
    from mes_bench.paths import make_planner

    real = tmp_path / "real_cache"
    real.mkdir()
    link = tmp_path / "cache"
    link.symlink_to(real)
    inst = generate_instance(2, 4, 2, 3)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        build_action_table(inst, make_planner("turn-line", inst), cache_dir=link)
    said = [w for w in caught if issubclass(w.category, CacheWarning) and "symbolic link" in str(w.message)]
    assert len(said) == 1 and str(real) in str(said[0].message)
    assert list((real / "tables").glob("*.npz"))
