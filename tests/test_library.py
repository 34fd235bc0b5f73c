"""The benchmark library: a deterministic build, and references that only improve and verify."""

from __future__ import annotations

import json
import math
from pathlib import Path

import pytest

from mes_bench.families import FAMILIES
from mes_bench.instance import find_instance_files, load_instance
from mes_bench.library import SPEC, Entry, build, reference_cases, update_references
from mes_bench.paths import make_planner
from mes_bench.verify import read_plan, read_references, verify_plan

#: the module's fixture runs the references' update (about 27 s): the whole module is slow
pytestmark = pytest.mark.slow

TINY = (Entry("uniform", 8, 3), Entry("ring", 9, 3), Entry("long", 10))
SOLVERS = ("milp", "branch-price", "greedy")


def test_the_library_spec_has_forty_instances_of_every_family_and_size():
    names = [e.instance().name for e in SPEC]
    assert len(names) == len(set(names)) >= 40
    assert {e.family for e in SPEC} == set(FAMILIES) and len(FAMILIES) >= 7
    sizes = [e.n_sensors for e in SPEC]
    assert min(sizes) <= 24 and any(40 <= m <= 120 for m in sizes) and any(160 <= m <= 250 for m in sizes)
    assert any(m >= 500 for m in sizes)


def test_build_is_deterministic_and_every_file_validates(tmp_path):
    spec = SPEC[:6]
    a = build(tmp_path / "a", spec)
    b = build(tmp_path / "b", spec)
    assert [p.read_bytes() for p in a] == [p.read_bytes() for p in b]
    assert sorted(find_instance_files([tmp_path / "a"])) == sorted(a)  # README and nothing else beside them
    for p in a:
        load_instance(p)
    assert "## Families" in (tmp_path / "a" / "README.md").read_text()


@pytest.fixture(scope="module")
def library(tmp_path_factory):
    lib = tmp_path_factory.mktemp("lib")
    build(lib, TINY)
    update_references(lib, time_limit_s=30.0, solvers=SOLVERS, progress=False, planner="turn-line")
    return lib


def test_small_instances_get_proven_references_whose_plans_verify_at_the_stored_energy(library):
    refs = read_references(library / "references.csv")
    assert set(refs) == {e.instance().name for e in TINY}
    for name, row in refs.items():
        assert row["status"] == "proven" and float(row["proven_gap"]) <= 1e-6
        assert row["lower_bound_j"] <= row["best_known_j"] * (1 + 1e-9)
        inst = load_instance(library / f"{name}.json")
        plan = library / "plans" / f"{name}.plan.json"
        verdict = verify_plan(inst, read_plan(plan), make_planner("turn-line", inst))
        assert verdict.feasible and verdict.energy_j == pytest.approx(row["best_known_j"], rel=1e-9)
    # the plans beside the instances are not taken for instances
    assert all(not p.name.endswith(".plan.json") for p in find_instance_files([library]))


def test_an_update_keeps_a_better_plan_and_never_lowers_a_bound(library, tmp_path, monkeypatch):
    import pandas as pd

    import mes_bench.bench.runner as runner

    lib = tmp_path / "lib"
    (lib / "plans").mkdir(parents=True)
    for p in library.glob("*.json"):
        (lib / p.name).write_bytes(p.read_bytes())
    for p in (library / "plans").glob("*.plan.json"):
        (lib / "plans" / p.name).write_bytes(p.read_bytes())
    (lib / "references.csv").write_bytes((library / "references.csv").read_bytes())
    before = read_references(lib / "references.csv")
    # a later run that finds only worse plans and weaker bounds (greedy's rows, with lower bounds)
    earlier = pd.read_csv(next((library / ".runs").glob("*/results.csv")))
    worse = earlier[earlier["solver"] == "greedy"].copy()
    assert len(worse) == len(TINY)
    worse["kind"], worse["status"] = "exact", "time_limit"
    worse["lower_bound_j"] = worse["energy_j"] * 0.5

    def fake_run(paths, config, out_dir, **kw):
        return runner.RunResult(out_dir, worse, False, 0)

    monkeypatch.setattr(runner, "run", fake_run)
    update_references(lib, time_limit_s=30.0, solvers=("greedy",), progress=False, planner="turn-line")
    after = read_references(lib / "references.csv")
    for name in before:
        assert after[name]["best_known_j"] == pytest.approx(before[name]["best_known_j"], rel=1e-12)
        assert after[name]["lower_bound_j"] == before[name]["lower_bound_j"]
        assert after[name]["status"] == "proven"
        g = worse[worse["instance"] == name]
        assert float(g["energy_j"].iloc[0]) >= before[name]["best_known_j"] * (1 - 1e-12)  # it was worse


