"""The run report from a hand-made results table: ranking order, optimum line, notes."""

from __future__ import annotations

import json
import math
import re

import pandas as pd
import pytest

from mes_bench.results import RESULT_COLUMNS
from mes_bench.report.run import render_report

NAN = math.nan


def row(instance, solver, kind, status, energy, *, seed=0, acceptable=True, gap=NAN, wall=0.1, bound=NAN,
        routes=None, info="{}", error="", iterations=None):
    r = {c: None for c in RESULT_COLUMNS}
    has_plan = math.isfinite(energy)
    r.update({
        "instance": instance, "file": f"instances/{instance}.json", "solver": solver, "kind": kind, "seed": seed,
        "status": status, "energy_j": energy, "lower_bound_j": bound, "acceptable": acceptable, "gap": gap,
        "iterations": iterations, "converged_at": None, "build_s": 0.0, "solve_s": wall, "wall_s": wall,
        "routes": routes if routes is not None else (json.dumps({"A1": ["T1"]}) if has_plan else ""),
        "options": "{}", "n_robots": 2, "n_sensors": 3, "m_max": 2, "actions_per_robot": 10,
        "planner": "turn-line", "energy_engine": "analytic", "table_build_s": 0.25, "table_cached": False,
        "time_limit_s": 60.0, "groups": 1, "workers": 1, "resumed": False, "info": info, "error": error,
        "mes_bench_version": "0.1.0", "git_commit": "abc123", "python": "3.11.0", "machine": "test box",
        "versions": "numpy 2.0;cvxpy 1.6",
    })
    return r


def results_table() -> pd.DataFrame:
    rows = [
        # "tiny": the ranking. Three plans tie at 100 J: the exact ones first (by time), then the heuristic.
        row("tiny", "milp", "exact", "optimal", 100.0, gap=0.0, wall=0.5),
        row("tiny", "brute-force", "exact", "optimal", 100.0, gap=0.0, wall=2.0),
        row("tiny", "greedy", "heuristic", "done", 100.0, gap=0.0, wall=0.001),
        row("tiny", "jsfp-marden", "learner", "converged", 105.0, gap=5 / 105, wall=0.01, info='{"nash": true}',
            iterations=12),
        # acceptable in one run of two: after every always-acceptable plan although its median is 100 J
        row("tiny", "fictitious-play", "learner", "converged", 101.0, seed=0, gap=1 / 101, wall=0.02,
            info='{"nash": true}', iterations=20),
        row("tiny", "fictitious-play", "learner", "converged", 99.0, seed=1, acceptable=False, wall=0.02,
            info='{"nash": false}', iterations=30),
        # never acceptable, cheapest of all
        row("tiny", "log-linear", "learner", "max_iter", 90.0, acceptable=False, wall=0.01, iterations=200),
        # no plan: after every plan, by time
        row("tiny", "cbba", "learner", "error", NAN, acceptable=False, wall=0.003, error="RuntimeError: boom"),
        row("tiny", "coalition-br", "learner", "skipped", NAN, acceptable=False, wall=0.001,
            info='{"reason": "more than 62 sensors"}'),
        # a bound: always last
        row("tiny", "lp-bound", "bound", "optimal", NAN, acceptable=False, bound=95.0, gap=5 / 100, wall=0.05),
        # "other": no proven optimum
        row("other", "milp", "exact", "time_limit", 48.0, wall=60.0),
        row("other", "greedy", "heuristic", "done", 50.0, wall=0.002),
        # "split": two exact solvers that disagree
        row("split", "milp", "exact", "optimal", 100.0, gap=0.0, wall=0.1),
        row("split", "milp-full", "exact", "optimal", 100.5, gap=0.5 / 100.5, wall=0.2),
        # "part": solved whole (branch-price) and within its partition (milp on the groups)
        dict(row("part", "branch-price", "exact", "optimal", 100.0, gap=0.0, wall=3.0), partition="none"),
        dict(row("part", "milp", "exact", "optimal", 110.0, gap=10 / 110, wall=0.2), partition="voronoi"),
        dict(row("part", "greedy", "heuristic", "done", 120.0, gap=20 / 120, wall=0.01), partition="voronoi"),
        # "hard": no team optimum, a team bound; the partition's optimum
        dict(row("hard", "branch-price", "exact", "time_limit", 105.0, bound=98.0, wall=60.0), partition="none"),
        dict(row("hard", "milp", "exact", "optimal", 110.0, wall=0.2), partition="voronoi"),
    ]
    return pd.DataFrame(rows, columns=RESULT_COLUMNS)


