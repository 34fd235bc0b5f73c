"""mes-bench verify: plans made elsewhere, checked; energies recomputed; every violation at once."""

from __future__ import annotations

import json
from pathlib import Path

import pandas as pd
import pytest

from mes_bench.bench.config import RunConfig
from mes_bench.bench.runner import run
from mes_bench.cli import main
from mes_bench.errors import InputError
from mes_bench.generate import generate_instance
from mes_bench.instance import load_instance
from mes_bench.paths import make_planner
from mes_bench.verify import read_plan, verify_plan

PAPER = Path(__file__).resolve().parents[1] / "instances" / "paper"


def write(path: Path, data) -> Path:
    path.write_text(data if isinstance(data, str) else json.dumps(data), encoding="utf-8")
    return path


@pytest.fixture(scope="module")
def finished_run(tmp_path_factory):
    """A run of a few solvers on two small instances, with its plan files."""
    folder = tmp_path_factory.mktemp("run")
    inst = generate_instance(3, 7, 3, seed=11, name="seven")
    write(folder / "seven.json", inst.to_json())
    out = folder / "out"
    run([folder / "seven.json", PAPER / "case1.json"],
        RunConfig(solvers=["milp", "greedy", "coalition-br", "fictitious-play"], planner="turn-line", figures=False,
                  time_limit_s=30.0), out, progress=False)
    return folder, out


def test_verify_agrees_with_run_on_every_plan_of_a_run(finished_run, capsys):
    folder, out = finished_run
    df = pd.read_csv(out / "results.csv")
    files = {"seven": folder / "seven.json", "case1": PAPER / "case1.json"}
    plans = sorted((out / "plans").glob("*/*.json"))
    assert len(plans) == int((df["routes"].fillna("") != "").sum()) >= 6
    for plan in plans:
        data = json.loads(plan.read_text())
        row = df[(df["instance"] == data["instance"]) & (df["solver"] == data["solver"]) & (df["seed"] == data["seed"])]
        assert len(row) == 1
        inst = load_instance(files[data["instance"]])
        verdict = verify_plan(inst, read_plan(plan), make_planner("turn-line", inst))
        assert verdict.feasible == bool(row["acceptable"].iloc[0])
        if verdict.feasible:
            assert verdict.energy_j == pytest.approx(float(row["energy_j"].iloc[0]), rel=1e-9)
        code = main(["verify", str(files[data["instance"]]), str(plan), "--planner", "turn-line"])
        assert code == (0 if verdict.feasible else 1)
    assert "team energy" in capsys.readouterr().out


def test_every_kind_of_broken_plan_is_named_at_once(tmp_path, capsys):
    inst_path = PAPER / "case1.json"
    inst = load_instance(inst_path)
    r = inst.robot_ids
    bad = {r[0]: ["T1", "T1"], r[1]: ["T2", "T9", "T3"], "nobody": []}
    plan = write(tmp_path / "bad.json", {"routes": bad, "note": "ignored"})
    assert main(["verify", str(inst_path), str(plan), "--planner", "turn-line"]) == 1
    out = capsys.readouterr().out
    for needle in ("unknown robot 'nobody'", "unknown sensor 'T9'", "more than m_max 2", "'T1' is visited 2 times",
                   "'T4' is not visited"):
        assert needle in out, needle
    assert "team energy" not in out


@pytest.mark.parametrize("content, field", [
    ("[1, 2]", "(file)"),
    ({"plan": {}}, "routes"),
    ({"routes": ["A1"]}, "routes"),
    ({"routes": {"A1": "T1"}}, "routes.A1"),
    ({"routes": {"A1": ["T1", 3]}}, "routes.A1[1]"),
    ('{"routes": {"A1": []}, "routes": {}}', "routes"),
    ("{not json", "(file)"),
])
def test_malformed_plan_files_are_refused_with_file_field_and_reason(tmp_path, capsys, content, field):
    plan = write(tmp_path / "p.json", content)
    with pytest.raises(InputError) as err:
        read_plan(plan)
    assert any(i.field == field for i in err.value.issues), [i.field for i in err.value.issues]
    assert main(["verify", str(PAPER / "case1.json"), str(plan)]) == 2
    text = capsys.readouterr().err
    assert str(plan) in text and "Traceback" not in text


def test_a_feasible_plan_gets_the_gap_to_the_reference_beside_the_instance(tmp_path, capsys):
    inst = load_instance(PAPER / "case1.json")
    write(tmp_path / "case1.json", (PAPER / "case1.json").read_text())
    plan = {rid: [] for rid in inst.robot_ids}
    plan[inst.robot_ids[1]], plan[inst.robot_ids[2]] = ["T1", "T2"], ["T3", "T4"]
    verdict = verify_plan(inst, plan, make_planner("turn-line", inst))
    assert verdict.feasible and verdict.energy_j > 0
    write(tmp_path / "references.csv", "instance,best_known_j,lower_bound_j,status\n"
                                       f"case1,{verdict.energy_j * 0.98},{verdict.energy_j * 0.98},proven\n")
    write(tmp_path / "plan.json", {"routes": plan})
    assert main(["verify", str(tmp_path / "case1.json"), str(tmp_path / "plan.json"), "--planner", "turn-line"]) == 0
    out = capsys.readouterr().out
    assert "gap 2.0000% to the reference" in out and "proven optimal" in out
