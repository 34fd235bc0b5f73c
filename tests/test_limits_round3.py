"""Limits that leak (issue 25, classes 8 and 9): what cannot be interrupted is estimated first, the
table's views are never charged to the first solver that reads them, memory estimates that refuse only
what does not fit, and an unexpected failure that is a message, not a traceback.

Wall times at 0.05 s, 1 s and 10 s limits are measured in ``benchmarks/test_bench_limits.py`` (timings
live there, not in the tests); these tests check the mechanisms behind them.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

import mes_bench.solvers._setpart as setpart
from mes_bench.actions import build_action_table
from mes_bench.bench.cell import run_cell, run_job
from mes_bench.bench.config import RunConfig
from mes_bench.bench.memory import CSV_PER_ROW, table_build_bytes
from mes_bench.cli import EXIT_BAD_INPUT, EXIT_INTERNAL, main
from mes_bench.generate import generate_instance
from mes_bench.paths import make_planner
from mes_bench.problem import Problem
from mes_bench.registry import get_solver
from mes_bench.solving.contract import Budget
from mes_bench.solving.sizes import Sizes


def _problem(n=3, m=6, k=3, seed=4):
    inst = generate_instance(n, m, k, seed)
    return inst, Problem(build_action_table(inst, make_planner("turn-line", inst), use_cache=False), inst.name)


# -- the MILPs: cvxpy's compile and HiGHS' handoff cannot be interrupted ---------------------------------
@pytest.mark.parametrize("prune", [True, False])
def test_the_nonzero_count_known_before_building_is_the_built_models(prune):
    _, problem = _problem()
    built = setpart.build_data(problem, prune=prune)
    assert setpart.model_nonzeros(Sizes.of(problem), prune=prune) == built.a_eq.nnz


def test_the_rates_are_measured_once_per_process_and_positive():
    rates = setpart.model_rates()
    assert setpart.model_rates() is rates
    assert rates.build_compile > 0 and rates.handoff > 0 and rates.nonzeros > 100_000
    assert rates.before_highs_s(2 * rates.nonzeros) == pytest.approx(2 * rates.before_highs_s(rates.nonzeros))


@pytest.mark.parametrize("name", ["milp", "milp-full", "lp-bound", "lp-round"])
def test_a_model_that_cannot_start_within_the_limit_is_not_built(monkeypatch, name):
    """With rates that make the model need 1 s per nonzero, nothing is built under a 5 s limit: the
    row has no solution and says why (estimate, nonzeros, rates), and the model builder never runs."""
    _, problem = _problem()
    problem.table_views()
    monkeypatch.setattr(setpart, "_RATES", setpart.ModelRates(0.5, 0.5, 1))
    monkeypatch.setattr(setpart, "build_data", lambda *a, **k: pytest.fail("the model was built"))
    sol = get_solver(name).solve(problem, seed=0, budget=Budget(time_limit_s=5.0))
    assert sol.status == "no_solution" and sol.actions is None and sol.lower_bound_j is None
    assert "cannot be interrupted" in sol.info["reason"] and sol.info["model_nonzeros"] > 0
    assert sol.info["estimated_start_s"] == pytest.approx(setpart.RATE_SAFETY * sol.info["model_nonzeros"])


def test_the_same_model_is_built_and_solved_when_the_estimate_fits(monkeypatch):
    _, problem = _problem()
    monkeypatch.setattr(setpart, "_RATES", setpart.ModelRates(1e-9, 1e-9, 1))
    sol = get_solver("milp-full").solve(problem, seed=0, budget=Budget(time_limit_s=5.0))
    assert sol.status == "optimal" and "estimated_start_s" not in sol.info
    assert sol.info["model_nonzeros"] == setpart.model_nonzeros(Sizes.of(problem), prune=False)


def test_the_handoff_charged_before_highs_starts_follows_the_measured_rate(monkeypatch):
    """After compiling, HiGHS is given the limit less what the handoff will take: with a handoff rate
    that leaves nothing, HiGHS is not started and the row says the limit ran out."""
    _, problem = _problem()
    rates = setpart.ModelRates(1e-12, 10.0 / setpart.model_nonzeros(Sizes.of(problem), prune=True), 1)
    monkeypatch.setattr(setpart, "_RATES", rates)
    monkeypatch.setattr(setpart.ModelRates, "before_highs_s", lambda self, nnz: 0.0)  # let it compile
    sol = get_solver("milp").solve(problem, seed=0, budget=Budget(time_limit_s=5.0))
    assert sol.status == "no_solution" and "ran out" in sol.info["reason"]


# -- a cell's row does not depend on which other solvers were selected ------------------------------------
def _rows(inst, order):
    from mes_bench.bench.runner import prepare

    config = RunConfig(solvers=list(order), planner="turn-line", figures=False, time_limit_s=60.0, use_cache=False)
    prep = prepare([(Path(f"{inst.name}.json"), inst)], config, need_table=True)[0]
    return {name: run_job(prep, name, 0, config) for name in order}


def test_the_table_views_are_ready_before_the_first_readers_clock_starts(monkeypatch):
    """Whichever table reader runs first finds the pruned table and the incidence computed: they are
    prepared outside its clock, so its row is the row it has when run alone."""
    from mes_bench.solvers.milp import Milp

    seen = {}
    real = Milp.solve

    def spy(self, problem, **kw):
        seen.update({name: name in problem.__dict__ for name in Problem.TABLE_VIEWS})
        return real(self, problem, **kw)

    monkeypatch.setattr(Milp, "solve", spy)
    inst = generate_instance(4, 9, 3, seed=2, name="sel")
    _rows(inst, ["milp"])
    assert seen and all(seen.values()), seen


def test_an_exact_row_is_the_same_alone_and_after_other_solvers():
    inst = generate_instance(4, 9, 3, seed=2, name="sel")
    alone = _rows(inst, ["milp"])["milp"]
    after = _rows(inst, ["lp-bound", "branch-price", "greedy", "milp"])["milp"]
    keys = ("status", "energy_j", "lower_bound_j", "routes", "actions")
    assert alone["status"] == "optimal"
    assert {k: after[k] for k in keys} == {k: alone[k] for k in keys}
    assert json.loads(after["info"])["columns"] == json.loads(alone["info"])["columns"]


# -- mes-bench actions: a table that does not fit is refused before it is built --------------------------
def test_actions_refuses_a_table_over_the_memory_limit(tmp_path, capsys):
    inst = generate_instance(1, 10, 10, 1)
    path = tmp_path / "one.json"
    path.write_text(inst.to_json())
    out = tmp_path / "t.csv"
    assert main(["actions", str(path), "--csv", str(out)]) == EXIT_BAD_INPUT
    err = capsys.readouterr().err
    assert str(path) in err and "--memory-limit" in err and "Traceback" not in err
    assert not out.exists()


def test_actions_counts_the_csv_in_its_estimate(tmp_path, capsys):
    inst = generate_instance(2, 6, 3, 1)
    path = tmp_path / "two.json"
    path.write_text(inst.to_json())
    s = Sizes.of(inst)
    build = table_build_bytes(s)
    between = str(build + CSV_PER_ROW * s.n_robots * s.n_actions // 2)
    assert main(["actions", str(path), "--no-cache", "--memory-limit", between]) == 0
    assert main(["actions", str(path), "--no-cache", "--memory-limit", between, "--csv", str(tmp_path / "t.csv")]) \
        == EXIT_BAD_INPUT
    assert "build and write" in capsys.readouterr().err and not (tmp_path / "t.csv").exists()


# -- the last resort: a failure nobody foresaw is a message and exit 4 --------------------------------------
@pytest.mark.parametrize("exc, words", [(RuntimeError("boom"), "internal error"), (MemoryError(), "out of memory")])
def test_an_unexpected_failure_is_named_without_a_traceback(monkeypatch, capsys, tmp_path, exc, words):
    import mes_bench.cli as cli

    def broken(args):
        raise exc

    monkeypatch.setattr(cli, "cmd_schema", broken)
    monkeypatch.delenv("MES_BENCH_DEBUG", raising=False)
    assert main(["schema", "--out", str(tmp_path / "s.json")]) == EXIT_INTERNAL
    err = capsys.readouterr().err
    assert words in err and "Traceback" not in err


def test_the_oracle_solvers_fit_the_default_limit_on_the_issues_100_by_500_team():
    """100 x 500 (m_max 5) was skipped by every oracle solver as needing 62.7 GiB (it peaked at 490 MB):
    under the run's auto time limit each default solver's estimate fits the default 4 GiB."""
    from mes_bench.bench.config import auto_time_limit, default_solvers
    from mes_bench.bench.memory import DEFAULT_MEMORY_LIMIT, solver_bytes

    sizes = Sizes(100, 500, 5)
    limit = auto_time_limit(500)
    for name in default_solvers():
        solver = get_solver(name)
        if solver.needs_table:
            continue
        assert solver_bytes(solver, sizes, has_table=False, time_limit_s=limit) < DEFAULT_MEMORY_LIMIT, name


def test_a_solver_that_prefers_the_table_goes_without_it_where_only_that_fits(tmp_path):
    """``greedy`` prefers the table but prices through the oracle too: under a memory limit that its
    table cell exceeds and its oracle cell fits, it runs on the oracle (the table stays for `milp`),
    instead of being skipped; without the limit it reads the table."""
    from mes_bench.bench.cell import uses_table
    from mes_bench.bench.memory import solver_bytes
    from mes_bench.bench.runner import prepare

    inst = generate_instance(6, 12, 5, 1, name="prefers")
    sizes = Sizes.of(inst)
    greedy = get_solver("greedy")
    with_t = solver_bytes(greedy, sizes, has_table=True, time_limit_s=30.0)
    others = max(solver_bytes(greedy, sizes, has_table=False, time_limit_s=30.0), table_build_bytes(sizes),
                 solver_bytes(get_solver("milp"), sizes, has_table=True))
    assert others < with_t  # a limit between: the table and milp fit, greedy only without the table
    between = (with_t + others) // 2
    rows = {}
    for limit in (None, between):
        config = RunConfig(solvers=["milp", "greedy"], planner="turn-line", figures=False, time_limit_s=30.0,
                           use_cache=False, memory_limit_bytes=limit)
        prep = prepare([(Path("p.json"), inst)], config, need_table=True,
                       solvers=[get_solver("milp"), greedy])[0]
        assert prep.problem.table_built and uses_table(greedy, prep, config) == (limit is None)
        rows[limit] = {name: run_cell(prep, name, 0, config) for name in ("milp", "greedy")}
    fits, tight = rows[None], rows[between]
    assert fits["greedy"]["actions"] == "table" and tight["greedy"]["actions"] == "oracle"
    assert tight["greedy"]["status"] == "done" and tight["milp"]["status"] == "optimal"
    assert tight["greedy"]["energy_j"] == pytest.approx(fits["greedy"]["energy_j"], rel=1e-9)
