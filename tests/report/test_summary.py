"""Across instances: profiles against brute force, the table per solver from its definitions, the
best bound's rules, and ``mes-bench summary`` on a written results.csv (and on bad ones)."""

from __future__ import annotations

import math

import numpy as np
import pandas as pd
import pytest

from mes_bench.results import RESULT_COLUMNS
from mes_bench.cli import main
from mes_bench.report.summary import MIN_INSTANCES, across, profile_curve, report_section, write_summary
from tests.report.test_run import row

NAN = math.nan


def delta(x, y):
    return abs(x - y) / max(x, y)


def three_instances() -> pd.DataFrame:
    """Three instances: milp proves each optimum; greedy is fast and close; fp has two seeds."""
    rows = []
    optimum = {"a": 100.0, "b": 200.0, "c": 50.0}
    for inst, opt in optimum.items():
        rows.append(row(inst, "milp", "exact", "optimal", opt, wall={"a": 1.0, "b": 4.0, "c": 0.5}[inst]))
        rows.append(row(inst, "branch-price", "exact", "optimal", opt, wall={"a": 2.0, "b": 1.0, "c": 2.5}[inst]))
    # greedy: exact on a, 0.5% off on b (solves at 1%), 10% off on c
    rows.append(row("a", "greedy", "heuristic", "done", 100.0, wall=0.01))
    rows.append(row("b", "greedy", "heuristic", "done", 201.0, wall=0.02))
    rows.append(row("c", "greedy", "heuristic", "done", 55.0, wall=0.01))
    # fp: seeds 0, 1, 2 on a (energies 100, 102, 130), one unacceptable run on b, no row on c
    for s, (e, w) in enumerate([(100.0, 0.3), (102.0, 0.2), (130.0, 0.1)]):
        rows.append(row("a", "fictitious-play", "learner", "converged", e, seed=s, wall=w))
    rows.append(row("b", "fictitious-play", "learner", "max_iter", 190.0, acceptable=False, wall=0.5))
    return pd.DataFrame(rows, columns=RESULT_COLUMNS)


def test_profile_curve_matches_counting():
    rng = np.random.default_rng(7)
    for _ in range(50):
        v = rng.choice([1.0, 1.5, 2.0, 3.0, np.inf, np.nan], size=rng.integers(1, 9))
        xs, rho = profile_curve(v, start=1.0)
        assert xs[0] == 1.0 and np.all(np.diff(xs) > 0) and np.all(np.diff(rho) >= 0)
        for x, r in zip(xs, rho):
            assert r == pytest.approx(np.sum(v <= x) / len(v))  # nan and inf never count, stay in the total
        # between steps the curve is flat: just below the next step it is still the previous value
        for x, r in zip(xs[1:], rho[:-1]):
            assert np.sum(v <= np.nextafter(x, 0)) / len(v) == pytest.approx(r)