@pytest.fixture(scope="module")
def report(tmp_path_factory) -> str:
    """The report of :func:`results_table`, written once for the module (the tests only read it)."""
    tmp_path = tmp_path_factory.mktemp("report")
    record = {"command": "mes-bench run tiny.json", "reference_added": True, "time_limit_s": 60.0,
              "planner": "turn-line", "energy_engine": "analytic", "figures": False, "instances": {}}
    path = render_report(results_table(), tmp_path, record)
    assert path == tmp_path / "report.md"
    return path.read_text(encoding="utf-8")


def section(text: str, name: str) -> str:
    parts = re.split(r"^## ", text, flags=re.M)
    found = [p for p in parts if p.startswith(name + "\n")]
    assert len(found) == 1, f"no single section {name!r}"
    return found[0]


def ranking(sec: str) -> list[list[str]]:
    """The ranking table's rows as cells."""
    out = []
    for line in sec.splitlines():
        m = re.match(r"^\| (\d+) \| (.*) \|$", line)
        if m:
            out.append([m.group(1)] + m.group(2).split(" | "))
    return out


def test_the_ranking_follows_the_documented_order(report):
    """Bounds last; plans before no plans; most often acceptable first; then energy, kind, time."""
    rows = ranking(section(report, "tiny"))
    assert [r[0] for r in rows] == [str(k) for k in range(1, 10)]
    assert [r[1] for r in rows] == [f"`{s}`" for s in (
        "milp", "brute-force", "greedy", "jsfp-marden", "fictitious-play", "log-linear", "coalition-br", "cbba",
        "lp-bound")]


def test_the_ranking_rows_carry_the_table_values(report):
    by_solver = {r[1].strip("`"): r for r in ranking(section(report, "tiny"))}
    # rank, solver, kind, status, energy, gap, acceptable, NE, iterations, wall, speed-up
    assert by_solver["milp"][2:] == ["exact", "optimal", "100.00", "0.00%", "1/1", "-", "-", "500.0 ms", "1.00x"]
    assert by_solver["greedy"][9:] == ["1.0 ms", "500.00x"]               # 0.5 s / 1 ms
    assert by_solver["jsfp-marden"][4:9] == ["105.00", "4.76%", "1/1", "1/1", "12"]
    fp = by_solver["fictitious-play"]
    assert fp[3] == "converged x2" and fp[4] == "100.00 [99.00, 101.00]"
    assert fp[5] == "0.99%" and fp[6] == "1/2" and fp[7] == "1/2" and fp[8] == "25 [20, 30]"
    assert fp[10] == "25.00x"                                                   # 0.5 s / 20 ms
    assert by_solver["lp-bound"][4] == "bound 95.00" and by_solver["lp-bound"][6] == "-"
    assert by_solver["cbba"][4] == "-" and by_solver["cbba"][10] == "-"        # no answer, no speed-up


def test_the_optimum_line_names_every_solver_that_proved_it(report):
    assert "Optimum of the whole team: **100.00 J** (proved by brute-force, milp)." in section(report, "tiny")
    assert "Warning" not in section(report, "tiny")


def test_failures_and_skips_are_listed(report):
    sec = section(report, "tiny")
    assert "- `cbba` seed 0 failed: RuntimeError: boom" in sec
    assert "- `coalition-br` skipped: more than 62 sensors" in sec


def test_an_instance_without_a_proven_optimum_says_so(report):
    sec = section(report, "other")
    assert "No optimum of the whole team was proved. Best plan: **48.00 J** (`milp`)" in sec
    assert "Optimum of" not in sec


def test_disagreeing_exact_solvers_are_flagged(report):
    sec = section(report, "split")
    assert "Optimum of the whole team: **100.00 J** (proved by milp)." in sec
    assert "exact solvers disagree by 0.5 J" in sec


