"""Exact methods end to end (segments and tables included), each case in its own process.

The issue's targets (2 cores): on ``r10x20_m3`` branch-price proves milp's optimum at least 5x
faster than milp's table build plus solve, both from a cold start; 20 x 40 (m_max 4) proven
optimal within 2 minutes; big_50x200 (m_max 5, no partition) a proven gap of 1% or less in 10
minutes; 10 x 40 (m_max 8) the gap reached in 10 minutes; peak memory under 4 GB in each. Each
case runs ``scripts/exact_at_scale.py`` in a fresh process (cold oracle, no table cache) and
records its JSON line in ``extra_info``::

    pytest benchmarks/test_bench_exact.py --benchmark-only --benchmark-json=BENCH.json
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
SCRIPT = REPO / "scripts" / "exact_at_scale.py"

CASES = {
    "r10x20_m3 milp": (["instances/random/r10x20_m3.json", "--solver", "milp"], 600),
    "r10x20_m3 branch-price": (["instances/random/r10x20_m3.json", "--solver", "branch-price"], 600),
    "20x40_m4 branch-price": (["--generate", "20,40,4,9", "--solver", "branch-price"], 120),
    "10x40_m8 branch-price": (["--generate", "10,40,8,3", "--solver", "branch-price"], 600),
    "big_50x200 branch-price": (["instances/large/big_50x200.json", "--solver", "branch-price"], 600),
}


#: The library's targets for branch-price (issue: every instance of at most 120 sensors proven
#: within 10 minutes; at most 250 sensors within 0.5%; 500-1,000 within 2%; after 10 s a plan
#: within 1% of the best-known value on every large instance). Each case: (file, limit, the
#: largest proven gap the target allows, or None when the target is on the plan's energy).
LIBRARY = {
    **{f"lib {name} 600 s": (f"instances/lib/{name}.json", 600, 0.0) for name in (
        "depot_27x80_m4_s1", "long_14x80_m8_s1", "clustered_27x80_m4_s1", "tight_30x120_m4_s1",
        "heavy_40x120_m4_s1")},
    **{f"lib {name} 600 s": (f"instances/lib/{name}.json", 600, 0.005) for name in (
        "ring_67x200_m4_s1", "clustered_67x200_m4_s1", "depot_67x200_m4_s1", "long_34x200_m8_s1")},
    **{f"lib {name} 600 s": (f"instances/lib/{name}.json", 600, 0.02) for name in (
        "uniform_167x500_m4_s1", "clustered_334x1000_m4_s1")},
    **{f"lib {name} 10 s": (f"instances/lib/{name}.json", 10, None) for name in (
        "ring_67x200_m4_s1", "clustered_67x200_m4_s1", "tight_50x200_m4_s1", "long_34x200_m8_s1",
        "uniform_167x500_m4_s1")},
}


def _run(args, limit):
    cmd = [sys.executable, str(SCRIPT), *args, "--time-limit", str(limit)]
    out = subprocess.run(cmd, capture_output=True, text=True, cwd=REPO, timeout=limit * 2 + 300)
    if out.returncode != 0:
        raise RuntimeError(out.stderr[-2000:])
    return json.loads(out.stdout.strip().splitlines()[-1])


@pytest.mark.benchmark(group="exact at scale")
@pytest.mark.parametrize("case", list(CASES))
def test_exact_end_to_end(benchmark, case):
    args, limit = CASES[case]
    result = benchmark.pedantic(lambda: _run(args, limit), rounds=1, iterations=1)
    benchmark.extra_info.update({k: v for k, v in result.items() if k != "info"})
    benchmark.extra_info.update({f"info_{k}": v for k, v in result["info"].items()
                                 if isinstance(v, (int, float, str)) or v is None})
    assert result["peak_rss_mb"] < 4096, "peak memory above 4 GB"
    assert result["status"] in ("optimal", "time_limit")


@pytest.mark.benchmark(group="library targets")
@pytest.mark.parametrize("case", list(LIBRARY))
def test_library_targets(benchmark, case):
    """branch-price on the library against the issue's targets; ``meets_target`` says whether it held."""
    from mes_bench.verify import read_references

    path, limit, max_gap = LIBRARY[case]
    result = benchmark.pedantic(lambda: _run([path, "--solver", "branch-price"], limit), rounds=1, iterations=1)
    ref = read_references(REPO / "instances" / "lib" / "references.csv")[Path(path).stem]
    best = float(ref["best_known_j"])
    above = result["energy_j"] / best - 1
    meets = (result["proven_gap"] is not None and result["proven_gap"] <= max_gap + 1e-12) if max_gap is not None \
        else above <= 0.01
    benchmark.extra_info.update({k: v for k, v in result.items() if k != "info"})
    benchmark.extra_info.update({"best_known_j": best, "above_best_known": above, "target_gap": max_gap,
                                 "meets_target": meets})
    for key in ("stopped_by", "enumeration", "nodes", "label_limit_hits", "start_energy_j"):
        benchmark.extra_info[f"info_{key}"] = result["info"].get(key)
    assert result["peak_rss_mb"] < 4096, "peak memory above 4 GB"
    assert result["status"] in ("optimal", "time_limit")
    assert not str(result["info"].get("stopped_by") or "").startswith("label limit"), "ended on the label limit"