def test_the_table_per_solver_follows_its_definitions():
    a = across(three_instances(), target_gap=0.01)
    t = a.table.set_index("entry")
    assert set(t.index) == {"milp", "branch-price", "greedy", "fictitious-play"}
    assert (a.problems["bound_kind"] == "team optimum").all()
    # greedy: solved a and b (0.5% <= 1%), not c; gaps 0, 1/201, 5/55
    g = [0.0, delta(201, 200), delta(55, 50)]
    assert t.loc["greedy", "solved"] == 2 and t.loc["greedy", "n"] == 3
    assert t.loc["greedy", "median_gap"] == pytest.approx(np.median(g))
    assert t.loc["greedy", "worst_gap"] == pytest.approx(max(g))
    # reference per instance: the exact method proving the optimum fastest (milp on a and c, bp on b)
    assert list(a.problems.set_index("instance").loc[["a", "b", "c"], "reference"]) == ["milp", "branch-price", "milp"]
    ratios = [0.01 / 1.0, 0.02 / 1.0, 0.01 / 0.5]
    assert t.loc["greedy", "geo_ratio"] == pytest.approx(math.exp(np.mean(np.log(ratios))))
    assert t.loc["milp", "geo_ratio"] == pytest.approx(math.exp(np.mean(np.log([1.0, 4.0, 1.0]))))
    # fp on a: median gap of (0, 2/102, 30/130); median time over seeds with the unsolved one infinite
    fp_a_gap = np.median([0.0, delta(102, 100), delta(130, 100)])
    assert a.gap.loc["a", "fictitious-play"] == pytest.approx(fp_a_gap)
    assert a.gap.loc["b", "fictitious-play"] == math.inf and a.gap.loc["c", "fictitious-play"] == math.inf
    assert t.loc["fictitious-play", "solved"] == 0  # one of three seeds solves a: the median does not
    assert t.loc["fictitious-play", "ran"] == 2 and t.loc["fictitious-play", "no_plan"] == 1
    # wins: smallest median gap, ties count for each (the two exact methods win everywhere)
    assert t.loc["milp", "wins"] == t.loc["branch-price", "wins"] == 3 and t.loc["greedy", "wins"] == 1
    # the performance profile at tau = 1 is "fastest to solve": greedy on a and b, milp on c
    assert t.loc["greedy", "fastest"] == 2 and t.loc["milp", "fastest"] == 1
    # performance ratios: time to solve over the fastest solving time of the instance
    assert a.time.loc["c", "milp"] == pytest.approx(1.0) and a.time.loc["c", "branch-price"] == pytest.approx(5.0)
    assert a.time.loc["a", "milp"] == pytest.approx(1.0 / 0.01) and a.time.loc["c", "greedy"] == math.inf


def test_best_bound_without_an_optimum_is_the_largest_lower_bound_and_never_a_partitions():
    rows = [
        row("a", "milp", "exact", "time_limit", 110.0, bound=90.0),
        row("a", "lp-bound", "bound", "optimal", NAN, acceptable=False, bound=95.0),
        row("a", "greedy", "heuristic", "done", 120.0),
    ]
    part = row("a", "milp", "exact", "optimal", 105.0, bound=105.0)
    part["partition"] = "voronoi"  # the partition's optimum: more than the team's bound, never the team's bound
    rows.append(part)
    rows += [row("b", "greedy", "heuristic", "done", 10.0), row("b", "cbba", "learner", "done", 11.0)]
    a = across(pd.DataFrame(rows, columns=RESULT_COLUMNS)).problems.set_index("instance")
    assert a.loc["a", "bound_kind"] == "team bound" and a.loc["a", "best_bound"] == 95.0
    assert a.loc["b", "bound_kind"].startswith("best plan found") and a.loc["b", "best_bound"] == 10.0
    # the partition's rows are their own entry, measured against the team's bound
    t = across(pd.DataFrame(rows, columns=RESULT_COLUMNS))
    assert "milp (partition)" in set(t.table["entry"])
    assert t.gap.loc["a", "milp (partition)"] == pytest.approx(delta(105, 95))


def test_a_plan_below_the_best_bound_is_reported():
    rows = [row(i, "milp", "exact", "optimal", 100.0) for i in "abc"]
    rows.append(row("b", "greedy", "heuristic", "done", 90.0))
    df = pd.DataFrame(rows, columns=RESULT_COLUMNS)
    text = report_section(df, None, draw=False)
    assert "Warning: on b a plan of greedy is cheaper than the best bound" in text


def test_exact_solvers_that_prove_different_optima_are_flagged():
    rows = [row(i, "milp", "exact", "optimal", 100.0) for i in "abc"]
    rows.append(row("b", "branch-price", "exact", "optimal", 97.0))    # a wrong bound or price somewhere
    rows.append(row("c", "branch-price", "exact", "optimal", 100.0 + 1e-7))  # round-off: agreement
    text = report_section(pd.DataFrame(rows, columns=RESULT_COLUMNS), None, draw=False)
    assert "**Warning: exact solvers disagree**" in text and "b (by 3 J)" in text and "c (by" not in text


def test_the_run_section_needs_three_instances():
    df = three_instances()
    assert report_section(df[df["instance"] != "c"], None, draw=False) is None
    assert MIN_INSTANCES == 3
    text = report_section(df, None, draw=False)
    assert text.startswith("## Across instances") and "**Solved**" in text and "**Best bound**" in text


