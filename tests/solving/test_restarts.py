"""Restarts: best_of_runs keeps the best run by ``better``; plan_better orders plans."""

from __future__ import annotations

import time

import pytest

from mes_bench.solving.restarts import best_of_runs, plan_better
from mes_bench.solving.stop import Deadline


@pytest.mark.parametrize("new, old, expected", [
    ((True, 100.0), (False, 1.0), True),     # acceptable beats unacceptable, whatever the energy
    ((False, 1.0), (True, 100.0), False),
    ((True, 9.0), (True, 10.0), True),       # then less energy
    ((True, 10.0), (True, 9.0), False),
    ((True, 10.0), (True, 10.0), False),     # strictly: a tie keeps the old plan
    ((False, 9.0), (False, 10.0), True),
    ((False, 10.0), (False, 10.0), False),
])
def test_plan_better_order(new, old, expected):
    assert plan_better(*new, *old) is expected


def test_best_of_runs_keeps_the_best_by_better_and_returns_every_run():
    values = [5, 3, 8, 3, 1, 9]
    calls = []

    def one(k):
        calls.append(k)
        return values[k]

    best, runs = best_of_runs(len(values), one, lambda new, old: new < old)
    assert best == 1 and runs == values and calls == list(range(len(values)))
    # ``better`` decides, not ``<``: here larger is better
    best, _ = best_of_runs(len(values), lambda k: values[k], lambda new, old: new > old)
    assert best == 9


def test_best_of_runs_keeps_the_first_of_equal_runs():
    runs = [("a", 2), ("b", 1), ("c", 1)]
    best, _ = best_of_runs(3, lambda k: runs[k], lambda new, old: new[1] < old[1])
    assert best == ("b", 1)


def test_best_of_runs_with_plan_better():
    plans = [(False, 3.0), (True, 12.0), (True, 11.0), (False, 2.0)]
    best, _ = best_of_runs(4, lambda k: plans[k], lambda new, old: plan_better(*new, *old))
    assert best == (True, 11.0)


class CountingDeadline(Deadline):
    """Expires once ``after`` runs have finished (a clock that the test controls)."""

    def __init__(self, after: int):
        super().__init__(60.0)
        self.after, self.finished = after, 0

    def expired(self) -> bool:
        return self.finished >= self.after


def test_best_of_runs_stops_after_the_deadline():
    deadline = CountingDeadline(after=2)

    def one(k):
        deadline.finished += 1
        return k

    best, runs = best_of_runs(10, one, lambda new, old: new > old, deadline=deadline)
    assert runs == [0, 1] and best == 1


def test_best_of_runs_makes_one_run_even_when_the_deadline_has_expired():
    gone = Deadline(1.0, start=time.perf_counter() - 10.0)
    best, runs = best_of_runs(10, lambda k: k + 100, lambda new, old: True, deadline=gone)
    assert runs == [100] and best == 100


@pytest.mark.parametrize("n_runs", [0, -2])
def test_best_of_runs_makes_at_least_one_run(n_runs):
    best, runs = best_of_runs(n_runs, lambda k: "only", lambda new, old: True)
    assert runs == ["only"] and best == "only"


def test_then_replaces_the_runs_left_and_its_run_counts():
    values = [5.0, 4.0, 3.0, 2.0, 1.0]
    seen = []

    def then(runs, seconds):
        seen.append((list(runs), len(seconds)))
        return (lambda: 0.5) if len(runs) == 2 else None

    best, runs = best_of_runs(len(values), lambda k: values[k], lambda new, old: new < old, then=then)
    assert runs == [5.0, 4.0, 0.5] and best == 0.5  # runs 2..4 replaced by the callable's result
    assert seen == [([5.0], 1), ([5.0, 4.0], 2)]
    # a replacement that is not better is kept as a run, not as the best
    best, runs = best_of_runs(3, lambda k: values[k], lambda new, old: new < old,
                              then=lambda runs, s: (lambda: 9.0) if len(runs) == 1 else None)
    assert runs == [5.0, 9.0] and best == 5.0
