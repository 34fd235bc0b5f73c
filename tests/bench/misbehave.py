"""Solvers that misbehave, for the reliability tests (not a test module).

Never registered at import (a test running every registered solver in its own process
would die with them): the ``misbehaving`` fixture of ``tests/test_reliability.py`` registers
them for one test, and a worker process registers them from the runner's message.
"""

from __future__ import annotations

import os
import signal
import time

import numpy as np

from mes_bench.solving.base import SolverBase
from mes_bench.solving.contract import make_solution

MiB = 1024 ** 2
#: what :class:`Hog` holds
HOG_BYTES = 256 * MiB


class _Oracle(SolverBase):
    kind = "heuristic"
    deterministic = True
    in_default_run = False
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
    """Claims to need nothing, then holds :data:`HOG_BYTES`."""

    name = "test-hog"

    def solve(self, problem, *, seed, budget):
        held = np.ones(HOG_BYTES // 8)
        time.sleep(120)
        return make_solution(self, problem, "no_solution", None, info={"held": float(held[0])})


SOLVERS = (Segfault, Sleeper, Hog)
