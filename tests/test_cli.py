"""The command line end to end, in temporary folders."""

from __future__ import annotations

import json
import re
import shutil
import subprocess
import sys

import pandas as pd
import pytest

from mes_bench.cli import main
from tests.helpers import PAPER

PNG = b"\x89PNG\r\n\x1a\n"


def run_cli(*args) -> int:
    return main([str(a) for a in args])


def test_console_script_help():
    exe = shutil.which("mes-bench")
    cmd = [exe] if exe else [sys.executable, "-m", "mes_bench"]
    out = subprocess.run([*cmd, "--help"], capture_output=True, text=True, timeout=60)
    assert out.returncode == 0 and "run" in out.stdout and "validate" in out.stdout


def test_validate_exit_codes(tmp_path, capsys):
    assert run_cli("validate", PAPER) == 0
    bad = tmp_path / "bad.json"
    bad.write_text('{"schema_version": 1}')
    assert run_cli("validate", PAPER / "case1.json", bad) == 2
    err = capsys.readouterr().err
    assert f"{bad}: robots: missing required field" in err
    assert run_cli("validate", tmp_path / "missing.json") == 2


def test_generate_is_seeded_and_valid(tmp_path):
    a, b, c = tmp_path / "a.json", tmp_path / "b.json", tmp_path / "c.json"
    assert run_cli("generate", "--robots", 4, "--sensors", 7, "--m-max", 2, "--seed", 5, "--out", a) == 0
    assert run_cli("generate", "--robots", 4, "--sensors", 7, "--m-max", 2, "--seed", 5, "--out", b) == 0
    assert run_cli("generate", "--robots", 4, "--sensors", 7, "--m-max", 2, "--seed", 6, "--out", c) == 0
    assert a.read_text() == b.read_text() != c.read_text()
    assert run_cli("validate", a) == 0
    d = json.loads(a.read_text())
    assert len(d["robots"]) == 4 and len(d["sensors"]) == 7 and d["m_max"] == 2


@pytest.mark.parametrize("args, needle", [
    (("--robots", 2, "--sensors", 7, "--m-max", 3), "infeasible"),
    (("--robots", 0, "--sensors", 3, "--m-max", 3), "--robots"),
    (("--robots", 2, "--sensors", 3, "--m-max", 4), "exceeds"),
    (("--robots", 2, "--sensors", 3, "--m-max", 2, "--side", -1), "--side"),
])
def test_generate_rejects_bad_arguments(tmp_path, capsys, args, needle):
    out = tmp_path / "x.json"
    assert run_cli("generate", *args, "--seed", 0, "--out", out) == 2
    assert needle in capsys.readouterr().err and not out.exists()


def test_actions_csv(tmp_path, capsys):
    out = tmp_path / "t.csv"
    assert run_cli("actions", PAPER / "case2.json", "--csv", out) == 0
    df = pd.read_csv(out, keep_default_na=False)
    assert list(df.columns) == ["robot", "action", "n_sensors", "energy_j"] and len(df) == 3 * 41
    assert run_cli("actions", PAPER / "case2.json") == 0
    assert "from the cache" in capsys.readouterr().out


