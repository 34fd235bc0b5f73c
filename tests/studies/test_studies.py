"""The reproduction, scale and benchmark reports on tiny runs: structure and files."""

from __future__ import annotations

import json

import pandas as pd
import pytest

from mes_bench.cli import main
from tests.helpers import PAPER

PNG = b"\x89PNG\r\n\x1a\n"


def png_ok(path) -> bool:
    return path.exists() and path.read_bytes()[:8] == PNG and path.stat().st_size > 5000


@pytest.mark.slow
def test_reproduce_tiny_run(tmp_path):
    out = tmp_path / "paper"
    assert main(["reproduce", "--out", str(out), "--seeds", "2", "--instances", str(PAPER), "--quiet"]) == 0
    text = (out / "report.md").read_text()
    for heading in ("# Reproducing the seed paper", "## The paper's claims, checked", "## case1:", "## case2:",
                    "## Figures"):
        assert heading in text
    assert "commit `" in text and "Seeds 0..1" in text
    for claim in ("Best response never reaches an acceptable action", "settle within 20 iterations",
                  "JSFP needs more iterations", "GFP 0.05, FP and BR fail", "ten times faster"):
        assert claim in text
    # a verdict per reading: BR under 4 utilities, the FP claim under 4 x 2 priors, the two JSFP
    # claims under 4 x 2 priors x 2 averaging starts, and the speed claim once per case
    verdicts = text.count("| **reproduced** |") + text.count("| not reproduced |") + text.count("| cannot be judged |")
    assert verdicts == 4 + 4 * 2 + 2 * (4 * 2 * 2) + 2
    assert text.count("Reproduced under ") == 5
    for reading in ("prior uniform", "prior random-play", "t0 0", "t0 1"):
        assert reading in text
    assert "| best acceptable (enumeration) |" in text and "493.2" in text and "660.7 J, 25.30%" in text
    # Figs. 4-5 draw a plan: an acceptable run (the first reading and seed with one), named in the caption
    for n in (4, 5):
        caption = next(x for x in text.splitlines() if x.startswith(f"Fig. {n}, trajectories"))
        assert "the first run with an acceptable plan" in caption and "seed " in caption
    for fig in ("fig1_groups", "fig1_groups_component", "fig2_case1_cost", "fig3_case2_cost", "fig4_case1_fp",
                "fig5_case2_jsfp"):
        assert png_ok(out / "figures" / f"{fig}.png") and f"figures/{fig}.png" in text
    df = pd.read_csv(out / "results.csv")
    assert set(df["instance"]) == {"case1", "case2"}
    assert {"paper", "paper-gated", "paper-global", "marginal"} <= set(df["utility"])
    fp = df.loc[df["solver"] == "fictitious-play"]
    assert (fp.groupby(["instance", "utility", "variant"]).size() == 2).all()  # two seeds per reading
    assert set(fp["variant"]) == {"prior uniform", "prior random-play"}


def test_reproduce_needs_both_cases(tmp_path, capsys):
    folder = tmp_path / "only1"
    folder.mkdir()
    (folder / "case1.json").write_text((PAPER / "case1.json").read_text())
    assert main(["reproduce", "--out", str(tmp_path / "o"), "--instances", str(folder), "--quiet"]) == 2
    assert "case2" in capsys.readouterr().err


@pytest.mark.slow
def test_scale_tiny_run(tmp_path):
    out = tmp_path / "scale"
    assert main(["scale", "--out", str(out), "--sizes", "4,5", "--large-sizes", "8", "--large-m-max", "3,4",
                 "--large-time-limit", "20", "--seeds", "1", "--quiet"]) == 0
    text = (out / "report.md").read_text()
    assert "## Where the speed-up over each exact model crosses 1x and 10x" in text
    assert "## m_max = 2" in text and "## m_max = 3" in text and "## m_max = 4" in text
    assert "### Where the speed-up over `branch-price` crosses 1x and 10x" in text and "**Oracle sizes**" in text
    assert png_ok(out / "figures" / "scale.png") and png_ok(out / "figures" / "reference.png")
    df = pd.read_csv(out / "results.csv")
    assert {"milp", "milp-full", "coalition-br"} <= set(df["solver"])
    table = df[df["n_sensors"] <= 5]
    assert table.loc[table["solver"] == "milp", "status"].eq("optimal").all()
    oracle = df[df["n_sensors"] == 8]
    assert set(oracle["m_max"]) == {3, 4} and set(oracle["n_robots"]) == {4, 3}  # ceil(M / (m_max - 1))
    assert oracle.loc[oracle["solver"] == "milp", "status"].eq("skipped").all()


