"""Stopping criteria: the statuses of StoppingRule and the arithmetic of Deadline."""

from __future__ import annotations

import math
import time

import pytest

from mes_bench.solving.stop import Deadline, StoppingRule


def expired() -> Deadline:
    """A one-second budget that started ten seconds ago."""
    return Deadline(1.0, start=time.perf_counter() - 10.0)


def run(rule: StoppingRule, changes: list[bool]) -> list[str | None]:
    """Feed ``changes`` as iterations 1, 2, ...; return what the rule said after each."""
    return [rule.update(t, c) for t, c in enumerate(changes, start=1)]


def test_patience_counts_unchanged_iterations_and_resets_on_a_change():
    rule = StoppingRule(max_iter=100, patience=3)
    # unchanged counts: 0, 1, 2, 0 (reset), 1, 2, 3 -> stop at t = 7
    said = run(rule, [True, False, False, True, False, False, False])
    assert said == [None] * 6 + ["converged"]
    assert rule.unchanged == 3


def test_patience_one_stops_at_the_first_unchanged_iteration():
    assert run(StoppingRule(max_iter=10, patience=1), [True, True, False]) == [None, None, "converged"]


def test_settle_delays_convergence_until_its_iteration():
    rule = StoppingRule(max_iter=100, patience=2, settle=5)
    # patience is met from t = 2 on, but convergence may only be declared from t = 5
    assert run(rule, [False] * 5) == [None, None, None, None, "converged"]


def test_equilibrium_vetoes_convergence():
    calls = []

    def not_yet():
        calls.append(1)
        return False

    rule = StoppingRule(max_iter=6, patience=2, equilibrium=not_yet)
    assert run(rule, [False] * 6) == [None] * 5 + ["max_iter"]
    assert calls  # it was consulted

    state = {"eq": False}
    rule = StoppingRule(max_iter=100, patience=2, equilibrium=lambda: state["eq"])
    assert run(rule, [False, False, False]) == [None, None, None]
    state["eq"] = True
    assert rule.update(4, False) == "converged"


def test_no_patience_never_converges():
    assert run(StoppingRule(max_iter=4), [False] * 4) == [None, None, None, "max_iter"]


def test_max_iter_is_reported_before_an_expired_deadline():
    rule = StoppingRule(max_iter=3, deadline=expired())
    assert rule.update(3, True) == "max_iter"


def test_an_expired_deadline_stops_with_time_limit():
    rule = StoppingRule(max_iter=100, patience=5, deadline=expired())
    assert rule.update(1, True) == "time_limit"


def test_convergence_at_the_last_iteration_is_convergence():
    # at t = 3 both the patience (2 unchanged) and the cap (3) are met: converged wins
    rule = StoppingRule(max_iter=3, patience=2)
    assert run(rule, [True, False, False]) == [None, None, "converged"]


def test_a_live_deadline_does_not_stop():
    rule = StoppingRule(max_iter=100, deadline=Deadline(3600.0))
    assert run(rule, [True] * 5) == [None] * 5


def test_deadline_remaining_and_elapsed():
    t0 = time.perf_counter() - 3.0
    d = Deadline(10.0, start=t0)
    assert 3.0 <= d.elapsed() < 3.0 + 5.0
    assert 10.0 - 3.0 - 5.0 < d.remaining() <= 10.0 - 3.0
    assert not d.expired()


def test_deadline_remaining_is_never_negative():
    d = expired()
    assert d.expired()
    assert d.remaining() == 0.0


def test_unlimited_deadline():
    d = Deadline(None, start=time.perf_counter() - 1e6)
    assert d.remaining() == math.inf
    assert not d.expired()


def test_deadline_starts_now_by_default():
    before = time.perf_counter()
    d = Deadline(5.0)
    after = time.perf_counter()
    assert before <= d.start <= after
    assert d.remaining() == pytest.approx(5.0, abs=1.0)