@pytest.mark.slow
def test_run_end_to_end(tmp_path):
    out = tmp_path / "run"
    code = run_cli("run", PAPER, "--out", out, "--quiet")
    assert code == 0
    df = pd.read_csv(out / "results.csv")
    required = ["instance", "solver", "kind", "seed", "status", "energy_j", "acceptable", "gap",
                "iterations", "build_s", "solve_s", "wall_s", "routes", "git_commit", "python",
                "machine", "versions"]
    assert set(required) <= set(df.columns)
    assert set(df["instance"]) == {"case1", "case2"}
    for inst, g in df.groupby("instance"):
        exact = g[(g["kind"] == "exact") & (g["status"] == "optimal")]
        assert len(exact) >= 2
        assert exact["energy_j"].max() - exact["energy_j"].min() < 1e-6
        assert (exact["gap"] == 0).all()
        plans = g[g["routes"].notna()]
        for _, row in plans.iterrows():
            routes = json.loads(row["routes"])
            assert set(routes) == {"A1", "A2", "A3"}
            visited = sorted(s for r in routes.values() for s in r)
            assert (visited == ["T1", "T2", "T3", "T4"]) == bool(row["acceptable"])
        plans = g[g["routes"].notna()]
        acc = plans["acceptable"].astype(bool)
        assert (plans.loc[acc, "gap"] >= 0).all()
        assert plans.loc[~acc, "gap"].isna().all()  # no gap for a plan that misses sensors
    report = (out / "report.md").read_text()
    assert "## case1" in report and "## case2" in report
    # speed-ups are against the strongest exact method: the exact solver that proved the optimum fastest
    refs = set(re.findall(r"speed-up vs `([^`]+)`", report))
    assert refs and refs <= set(df.loc[df["kind"] == "exact", "solver"])
    for name in ("case1", "case2"):
        png = out / "figures" / f"{name}.png"
        assert png.read_bytes()[:8] == PNG and png.stat().st_size > 5000
        assert f"figures/{name}.png" in report
    lines = (out / "cells.jsonl").read_text().splitlines()
    assert len(lines) == len(df)


def test_run_adds_the_reference_and_reruns_cleanly(tmp_path):
    out = tmp_path / "run"
    assert run_cli("run", PAPER / "case1.json", "--solvers", "greedy", "--out", out, "--quiet",
                   "--no-figures") == 0
    df = pd.read_csv(out / "results.csv")
    assert list(df["solver"]) == ["milp", "greedy"]
    assert df.loc[df["solver"] == "greedy", "gap"].iloc[0] >= 0
    assert "added to the selection as the exact reference" in (out / "report.md").read_text()
    # a second run into the same folder replaces the first, never mixes with it
    assert run_cli("run", PAPER / "case2.json", "--solvers", "milp", "--out", out, "--quiet",
                   "--no-figures") == 0
    assert set(pd.read_csv(out / "results.csv")["instance"]) == {"case2"}


def test_run_seeds_repeat_only_randomised_solvers(tmp_path):
    out = tmp_path / "run"
    assert run_cli("run", PAPER / "case1.json", "--solvers", "milp,greedy", "--seeds", 3, "--out", out,
                   "--quiet", "--no-figures") == 0
    df = pd.read_csv(out / "results.csv")
    assert len(df) == 2  # both deterministic: one seed each


def test_cbba_with_restarts_runs_every_seed(tmp_path):
    out = tmp_path / "run"
    assert run_cli("run", PAPER / "case1.json", "--solvers", "cbba", "--restarts", 3, "--seeds", 3,
                   "--out", out, "--quiet", "--no-figures") == 0
    df = pd.read_csv(out / "results.csv")
    cbba = df[df["solver"] == "cbba"]
    assert sorted(cbba["seed"]) == [0, 1, 2]  # three restarts draw on the seed: one row per seed
    assert all(json.loads(o)["restarts"] == 3 for o in cbba["options"])


def test_a_solver_that_declines_gives_a_skipped_row(tmp_path):
    inst = tmp_path / "wide.json"
    assert run_cli("generate", "--robots", 63, "--sensors", 63, "--m-max", 1, "--seed", 3, "--out", inst) == 0
    out = tmp_path / "run"
    assert run_cli("run", inst, "--solvers", "milp,coalition-br", "--planner", "turn-line", "--out", out,
                   "--quiet", "--no-figures") == 0
    df = pd.read_csv(out / "results.csv").set_index("solver")
    assert df.loc["milp", "status"] == "optimal"
    assert df.loc["coalition-br", "status"] == "skipped"
    assert "at most 62 sensors" in json.loads(df.loc["coalition-br", "info"])["reason"]
    assert not isinstance(df.loc["coalition-br", "error"], str) or not df.loc["coalition-br", "error"]