def test_a_stored_plan_that_no_longer_verifies_is_dropped_with_a_warning(library, tmp_path):
    lib = tmp_path / "lib"
    (lib / "plans").mkdir(parents=True)
    e = TINY[0]
    name = e.instance().name
    (lib / f"{name}.json").write_bytes((library / f"{name}.json").read_bytes())
    plan = json.loads((library / "plans" / f"{name}.plan.json").read_text())
    first = next(r for r, route in plan["routes"].items() if route)
    plan["routes"][first] = plan["routes"][first][1:]  # a sensor left out
    (lib / "plans" / f"{name}.plan.json").write_text(json.dumps(plan))
    with pytest.warns(UserWarning, match="no longer verifies"):
        rows = update_references(lib, time_limit_s=30.0, solvers=("greedy",), progress=False, planner="turn-line")
    (row,) = rows
    # the run's plans replace it (milp is added as the exact reference where no exact solver is chosen)
    best = read_references(library / "references.csv")[name]["best_known_j"]
    assert row["plan_solver"] in ("milp", "greedy") and row["best_known_j"] == pytest.approx(best, rel=1e-9)
    stored = read_plan(lib / "plans" / f"{name}.plan.json")
    assert stored != plan["routes"] and math.isfinite(row["best_known_j"])


LIB = __import__("pathlib").Path(__file__).resolve().parents[1] / "instances" / "lib"


def test_the_committed_library_is_the_spec_and_its_references_hold():
    """Every committed instance validates and is the spec's (the build is reproducible); every
    instance of at most 40 sensors has a proven optimum; every reference plan verifies, freshly
    planned, at its stored energy, and no bound is above its plan."""
    files = sorted(find_instance_files([LIB]))
    assert len(files) == len(SPEC)
    for e in SPEC:
        inst = e.instance()
        assert (LIB / f"{inst.name}.json").read_text() == inst.to_json()
    refs = read_references(LIB / "references.csv")
    assert set(refs) == {e.instance().name for e in SPEC}
    for name, row in refs.items():
        inst = load_instance(LIB / f"{name}.json")
        if inst.n_sensors <= 40:
            assert row["status"] == "proven", name
        if not math.isfinite(row["best_known_j"]):
            continue
        verdict = verify_plan(inst, read_plan(LIB / "plans" / f"{name}.plan.json"), make_planner("continuous", inst))
        assert verdict.feasible, name
        assert verdict.energy_j == pytest.approx(row["best_known_j"], rel=1e-9), name
        if math.isfinite(row["lower_bound_j"]):
            assert row["lower_bound_j"] <= row["best_known_j"] * (1 + 1e-9), name


def test_the_library_report_reads_the_run_and_the_targets(library, tmp_path):
    """``mes-bench references report``: one row per instance with the run's own figures."""
    import pandas as pd

    from mes_bench.cli import main
    from mes_bench.report.library import gap_target, incumbent_at, library_rows

    run = library / ".runs" / "limit_30s"
    out = tmp_path / "report"
    assert main(["references", "report", str(library), "--time-limit", "30", "--out", str(out)]) == 0
    text = (out / "report.md").read_text()
    assert (out / "figures" / "proven_gap.png").stat().st_size > 0
    refs = read_references(library / "references.csv")
    res = pd.read_csv(run / "results.csv")
    bp = res[res["solver"] == "branch-price"]
    rows = library_rows(bp, refs)
    assert sorted(r["instance"] for r in rows) == sorted(bp["instance"]) and len(rows) == len(TINY)
    for r in rows:
        row = bp[bp["instance"] == r["instance"]].iloc[0]
        assert r["energy_j"] == row["energy_j"] and f"| {r['instance']} |" in text
        assert f"{row['energy_j']:.2f}" in text
        assert r["status"] == "optimal" and r["meets_gap"] and r["how"] in ("tree", "enumeration")
    assert f"1-120 sensors proven optimal: {len(rows)} of {len(rows)}" in text
    # the pieces: targets by size, the incumbent read off a gap trace
    assert gap_target(24) == 0.0 and gap_target(200) == 0.005 and gap_target(1000) == 0.02
    assert gap_target(5000) is None
    trace = [[0.5, 120.0, 90.0], [4.0, 110.0, 95.0], [12.0, 100.0, 99.0]]
    assert incumbent_at(trace, 10.0) == 110.0 and incumbent_at(trace, 0.1) is None
    # no such run, or a file as the output folder: exit 2, nothing written
    assert main(["references", "report", str(library), "--time-limit", "7", "--out", str(tmp_path / "x")]) == 2
    assert not (tmp_path / "x").exists()
    blocker = tmp_path / "file"
    blocker.write_text("keep")
    assert main(["references", "report", str(library), "--time-limit", "30", "--out", str(blocker)]) == 2
    assert blocker.read_text() == "keep"


def test_reference_cases_filter_the_committed_library_by_size_and_family():
    lib = Path(__file__).resolve().parents[1] / "instances" / "lib"
    large = reference_cases(lib, min_sensors=160, max_sensors=250)
    assert len(large) == sum(160 <= e.n_sensors <= 250 for e in SPEC)
    assert all(160 <= inst.n_sensors <= 250 and ref["best_known_j"] > 0 for _, inst, ref in large)
    assert [p.name for p, _, _ in large] == sorted(p.name for p, _, _ in large)
    ring = reference_cases(lib, families=("ring",))
    assert {inst.name.split("_")[0] for _, inst, _ in ring} == {"ring"}
    assert len(ring) == sum(e.family == "ring" for e in SPEC)
