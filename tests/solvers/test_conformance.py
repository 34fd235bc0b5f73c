"""The conformance kit (:func:`mes_bench.testing.check_solver`) over every registered solver."""

from __future__ import annotations

import pytest

from mes_bench.registry import solver_names
from mes_bench.testing import check_solver


@pytest.mark.slow
@pytest.mark.parametrize("name", solver_names())
def test_every_registered_solver_conforms(name):
    check_solver(name)