def test_bench_report(tmp_path, capsys):
    bench = {"machine_info": {"python_version": "3.11", "cpu": {"brand_raw": "CPU"}},
             "commit_info": {"id": "abc", "dirty": False}, "datetime": "now",
             "benchmarks": [
                 {"name": "test_a", "group": "g1", "stats": {"median": 0.002, "iqr": 0.0001, "min": 0.0019, "rounds": 5},
                  "extra_info": {"delta": 0.01}},
                 {"name": "test_b", "group": "g1", "stats": {"median": 0.0005, "iqr": 0.0, "min": 0.0004, "rounds": 9},
                  "extra_info": {}}]}
    path = tmp_path / "b.json"
    path.write_text(json.dumps(bench))
    assert main(["bench-report", str(path)]) == 0
    out = capsys.readouterr().out
    assert "## g1" in out and out.index("`test_b`") < out.index("`test_a`")
    # extra keys as columns, a gap's header naming which gap it is
    assert "| benchmark | time | IQR | min | rounds | Delta to opt. |" in out and "| 5 | 0.01 |" in out
    # the header states the commands that write and render such a file (the reports' README test reads them)
    assert f"`pytest benchmarks --benchmark-only --benchmark-json={path}`" in out
    assert main(["bench-report", str(path), "--out", str(tmp_path / "b.md")]) == 0
    assert f"`mes-bench bench-report {path} --out {tmp_path / 'b.md'}`" in (tmp_path / "b.md").read_text()
    (tmp_path / "bad.json").write_text('{"no": 1}')
    assert main(["bench-report", str(tmp_path / "bad.json")]) == 2


def test_bench_report_headlines_the_solvers_own_time_and_groups_every_benchmark(tmp_path, capsys):
    """A one-round benchmark that times a process and records the solver's ``wall_s`` is ranked and shown
    by that time, the process's in its own column; a benchmark without a group gets its file and test."""
    bench = {"machine_info": {}, "commit_info": {"id": "abc"}, "datetime": "now", "benchmarks": [
        {"name": "test_p[x]", "fullname": "benchmarks/test_bench_limits.py::test_p[x]",
         "stats": {"median": 4.8, "iqr": 0.0, "min": 4.8, "rounds": 1}, "extra_info": {"wall_s": 2.1, "status": "ok"}},
        {"name": "test_p[y]", "fullname": "benchmarks/test_bench_limits.py::test_p[y]",
         "stats": {"median": 3.0, "iqr": 0.0, "min": 3.0, "rounds": 1}, "extra_info": {"wall_s": 2.5, "status": "ok"}},
        {"name": "test_q", "fullname": "benchmarks/test_bench_x.py::test_q", "group": None,
         "stats": {"median": 0.1, "iqr": 0.0, "min": 0.1, "rounds": 7}, "extra_info": {"wall_s": 9.0}}]}
    path = tmp_path / "b.json"
    path.write_text(json.dumps(bench))
    assert main(["bench-report", str(path), "--written-by", "pytest benchmarks/test_bench_limits.py"]) == 0
    out = capsys.readouterr().out
    assert "written by `pytest benchmarks/test_bench_limits.py`" in out
    assert "## limits: test_p" in out and "## x: test_q" in out
    assert "| `test_p[x]` | 2.10 s | 4.80 s |" in out and out.index("test_p[x]") < out.index("test_p[y]")
    assert "| `test_q` | 100.0 ms |" in out  # many rounds: pytest-benchmark's median, not one round's wall_s


def test_bench_report_merges_files_a_later_run_replacing_an_earlier_one(tmp_path, capsys):
    """Two files: a benchmark the second ran again shows the second's numbers and names its file; one it
    did not run keeps the first's; a new one is added; the header names both files and commits."""
    def bench(commit, rows):
        return {"machine_info": {"python_version": "3.11"}, "commit_info": {"id": commit}, "datetime": commit,
                "benchmarks": [{"name": n, "fullname": f"benchmarks/test_bench_x.py::{n}", "group": g,
                                "stats": {"median": t, "iqr": 0.0, "min": t, "rounds": 3},
                                "extra_info": {"delta": d}} for n, g, t, d in rows]}
    old = bench("aaaa", [("test_a", "g1", 0.002, 0.05), ("test_b", "g2", 0.004, 0.1)])
    new = bench("bbbb", [("test_a", "g1", 0.001, 0.01), ("test_c", "g3", 0.003, 0.0)])
    (tmp_path / "old.json").write_text(json.dumps(old))
    (tmp_path / "new.json").write_text(json.dumps(new))
    assert main(["bench-report", str(tmp_path / "old.json"), str(tmp_path / "new.json")]) == 0
    out = capsys.readouterr().out
    assert "1. `" in out and "commit `aaaa`" in out and "2. `" in out and "commit `bbbb`" in out
    g1 = out[out.index("## g1"):out.index("## g2")]
    assert "| `test_a` | 1.0 ms |" in g1 and "| 0.01 |" in g1 and "file 2" in g1 and "0.05" not in g1
    g2 = out[out.index("## g2"):out.index("## g3")]
    assert "| `test_b` |" in g2 and "file 1" in g2
    assert "## g3" in out and "| `test_c` |" in out
    # --written-by once per file, or a clear error
    assert main(["bench-report", str(tmp_path / "old.json"), str(tmp_path / "new.json"), "--written-by", "x"]) == 2
    assert "once per file" in capsys.readouterr().err
