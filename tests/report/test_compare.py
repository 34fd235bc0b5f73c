"""``mes-bench compare``: a changed proven optimum exits 1, changes beyond the bands are listed,
noise is not, and bad input exits 2 naming file, field and reason."""

from __future__ import annotations

import json
import math

import pandas as pd
import pytest

from mes_bench.results import RESULT_COLUMNS
from mes_bench.cli import main
from mes_bench.report.compare import TIME_BAND, compare
from mes_bench.report.load import load_results
from tests.report.test_run import row

NAN = math.nan


def base() -> pd.DataFrame:
    rows = [row("a", "milp", "exact", "optimal", 100.0, gap=0.0, wall=1.0),
            row("b", "milp", "exact", "optimal", 200.0, gap=0.0, wall=2.0)]
    for s in range(3):
        rows.append(row("a", "fictitious-play", "learner", "converged", 101.0, seed=s, gap=1 / 101, wall=0.2 + s / 100))
    rows.append(row("a", "greedy", "heuristic", "done", 104.0, gap=4 / 104, wall=0.01))
    return pd.DataFrame(rows, columns=RESULT_COLUMNS)


def write(tmp_path, name, df) -> str:
    d = tmp_path / name
    d.mkdir()
    df.to_csv(d / "results.csv", index=False)
    return str(d)


def set_cell(df, instance, solver, **values) -> pd.DataFrame:
    df = df.copy()
    sel = (df["instance"] == instance) & (df["solver"] == solver)
    assert sel.any()
    for k, v in values.items():
        df.loc[sel, k] = v
    return df


def test_identical_runs_compare_clean(tmp_path, capsys):
    a = write(tmp_path, "a", base())
    b = write(tmp_path, "b", base())
    out = tmp_path / "cmp.md"
    assert main(["compare", a, b, "--out", str(out)]) == 0
    text = out.read_text(encoding="utf-8")
    assert "6 cells matched" in text and "0 regression(s), 0 improvement(s), 4 unchanged" in text
    assert "None: every optimum proved in both runs agrees." in text


def test_a_changed_optimum_exits_1(tmp_path, capsys):
    a = write(tmp_path, "a", base())
    b = write(tmp_path, "b", set_cell(base(), "b", "milp", energy_j=199.0))
    assert main(["compare", a, b]) == 1
    captured = capsys.readouterr()
    assert "proven optimum/optima changed" in captured.err
    errors = captured.out.split("## Errors")[1].split("## Regressions")[0]
    assert "| b | none | `milp` seed 0: its proven optimum changed | 200.000000 | 199.000000 |" in errors
    # the other way round, too; and a change within the tolerance is no change
    assert main(["compare", b, a]) == 1
    c = write(tmp_path, "c", set_cell(base(), "b", "milp", energy_j=200.0 * (1 + 1e-9)))
    assert main(["compare", a, c]) == 0


def test_a_plan_cheaper_than_the_other_runs_optimum_is_an_error():
    a = base()
    b = set_cell(set_cell(base(), "a", "milp", status="time_limit"), "a", "greedy", energy_j=99.0)
    c = compare(a, b)
    assert c.exit_code == 1
    assert any("`greedy` (seed 0) in B is cheaper than A's proven optimum" in e["what"] for e in c.errors)
    # a heuristic's energy change alone (above the optimum) is a regression, not an error
    c2 = compare(a, set_cell(base(), "a", "greedy", energy_j=110.0, gap=10 / 110))
    assert c2.exit_code == 0 and [r["solver"] for r in c2.regressions] == ["greedy"]
    assert c2.regressions[0]["what"] == "median gap"


def test_wall_time_needs_the_band_and_disjoint_ranges():
    a = base()
    fp = lambda df: df["solver"] == "fictitious-play"  # noqa: E731
    slow = a.copy()
    slow.loc[fp(slow), "wall_s"] = slow.loc[fp(slow), "wall_s"] * 10
    c = compare(a, slow)
    assert [(r["solver"], r["what"]) for r in c.regressions] == [("fictitious-play", "median wall time")]
    assert c.exit_code == 0
    within = a.copy()
    within.loc[fp(within), "wall_s"] = within.loc[fp(within), "wall_s"] * (TIME_BAND * 0.9)
    assert compare(a, within).regressions == []
    # 10x slower in the median but one seed as fast as before: ranges overlap, noise
    overlap = slow.copy()
    overlap.loc[fp(overlap) & (overlap["seed"] == 0), "wall_s"] = 0.2
    assert compare(a, overlap).regressions == []
    # a faster run is an improvement; under min_time_s nothing counts
    fast = a.copy()
    fast.loc[fp(fast), "wall_s"] = fast.loc[fp(fast), "wall_s"] / 10
    assert [r["what"] for r in compare(a, fast).improvements] == ["median wall time"]
    assert compare(a, fast, min_time_s=1.0).improvements == []


def test_cells_match_on_options_whatever_the_key_order():
    a = base()
    a["options"] = json.dumps({"x": 1, "y": 2})
    b = base()
    b["options"] = json.dumps({"y": 2, "x": 1})
    c = compare(a, b)
    assert c.matched == len(a) and len(c.only_a) == len(c.only_b) == 0
    b["options"] = json.dumps({"x": 1, "y": 3})
    assert compare(a, b).matched == 0


def test_lost_acceptable_plans_and_optima_are_regressions():
    b = set_cell(base(), "b", "milp", status="time_limit")
    b = set_cell(b, "a", "greedy", acceptable=False)
    c = compare(base(), b)
    whats = {(r["instance"], r["solver"], r["what"]) for r in c.regressions}
    assert ("b", "milp", "proven optima") in whats and ("a", "greedy", "acceptable plans") in whats
    assert c.exit_code == 0


@pytest.mark.parametrize("edit, field, reason", [
    (None, "(file)", "no such file"),
    (lambda df: df.drop(columns=["energy_j"]), "energy_j", "missing column"),
    (lambda df: df.assign(wall_s=["soon"] + list(df["wall_s"][1:])), "line 2: wall_s", "not a number"),
    (lambda df: df.assign(seed=[0.5] + list(df["seed"][1:])), "line 2: seed", "not an integer"),
    (lambda df: pd.concat([df, df.iloc[[0]]]), "line 8", "duplicate cell"),
])
def test_bad_input_exits_2_naming_file_field_reason(tmp_path, capsys, edit, field, reason):
    a = write(tmp_path, "a", base())
    d = tmp_path / "b"
    d.mkdir()
    if edit is not None:
        edit(base()).to_csv(d / "results.csv", index=False)
    assert main(["compare", a, str(d)]) == 2
    assert f"{d / 'results.csv'}: {field}: {reason}" in capsys.readouterr().err


def test_runs_with_nothing_in_common_exit_2(tmp_path, capsys):
    a = write(tmp_path, "a", base())
    other = base()
    other["instance"] = "z" + other["instance"]
    b = write(tmp_path, "b", other)
    assert main(["compare", a, b]) == 2
    assert "nothing to compare" in capsys.readouterr().err
    with pytest.raises(ValueError, match="time_band"):
        compare(load_results(a), load_results(a), time_band=1.0)
