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