def test_header_of_the_report(report):
    assert report.startswith("# mes-bench run report\n")
    assert "Command: `mes-bench run tiny.json`" in report
    assert "`milp` was added to the selection as the exact reference" in report
    assert "Seeds: 0, 1 (deterministic solvers run once); time limit per cell: 60 s" in report
    assert "segment planner: `turn-line`" in report and "Versions: numpy 2.0, cvxpy 1.6." in report
    assert "measured in parallel" not in report and "reused from an earlier" not in report
    # instance sections in name order
    heads = re.findall(r"^## (\S+)$", report, flags=re.M)
    assert heads == ["hard", "other", "part", "split", "tiny"]
    assert "built in 250.0 ms" in section(report, "tiny")


def test_partitioned_and_whole_team_results_are_told_apart(report):
    sec = section(report, "part")
    assert "Optimum of the whole team: **100.00 J** (proved by branch-price)." in sec
    assert "Best plan within the partition: **110.00 J**" in sec and "it is not the team's optimum" in sec
    assert "Price of partitioning: the partition's best plan is 9.09% (Delta) from the team's optimum (+10.00 J)." in sec
    assert "Whole team:" in sec and "Within the partition (each group solved alone):" in sec
    # each table's speed-up is against its own strongest exact method
    assert "speed-up vs `branch-price`" in sec and "speed-up vs `milp`" in sec


def test_without_a_team_optimum_the_price_is_a_bound(report):
    sec = section(report, "hard")
    assert "No optimum of the whole team was proved. Best plan: **105.00 J** (`branch-price`); best proven bound: 98.00 J" in sec
    assert "within 6.67% of the optimum" in sec
    assert "Price of partitioning: at most 10.91% (Delta against the whole team's best proven bound)." in sec
    assert "Optimum of" not in sec


# -- figures of instances whose names safe_name would merge ---------------------------------------


def test_figures_of_instances_named_alike_never_overwrite_each_other(tmp_path, monkeypatch):
    from mes_bench.generate import generate_instance
    from mes_bench.plotting import maps, profiles

    # the drawing itself is tested in tests/plotting; here each figure file records what it shows
    def fake_map(instance, tours, path, title="", **kw):
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_bytes(b"\x89PNG" + instance.name.encode())
        return path

    def fake_profile(curves, path, **kw):
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_bytes(b"\x89PNG" + path.name.encode())
        return path

    monkeypatch.setattr(maps, "tour_figure", fake_map)
    monkeypatch.setattr(profiles, "profile_figure", fake_profile)

    names = ["x/evil", "x_evil", "x?evil"]
    instances = {n: generate_instance(2, 3, 2, seed=k, name=n) for k, n in enumerate(names)}
    rows = []
    for n, inst in instances.items():
        routes = json.dumps({inst.robot_ids[0]: inst.sensor_ids[:2], inst.robot_ids[1]: inst.sensor_ids[2:]})
        rows.append(row(n, "milp", "exact", "optimal", 100.0, gap=0.0, routes=routes))
    record = {"time_limit_s": 60.0, "planner": "turn-line", "energy_engine": "analytic", "figures": True,
              "instances": {n: {"instance": inst.model_dump(mode="json", exclude_none=True), "partition": None,
                                "drawn": {"solver": "milp", "energy_j": 100.0, "what": "optimal tours", "tours": {}}}
                            for n, inst in instances.items()}}
    text = render_report(pd.DataFrame(rows, columns=RESULT_COLUMNS), tmp_path, record).read_text(encoding="utf-8")
    figs = {n: re.findall(r"!\[" + re.escape(n) + r": tours\]\((figures/[^)]+)\)", text) for n in names}
    assert all(len(f) == 1 for f in figs.values())
    paths = {f[0] for f in figs.values()}
    assert len(paths) == len(names)
    for n, f in figs.items():  # every map file holds its own instance: none was overwritten
        assert (tmp_path / f[0]).read_bytes() == b"\x89PNG" + n.encode()
    # three instances: the section across instances and its two profiles, in files of their own
    assert "## Across instances" in text
    assert (tmp_path / "figures" / "profile_time.png").exists() and (tmp_path / "figures" / "profile_gap.png").exists()
    assert not paths & {"figures/profile_time.png", "figures/profile_gap.png"}
