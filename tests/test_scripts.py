"""The measurement scripts' arithmetic (``scripts/anytime.py``): rendered from rows, nothing run."""

from __future__ import annotations

import importlib.util
import math
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def _load(name: str):
    spec = importlib.util.spec_from_file_location(f"script_{name}", ROOT / "scripts" / f"{name}.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def _rows(cells):
    rows = []
    for (solver, inst, budget, seed), gap in cells.items():
        rows.append({"instance": inst, "family": inst.split("_")[0], "n_sensors": 200, "solver": solver,
                     "kind": "heuristic", "seed": seed, "budget_s": budget, "status": "done",
                     "energy_j": 100.0 * (1 + gap), "wall_s": budget, "gap": gap, "source": "run"})
    return rows


def test_anytime_report_counts_wins_thresholds_and_missing_plans(tmp_path):
    anytime = _load("anytime")
    cells = {
        # instance a: ours better at 1 s, pyvrp better at 10 s
        ("coalition-rr", "uniform_a", 1.0, 0): 0.010, ("coalition-rr", "uniform_a", 1.0, 1): 0.012,
        ("coalition-rr", "uniform_a", 10.0, 0): 0.008, ("coalition-rr", "uniform_a", 10.0, 1): 0.008,
        ("pyvrp", "uniform_a", 1.0, 0): 0.030, ("pyvrp", "uniform_a", 10.0, 0): 0.001,
        # instance b: pyvrp has no plan at 1 s; a tie at 10 s
        ("coalition-rr", "ring_b", 1.0, 0): 0.025, ("coalition-rr", "ring_b", 10.0, 0): 0.005,
        ("pyvrp", "ring_b", 1.0, 0): math.nan, ("pyvrp", "ring_b", 10.0, 0): 0.005,
    }
    rows = _rows(cells)
    path = tmp_path / "runs.csv"
    anytime.write_rows(rows, path)
    again = anytime.read_rows(path)
    assert len(again) == len(rows) and again[0]["budget_s"] == rows[0]["budget_s"]
    text = anytime.report(again, tmp_path, "header").read_text()
    assert (tmp_path / "figures" / "gap_vs_budget.png").is_file()
    # ours at 1 s: medians 1.1% and 2.5%; pyvrp at 1 s: 3.0% and one instance without a plan
    assert "| `coalition-rr` | heuristic | 1.80% / 2.50% / 0 | 0.65% / 0.80% / 0 |" in text
    assert "| `pyvrp` | heuristic | 3.00% / 3.00% / 1 | 0.30% / 0.50% / 0 |" in text
    # within 1%: ours at 10 s on both; within 2%: ours at 1 s on a (1.1%), 10 s on b
    assert "| `coalition-rr` | 10 s / 10 s | 5.5 s / 10 s |" in text
    assert "| 1 s | 2 | 0 | 0 | 100% |" in text
    assert "| 10 s | 0 | 1 | 1 | 0% |" in text


def test_anytime_time_to_threshold_says_when_never_reached(tmp_path):
    anytime = _load("anytime")
    rows = _rows({("coalition-rr", "tight_c", 1.0, 0): 0.05, ("coalition-rr", "tight_c", 10.0, 0): 0.03})
    text = anytime.report(rows, tmp_path, "header").read_text()
    assert "| `coalition-rr` | > 10 s / > 10 s | > 10 s / > 10 s |" in text
    with pytest.raises(KeyError):
        anytime.report([{k: v for k, v in rows[0].items() if k != "gap"}], tmp_path, "header")


def test_anytime_report_by_family_and_peers_are_not_ours(tmp_path):
    anytime = _load("anytime")
    rows = _rows({("greedy", "ring_a", 1.0, 0): 0.10, ("greedy", "ring_b", 1.0, 0): 0.20,
                  ("greedy", "depot_c", 1.0, 0): 0.05, ("ortools", "ring_a", 1.0, 0): 0.01,
                  ("ortools", "ring_b", 1.0, 0): 0.01, ("ortools", "depot_c", 1.0, 0): 0.01,
                  ("pyvrp", "ring_a", 1.0, 0): 0.02, ("pyvrp", "ring_b", 1.0, 0): 0.30,
                  ("pyvrp", "depot_c", 1.0, 0): 0.30})
    text = anytime.report(rows, tmp_path, "header").read_text()
    assert "| ring | `greedy` | 15.00% / 20.00% |" in text and "| depot | `greedy` | 5.00% / 5.00% |" in text
    # ortools is a peer: it never counts as ours, so greedy alone faces pyvrp (better on b and c)
    assert anytime.is_peer("ortools") and anytime.is_peer("pyvrp-capped") and not anytime.is_peer("greedy")
    assert "the best of `greedy` (heuristic)" in text
    assert "| 1 s | 2 | 1 | 0 | 67% |" in text


def test_a_budget_measured_on_some_instances_only_leaves_the_others_out_of_its_medians_and_contest(tmp_path):
    anytime = _load("anytime")
    cells = {("coalition-rr", "uniform_a", 10.0, 0): 0.008, ("pyvrp", "uniform_a", 10.0, 0): 0.001,
             ("coalition-rr", "ring_b", 10.0, 0): 0.004, ("pyvrp", "ring_b", 10.0, 0): 0.006,
             # 60 s on ring_b only: the contest at 60 s has one instance, not a loss for the missing one
             ("coalition-rr", "ring_b", 60.0, 0): 0.001, ("pyvrp", "ring_b", 60.0, 0): 0.003}
    text = anytime.report(_rows(cells), tmp_path, "header").read_text()
    assert "| 60 s | 1 | 0 | 0 | 100% |" in text and "| 10 s | 1 | 1 | 0 | 50% |" in text
    # never within 2%: one instance measured up to 60 s, one up to 10 s only: "> 10 s" is all that is known
    never = _rows({("coalition-rr", "tight_c", 10.0, 0): 0.05, ("coalition-rr", "tight_c", 60.0, 0): 0.03,
                   ("coalition-rr", "long_d", 10.0, 0): 0.04})
    assert "| `coalition-rr` | > 10 s / > 10 s | > 10 s / > 10 s |" in anytime.report(never, tmp_path, "h").read_text()
    once = _rows({("coalition-rr", "tight_c", 10.0, 0): 0.05, ("coalition-rr", "tight_c", 60.0, 0): 0.03})
    assert "| `coalition-rr` | > 60 s / > 60 s | > 60 s / > 60 s |" in anytime.report(once, tmp_path, "h").read_text()
    assert "| `coalition-rr` | heuristic | 0.60% / 0.80% / 0 | 0.10% / 0.10% / 0 |" in text


def test_add_keeps_the_rows_and_provenance_a_run_does_not_replace(tmp_path, monkeypatch):
    anytime = _load("anytime")
    old = _rows({("coalition-rr", "ring_b", 10.0, 0): 0.004, ("coalition-rr", "ring_b", 60.0, 0): 0.009,
                 ("pyvrp", "ring_b", 10.0, 0): 0.006})
    anytime.write_rows(old, tmp_path / "runs.csv")
    (tmp_path / "measured.txt").write_text("Written by the first run.\n")
    new = _rows({("coalition-rr", "ring_b", 60.0, 0): 0.001, ("pyvrp", "ring_b", 60.0, 0): 0.003})
    monkeypatch.setattr(anytime, "measure", lambda args: [dict(r) for r in new])
    assert anytime.main(["--budgets", "60", "--solvers", "coalition-rr,pyvrp", "--out", str(tmp_path), "--add"]) == 0
    rows = anytime.read_rows(tmp_path / "runs.csv")
    got = {(r["solver"], r["budget_s"]): r["gap"] for r in rows}
    assert len(rows) == 4 and got[("coalition-rr", 60.0)] == pytest.approx(0.001)  # replaced, not doubled
    assert got[("coalition-rr", 10.0)] == pytest.approx(0.004) and got[("pyvrp", 10.0)] == pytest.approx(0.006)
    measured = (tmp_path / "measured.txt").read_text()
    assert measured.startswith("Written by the first run. Added rows: Written by `python scripts/anytime.py "
                               "--budgets 60 ") and "--add`" in measured
    monkeypatch.setattr(anytime, "measure", lambda args: [dict(r) for r in new])
    anytime.main(["--budgets", "60", "--solvers", "coalition-rr,pyvrp", "--out", str(tmp_path)])
    assert len(anytime.read_rows(tmp_path / "runs.csv")) == 2  # without --add the folder holds this run alone


def test_a_cell_warms_the_planner_before_its_clock_starts(monkeypatch):
    """The first timed solve of a process must not pay the planner's compile (it took a 1 s cell 17 s)."""
    from tests.helpers import make_instance

    anytime = _load("anytime")
    events = []
    monkeypatch.setattr(anytime, "warm_oracle", lambda oracle: events.append(("warm", oracle)))

    class Fake:
        def solve(self, problem, *, seed, budget):
            events.append(("solve", problem.oracle))
            from mes_bench.solving.contract import make_solution

            return make_solution(self, problem, "done", tours=[()] * problem.n_robots)

        name, kind = "fake", "heuristic"

    monkeypatch.setattr(anytime, "get_solver", lambda name: Fake())
    anytime.run_cell(make_instance(2, 3, 2, seed=0), "fake", 0, 1.0)
    assert [e[0] for e in events] == ["warm", "solve"] and events[0][1] is events[1][1]