def test_summary_command_writes_markdown_and_both_profiles(tmp_path, capsys):
    run = tmp_path / "run"
    run.mkdir()
    three_instances().to_csv(run / "results.csv", index=False)
    assert main(["summary", str(run)]) == 0
    text = (run / "summary.md").read_text(encoding="utf-8")
    assert "mes-bench summary" in text and "`abc123`" in text  # the run's commit is stated
    assert "![performance profile](figures/profile_time.png)" in text and "![gap profile](figures/profile_gap.png)" in text
    for f in ("profile_time.png", "profile_gap.png"):
        assert (run / "figures" / f).read_bytes()[:4] == b"\x89PNG"
    line = next(ln for ln in text.splitlines() if ln.startswith("| `greedy`"))
    assert "2/3" in line and f"{100 * delta(55, 50):.2f}%" in line
    out = tmp_path / "elsewhere" / "s.md"
    out.parent.mkdir()
    assert main(["summary", str(run), "--out", str(out), "--no-figures", "--target-gap", "10%"]) == 0
    line = next(ln for ln in out.read_text(encoding="utf-8").splitlines() if ln.startswith("| `greedy`"))
    assert "3/3" in line  # 9.1% <= 10%
    assert not (out.parent / "figures").exists()


@pytest.mark.parametrize("edit, field, reason", [
    (None, "(file)", "no such file"),
    (lambda df: df.drop(columns=["wall_s"]), "wall_s", "missing column"),
    (lambda df: df.assign(energy_j=["lots"] + list(df["energy_j"][1:])), "line 2: energy_j", "not a number"),
    (lambda df: df.assign(kind=["magic"] + list(df["kind"][1:])), "line 2: kind", "unknown solver kind"),
    (lambda df: df.assign(acceptable=["maybe"] + list(df["acceptable"][1:])), "line 2: acceptable", "not true or false"),
    (lambda df: df.assign(info=['{"reason": "cut'] + ["{}"] * (len(df) - 1)), "line 2: info", "not a JSON object"),
    (lambda df: df.assign(options=["[1, 2]"] + ["{}"] * (len(df) - 1)), "line 2: options", "not a JSON object"),
])
def test_summary_of_a_bad_results_table_exits_2_and_names_file_field_reason(tmp_path, capsys, edit, field, reason):
    run = tmp_path / "run"
    run.mkdir()
    if edit is not None:
        edit(three_instances()).to_csv(run / "results.csv", index=False)
    assert main(["summary", str(run)]) == 2
    err = capsys.readouterr().err
    assert f"{run / 'results.csv'}: {field}: {reason}" in err
    assert not (run / "summary.md").exists()


def test_summary_refuses_an_empty_file(tmp_path, capsys):
    (tmp_path / "results.csv").write_text("", encoding="utf-8")
    assert main(["summary", str(tmp_path)]) == 2
    assert "empty file" in capsys.readouterr().err
    three_instances().to_csv(tmp_path / "results.csv", index=False)
    with pytest.raises(ValueError, match="target_gap"):
        write_summary(tmp_path, target_gap=-1, draw=False)


def test_an_entry_solves_when_more_than_half_its_runs_do():
    rows = [row(i, "milp", "exact", "optimal", 100.0, wall=1.0) for i in "abc"]
    # two seeds each: on a both solve, on b one of two, on c none
    for inst, energies in {"a": (100.0, 100.5), "b": (100.0, 120.0), "c": (120.0, 130.0)}.items():
        rows += [row(inst, "cbba", "learner", "done", e, seed=s, wall=0.1) for s, e in enumerate(energies)]
    t = across(pd.DataFrame(rows, columns=RESULT_COLUMNS), target_gap=0.01)
    assert t.table.set_index("entry").loc["cbba", "solved"] == 1
    assert math.isfinite(t.time.loc["a", "cbba"]) and t.time.loc["b", "cbba"] == math.inf


