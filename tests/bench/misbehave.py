"""Solvers that misbehave, for the reliability tests (not a test module).

Kept in a module that imports little: a worker process imports it to register them, and
that import counts against the cell's clock.
"""

from __future__ import annotations

import os
import signal
import time

import numpy as np

from mes_bench.registry import register
from mes_bench.solving.base import SolverBase
from mes_bench.solving.contract import make_solution

MiB = 1024 ** 2


class _Oracle(SolverBase):
    kind = "heuristic"
    deterministic = True
    needs_table = False
    defaults = {}

    def memory_bytes(self, sizes, *, table=False):
        return 0


class Segfault(_Oracle):
    """Dies of a segmentation fault."""

    name = "test-segfault"

    def solve(self, problem, *, seed, budget):
        os.kill(os.getpid(), signal.SIGSEGV)


class Sleeper(_Oracle):
    """Ignores its time limit."""

    name = "test-sleeper"

    def solve(self, problem, *, seed, budget):
        time.sleep(120)


class Hog(_Oracle):
    """Claims to need nothing, then holds 640 MiB."""

    name = "test-hog"

    def solve(self, problem, *, seed, budget):
        held = np.ones(640 * MiB // 8)
        time.sleep(120)
        return make_solution(self, problem, "no_solution", None, info={"held": float(held[0])})


for _cls in (Segfault, Sleeper, Hog):
    register(_cls)
