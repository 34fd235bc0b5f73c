"""A compiled mirror of what :class:`~mes_bench.routes.sets.SetCosts` knows, for coalition-br's compiled
oracle descent: a hash table from ``(robot, sorted sensor set)`` to the set's ordering bound and, once
priced, its exact least tour energy.

:class:`SetCosts` stays the one place sets are priced (and segments planned); the store only holds
copies of its answers in arrays a kernel can read, so the pair search runs compiled until it meets a set
the store does not hold. It then asks (a request), the caller has :class:`SetCosts` answer, and the
search goes on. The values are unpenalised: battery budgets are applied by the kernels, so one store
serves every solve on its route oracle.

Layout: open addressing with linear probing over ``capacity`` (a power of two) slots. Slot ``n`` holds
the key in ``keys[n]`` (the robot, then the sensors in increasing order, ``-1`` after the last; ``-1`` in
column 0 marks a free slot), the bound in ``lbd[n]`` and the energy in ``energy[n]`` (``nan`` until
priced). The table doubles when it is half full.
"""

from __future__ import annotations

import numpy as np
from numba import njit

#: Slots of a new store.
START_CAPACITY = 1 << 12

_MUL = np.uint64(0x9E3779B97F4A7C15)


@njit(cache=True, nogil=True)
def key_hash(robot, sensors, n):  # pragma: no cover - compiled
    """The hash of ``(robot, sensors[:n])`` (64-bit, wrapping)."""
    h = np.uint64(robot + 1) * _MUL
    for t in range(n):
        h = (h ^ np.uint64(sensors[t] + 1)) * _MUL
        h ^= h >> np.uint64(29)
    return h


@njit(cache=True, nogil=True)
def find(keys, robot, sensors, n):  # pragma: no cover - compiled
    """The slot of ``(robot, sensors[:n])``, or ``-1 - free`` with ``free`` the slot it would take."""
    cap = keys.shape[0]
    width = keys.shape[1]
    at = np.int64(key_hash(robot, sensors, n) & np.uint64(cap - 1))
    while True:
        if keys[at, 0] < 0:
            return -1 - at
        if keys[at, 0] == robot:
            same = True
            for t in range(width - 1):
                want = sensors[t] if t < n else -1
                if keys[at, 1 + t] != want:
                    same = False
                    break
            if same:
                return at
        at = (at + 1) & (cap - 1)


@njit(cache=True, nogil=True)
def _put(keys, lbd, energy, new_keys, new_lbd, new_energy):  # pragma: no cover - compiled
    """Insert or update each row of ``new_keys`` (layout of ``keys``); returns how many slots were taken."""
    taken = 0
    width = keys.shape[1]
    for q in range(new_keys.shape[0]):
        n = 0
        while n < width - 1 and new_keys[q, 1 + n] >= 0:
            n += 1
        at = find(keys, new_keys[q, 0], new_keys[q, 1:], n)
        if at < 0:
            at = -1 - at
            keys[at, :] = new_keys[q, :]
            taken += 1
        lbd[at] = new_lbd[q]
        if not np.isnan(new_energy[q]):
            energy[at] = new_energy[q]
    return taken


class SetStore:
    """The store of one route oracle's :class:`~mes_bench.routes.sets.SetCosts` (module docstring)."""

    def __init__(self, m_max: int, capacity: int = START_CAPACITY):
        self.width = int(m_max) + 1
        self.size = 0
        self._alloc(capacity)

    def _alloc(self, capacity: int) -> None:
        self.keys = np.full((capacity, self.width), -1, dtype=np.int64)
        self.lbd = np.full(capacity, np.nan)
        self.energy = np.full(capacity, np.nan)

    @property
    def capacity(self) -> int:
        return self.keys.shape[0]

    @property
    def nbytes(self) -> int:
        return self.keys.nbytes + self.lbd.nbytes + self.energy.nbytes

    def put(self, keys: np.ndarray, lbd: np.ndarray, energy: np.ndarray) -> None:
        """Store rows ``keys`` (the layout of :attr:`keys`) with their bounds and energies (``nan``: not
        priced; a known energy is never forgotten), doubling the table first if it would be half full."""
        if len(keys) == 0:
            return
        cap = self.capacity
        while 2 * (self.size + len(keys)) > cap:
            cap *= 2
        if cap != self.capacity:
            used = self.keys[:, 0] >= 0
            old = (self.keys[used], self.lbd[used], self.energy[used])
            self._alloc(cap)
            self.size = _put(self.keys, self.lbd, self.energy, *old)
        self.size += _put(self.keys, self.lbd, self.energy, np.ascontiguousarray(keys, dtype=np.int64),
                          np.asarray(lbd, dtype=float), np.asarray(energy, dtype=float))

    def get(self, robot: int, sensors) -> tuple[float, float] | None:
        """``(lbd, energy)`` of a key, or ``None`` where the store does not hold it (for tests)."""
        s = np.asarray(sorted(sensors), dtype=np.int64)
        at = find(self.keys, int(robot), s, len(s))
        return None if at < 0 else (float(self.lbd[at]), float(self.energy[at]))


def warmup() -> None:
    """Compile (or load from numba's cache) the store's kernels."""
    store = SetStore(2, capacity=4)
    store.put(np.array([[0, 1, -1]]), np.array([1.0]), np.array([np.nan]))
    store.get(0, (1,))