def test_library_references_give_the_best_bound_and_families_get_a_table():
    from mes_bench.report.summary import family_lines

    rows = []
    for inst in ("ring_3x9_m3_s1", "ring_3x10_m3_s1", "clustered_3x9_m3_s1", "big_one"):
        rows.append(row(inst, "greedy", "heuristic", "done", 110.0))
        rows.append(row(inst, "coalition-br", "learner", "converged", 101.0))
    df = pd.DataFrame(rows, columns=RESULT_COLUMNS)
    refs = {"ring_3x9_m3_s1": {"best_known_j": 100.0, "lower_bound_j": 100.0, "status": "proven"},
            "ring_3x10_m3_s1": {"best_known_j": 101.0, "lower_bound_j": 95.0, "status": "open"}}
    a = across(df, target_gap=0.02, references=refs).problems.set_index("instance")
    assert a.loc["ring_3x9_m3_s1", "bound_kind"] == "library optimum" and a.loc["ring_3x9_m3_s1", "best_bound"] == 100
    assert a.loc["ring_3x10_m3_s1", "bound_kind"] == "library bound" and a.loc["ring_3x10_m3_s1", "best_bound"] == 95
    assert a.loc["big_one", "bound_kind"].startswith("best plan")
    t = across(df, target_gap=0.02, references=refs)
    lines = "\n".join(family_lines(t))
    assert "ring (2)" in lines and "clustered (1)" in lines and "other (1)" in lines
    cb = next(line for line in family_lines(t) if line.startswith("| `coalition-br`"))
    assert cb.split(" | ")[1].startswith("1,")  # solves ring_3x9 (1% of the proven 100 J), not ring_3x10 (6%)


def test_runs_over_several_families_get_a_gap_profile_per_family(tmp_path):
    rows = []
    for inst in ("ring_3x9_m3_s1", "ring_3x10_m3_s1", "clustered_3x9_m3_s1"):
        rows.append(row(inst, "milp", "exact", "optimal", 100.0))
        rows.append(row(inst, "greedy", "heuristic", "done", 110.0))
    text = report_section(pd.DataFrame(rows, columns=RESULT_COLUMNS), tmp_path, draw=True)
    assert "![gap profiles per family](figures/profile_gap_by_family.png)" in text
    assert (tmp_path / "figures" / "profile_gap_by_family.png").read_bytes()[:4] == b"\x89PNG"
    single = pd.DataFrame(rows, columns=RESULT_COLUMNS)
    single["instance"] = single["instance"].str.replace("clustered_3x9", "ring_3x11")
    text = report_section(single, tmp_path / "one", draw=True)
    assert "per family" not in text  # one family: no table, no figure


def test_a_solver_skipped_on_every_instance_is_named_with_its_reason_not_ranked_last():
    """A peer without its extra is skipped everywhere: it gets a line under the table, not a ranked row
    of "no plan"; a solver skipped on some instances only stays in the table."""
    df = three_instances()
    reason = '{"reason": "pyvrp needs the \'peers\' extra: pip install mes-bench[peers]"}'
    extra = [row(i, "pyvrp", "heuristic", "skipped", NAN, acceptable=False, info=reason) for i in "abc"]
    extra += [row("a", "ortools", "heuristic", "skipped", NAN, acceptable=False, info=reason),
              row("b", "ortools", "heuristic", "done", 201.0), row("c", "ortools", "heuristic", "done", 50.0)]
    a = across(pd.concat([df, pd.DataFrame(extra, columns=RESULT_COLUMNS)], ignore_index=True))
    assert "pyvrp" not in set(a.table["entry"]) and "ortools" in set(a.table["entry"])
    assert a.not_run == {"pyvrp": "pyvrp needs the 'peers' extra: pip install mes-bench[peers]"}
    only_pyvrp = across(pd.concat([df, pd.DataFrame(extra[:3], columns=RESULT_COLUMNS)], ignore_index=True))
    assert only_pyvrp.table.equals(across(three_instances()).table)  # the others' rows are as without it
    text = report_section(pd.concat([df, pd.DataFrame(extra, columns=RESULT_COLUMNS)], ignore_index=True),
                          None, draw=False)
    assert "**Not run** (skipped on every instance, so not ranked): `pyvrp`: pyvrp needs the 'peers' extra" in text
    assert "| `pyvrp` |" not in text