def test_run_bad_input_writes_nothing(tmp_path, capsys):
    folder = tmp_path / "in"
    folder.mkdir()
    shutil.copy(PAPER / "case1.json", folder / "good.json")
    (folder / "broken.json").write_text('{"schema_version": 1, "robots": [}')
    out = tmp_path / "out"
    assert run_cli("run", folder, "--out", out, "--quiet") == 2
    err = capsys.readouterr().err
    assert "broken.json" in err and "malformed JSON" in err
    assert not (out / "results.csv").exists() and not (out / "report.md").exists()


def test_run_unknown_solver_and_duplicate_names(tmp_path, capsys):
    assert run_cli("run", PAPER, "--solvers", "milp,nope", "--out", tmp_path / "o", "--quiet") == 2
    assert "unknown solver(s) nope" in capsys.readouterr().err
    folder = tmp_path / "dup"
    (folder / "a").mkdir(parents=True)
    (folder / "b").mkdir()
    shutil.copy(PAPER / "case1.json", folder / "a" / "x.json")
    shutil.copy(PAPER / "case1.json", folder / "b" / "x.json")
    assert run_cli("run", folder, "--out", tmp_path / "o2", "--quiet") == 2
    assert "names must be unique" in capsys.readouterr().err


def test_solvers_and_schema_commands(tmp_path, capsys):
    assert run_cli("solvers") == 0
    listing = capsys.readouterr().out
    assert "milp" in listing and "exact" in listing and "lp-bound" in listing
    out = tmp_path / "s.json"
    assert run_cli("schema", "--out", out) == 0
    assert json.loads(out.read_text())["title"] == "Instance"


def test_run_missing_path_and_oversized_table(tmp_path, capsys, monkeypatch):
    assert run_cli("run", tmp_path / "nowhere", "--out", tmp_path / "o", "--quiet") == 2
    assert "no such file or folder" in capsys.readouterr().err
    import mes_bench.actions as actions

    monkeypatch.setattr(actions, "MAX_TABLE_ENTRIES", 10)
    # a table over the limit: the solvers that need it are skipped with the reason, the others run
    out = tmp_path / "o3"
    assert run_cli("run", PAPER / "case1.json", "--solvers", "milp,branch-price", "--out", out, "--quiet",
                   "--no-figures") == 0
    df = pd.read_csv(out / "results.csv").set_index("solver")
    assert df.loc["milp", "status"] == "skipped" and "split the team" in json.loads(df.loc["milp", "info"])["reason"]
    assert df.loc["branch-price", "status"] == "optimal" and bool(df.loc["branch-price", "acceptable"])


def test_analyze_command(capsys):
    assert run_cli("analyze", PAPER / "case1.json", "--utility", "marginal") == 0
    out = capsys.readouterr().out
    assert "exact potential game (with the game's potential): yes" in out
    assert run_cli("analyze", PAPER / "case1.json", "--utility", "paper") == 0
    out = capsys.readouterr().out
    assert "exact potential game (with the game's potential): no; counterexample:" in out
    assert "generalized ordinal potential exists: no" in out


def test_run_groups_component_reaches_the_split_and_a_bad_reading_is_exit_2(tmp_path, capsys):
    """``--groups component``: the run's groups are the communication graph's connected components."""
    from mes_bench.fileio import atomic_write_text
    from mes_bench.generate import generate_instance
    from mes_bench.partition import communication_graph, connected_groups

    inst = generate_instance(8, 16, 3, seed=4, comm_range=8.0, name="split8")
    path = tmp_path / "split8.json"
    atomic_write_text(path, inst.to_json())
    out = tmp_path / "out"
    assert main(["run", str(path), "--solvers", "greedy", "--planner", "turn-line", "--groups", "component",
                 "--no-figures", "--quiet", "--out", str(out)]) == 0
    groups = pd.read_csv(out / "groups.csv")
    comps = connected_groups(communication_graph(inst))
    assert groups["group"].nunique() == sum(1 for c in comps) and len(comps) == 3  # cliques: 5
    with pytest.raises(SystemExit) as exc:
        main(["run", str(path), "--groups", "cliques", "--out", str(tmp_path / "bad")])
    assert exc.value.code == 2 and "invalid choice: 'cliques'" in capsys.readouterr().err
    assert not (tmp_path / "bad").exists()
