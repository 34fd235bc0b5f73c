"""Independent restarts of a randomised solver: run several times, keep the best run."""

from __future__ import annotations

from typing import Callable, TypeVar

from mes_bench.solving.stop import Deadline

R = TypeVar("R")


def plan_better(new_acceptable: bool, new_energy: float, old_acceptable: bool, old_energy: float) -> bool:
    """The order of plans: acceptable before not, then less energy (strictly)."""
    if new_acceptable != old_acceptable:
        return bool(new_acceptable)
    return new_energy < old_energy


def best_of_runs(n_runs: int, run: Callable[[int], R], better: Callable[[R, R], bool],
                 deadline: Deadline | None = None,
                 then: Callable[[list[R], list[float]], Callable[[], R] | None] | None = None,
                 stop: Callable[[list[R]], bool] | None = None) -> tuple[R, list[R]]:
    """Call ``run(k)`` for ``k = 0 .. n_runs - 1`` and keep the best by ``better(new, best)``.

    Each run draws its own randomness (from the caller's seeded generator, in order), so the
    kept run depends only on the seed. Stops early, after a finished run, once ``deadline``
    has expired; at least one run is made. ``then(runs, seconds)``, if given, is asked after
    each run (with every run so far and the wall seconds each took): a callable it returns
    replaces the runs left (its result is the last run); ``stop(runs)``, if given, is asked first and
    ends the runs when true. Returns the best run and every run made.
    """
    best: R | None = None
    runs: list[R] = []
    times: list[float] = []
    clock = deadline if deadline is not None else Deadline(None)
    for k in range(max(1, int(n_runs))):
        begun = clock.elapsed()
        result = run(k)
        runs.append(result)
        times.append(clock.elapsed() - begun)
        if best is None or better(result, best):
            best = result
        if deadline is not None and deadline.expired() or stop is not None and stop(runs):
            break
        instead = then(runs, times) if then is not None else None
        if instead is not None:
            result = instead()
            runs.append(result)
            if better(result, best):
                best = result
            break
    return best, runs
