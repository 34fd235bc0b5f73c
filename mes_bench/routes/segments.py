"""Segment keys, poses and the memo of planned segment energies.

A segment is a node triple ``(a, b, c)`` of one robot (node codes of
:mod:`mes_bench.tours`: sensors ``0..M-1``, home ``H = M``, none ``M + 1``). Only five
shapes occur in a tour, and each is stored in its own table:

========== ===================== ========================= =====================
kind       triple                where in a tour           entries
========== ===================== ========================= =====================
interior   ``(s, t, u)``         between two sensors       ``M^3`` (shared)
first      ``(H, s, t)``,        leaving home              ``N M (M + 1)``
           ``(H, s, H)``
last       ``(s, t, H)``         into the last sensor      ``N M^2``
back       ``(s, H, none)``      the straight line home    ``N M``
========== ===================== ========================= =====================

Interior triples are the same for every robot (no home pose enters them); the other
kinds are per robot. A table is a dense ``float64`` array with a boolean mask of the
planned entries while it holds at most :data:`DENSE_LIMIT` entries, and a hash map beyond;
either way a lookup gives ``nan`` for "not planned yet".
"""

from __future__ import annotations

import math
import mmap

import numpy as np
from numba import njit

from mes_bench.tours import home_code, none_code

#: Largest table (entries) kept as a dense array (2^24 float64 = 128 MiB).
DENSE_LIMIT = 1 << 24

KINDS = ("interior", "first", "last", "back")
INTERIOR, FIRST, LAST, BACK = range(4)


#: Arrays from this size (bytes) are asked for in huge pages (:func:`zeroed`).
HUGE_FROM = 1 << 25


def zeroed(size: int, dtype) -> np.ndarray:
    """A zero-filled 1-D array whose pages the OS hands out on first touch.

    From :data:`HUGE_FROM` bytes, where the platform has ``MADV_HUGEPAGE``, the memory is an
    anonymous map advised to use huge pages: a memo's stores are scattered over the whole
    table, and touching it in 2 MiB pages instead of 4 KiB ones costs a third of the time
    (a cold 84 x 250 oracle's first 100,000 stores: 64 ms against 187 ms on the reference
    machine). Either way the pages are zero until written, so only touched pages cost memory
    and the values are those of ``np.zeros``.
    """
    nbytes = int(size) * np.dtype(dtype).itemsize
    if nbytes >= HUGE_FROM and hasattr(mmap, "MADV_HUGEPAGE"):
        try:
            region = mmap.mmap(-1, nbytes)
            region.madvise(mmap.MADV_HUGEPAGE)
            return np.frombuffer(region, dtype=dtype, count=int(size))
        except (OSError, ValueError):
            pass
    return np.zeros(size, dtype=dtype)


class _Table:
    """One kind's energies: a dense array with a mask of the stored entries, or a dict beyond
    :data:`DENSE_LIMIT`.

    The dense arrays come from ``np.zeros`` (zeroed pages the OS hands out on first touch), so a
    table of millions of entries costs only the pages its stored entries touch; a ``nan``-filled
    array would write all of them at the first store (0.3 s for the 8 million interior triples
    of 200 sensors, paid by the first solver of a cold oracle).
    """

    def __init__(self, size: int, dense_limit: int):
        self.size = int(size)
        self.dense = self.size <= dense_limit
        self._array: np.ndarray | None = None
        self._known: np.ndarray | None = None
        self._map: dict[int, float] = {}
        self.count = 0

    def get(self, idx: np.ndarray) -> np.ndarray:
        if self.dense:
            if self._array is None:
                return np.full(idx.shape, np.nan)
            known = self._known[idx]
            out = np.full(idx.shape, np.nan)
            out[known] = self._array[idx[known]]  # only stored entries read: untouched pages stay untouched
            return out
        get = self._map.get
        return np.fromiter((get(i, math.nan) for i in idx.tolist()), dtype=float, count=idx.size).reshape(idx.shape)

    def set(self, idx: np.ndarray, values: np.ndarray) -> None:
        """Store values at distinct, previously unset indices."""
        if self.dense:
            if self._array is None:
                self._array = zeroed(self.size, np.float64)
                self._known = zeroed(self.size, np.bool_)
            self._array[idx] = values
            self._known[idx] = True
        else:
            self._map.update(zip(idx.tolist(), values.tolist()))
        self.count += len(idx)


@njit(cache=True, nogil=True)
def kind_of(a, b, c, H):  # pragma: no cover - compiled; tests/test_segments.py checks it
    """A triple's kind: first where ``a`` is home, else back where ``b`` is, else last where ``c`` is, else interior."""
    return FIRST if a == H else (BACK if b == H else (LAST if c == H else INTERIOR))


@njit(cache=True, nogil=True)
def index_of(k, r, a, b, c, M):  # pragma: no cover - compiled; tests/test_segments.py checks it
    """A triple's index in its kind's table (:meth:`SegmentMemo.keys`)."""
    if k == INTERIOR:
        return (a * M + b) * M + c
    if k == FIRST:
        return (r * M + b) * (M + 1) + c  # c = H is column M
    if k == LAST:
        return (r * M + a) * M + b
    return r * M + a


@njit(cache=True, nogil=True)
def _key_kind(a, b, c, H, kind):  # pragma: no cover - compiled
    for q in range(len(a)):
        kind[q] = kind_of(a[q], b[q], c[q], H)


@njit(cache=True, nogil=True)
def _key_index(kind, r, a, b, c, M, idx):  # pragma: no cover - compiled
    for q in range(len(a)):
        idx[q] = index_of(kind[q], r[q], a[q], b[q], c[q], M)


@njit(cache=True, nogil=True)
def dense_value(t, i, a0, k0, a1, k1, a2, k2, a3, k3, made):  # pragma: no cover - compiled
    """The value stored at index ``i`` of dense table ``t`` (:meth:`SegmentMemo.dense`), ``nan`` where none is
    (or the table is not made yet)."""
    if not made[t]:
        return np.nan
    if t == 0:
        return a0[i] if k0[i] else np.nan
    if t == 1:
        return a1[i] if k1[i] else np.nan
    if t == 2:
        return a2[i] if k2[i] else np.nan
    return a3[i] if k3[i] else np.nan


@njit(cache=True, nogil=True)
def _get_dense(kind, idx, a0, k0, a1, k1, a2, k2, a3, k3, made, out):  # pragma: no cover - compiled
    """:meth:`SegmentMemo.get` over dense tables."""
    for q in range(len(idx)):
        out[q] = dense_value(kind[q], idx[q], a0, k0, a1, k1, a2, k2, a3, k3, made)


class SegmentMemo:
    """Planned energies of segment triples, per kind (see the module docstring).

    Parameters
    ----------
    n_robots, n_sensors
        ``N`` and ``M``.
    dense_limit
        Largest table kept dense (entries).
    """

    def __init__(self, n_robots: int, n_sensors: int, dense_limit: int = DENSE_LIMIT):
        N, M = int(n_robots), int(n_sensors)
        self.n_robots, self.n_sensors = N, M
        sizes = (M ** 3, N * M * (M + 1), N * M * M, N * M)
        self.tables = [_Table(s, dense_limit) for s in sizes]

    @property
    def stored(self) -> int:
        """Triples with a stored energy (interior counted once, not per robot)."""
        return sum(t.count for t in self.tables)

    def keys(self, robot, a, b, c, check: bool = True) -> tuple[np.ndarray, np.ndarray]:
        """Kind and index of each ``(robot, a, b, c)`` (broadcast, flattened).

        Raises ``ValueError`` naming the first triple that is not a tour segment; with
        ``check=False`` (callers that built the triples from validated tours) nothing is
        checked.
        """
        M, N = self.n_sensors, self.n_robots
        H, NONE = home_code(M), none_code(M)
        robot, a, b, c = (np.asarray(x) for x in np.broadcast_arrays(robot, a, b, c))
        if check:
            for name, x in (("robot", robot), ("a", a), ("b", b), ("c", c)):
                if x.size and not np.issubdtype(x.dtype, np.integer):
                    raise ValueError(f"segment {name} must be integer node codes, got dtype {x.dtype}")
        robot, a, b, c = (np.ascontiguousarray(x.reshape(-1), dtype=np.int64) for x in (robot, a, b, c))
        kind = np.empty(len(a), dtype=np.int8)
        _key_kind(a, b, c, H, kind)
        if check and a.size:
            if robot.min() < 0 or robot.max() >= N:
                raise ValueError(f"robot indices must lie in [0, {N}), got {sorted(set(robot.tolist()))[:5]}")
            sa, sb, sc = (a >= 0) & (a < M), (b >= 0) & (b < M), (c >= 0) & (c < M)
            ok = np.select([kind == INTERIOR, kind == FIRST, kind == LAST],
                           [sa & sb & sc & (a != b) & (b != c) & (a != c), sb & (sc | (c == H)) & (b != c),
                            sa & sb & (a != b)],
                           sa & (c == NONE))
            if not ok.all():
                i = int(np.flatnonzero(~ok)[0])
                raise ValueError(
                    f"({int(a[i])}, {int(b[i])}, {int(c[i])}) is not a tour segment of {M} sensors (home = {H}, "
                    f"none = {NONE}): expected (s, t, u), (H, s, t), (H, s, H), (s, t, H) or (s, H, none) "
                    "with distinct sensors")
        idx = np.empty(len(a), dtype=np.int64)
        _key_index(kind, robot, a, b, c, M, idx)
        return kind, idx

    @staticmethod
    def distinct(kind: np.ndarray, idx: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``(first, inverse)`` of the distinct keys: ``kind[first], idx[first]`` are distinct
        and ``x[first][inverse]`` gives back one value per key."""
        key = kind.astype(np.int64) * (1 << 56) + idx
        _, first, inverse = np.unique(key, return_index=True, return_inverse=True)
        return first, inverse.reshape(-1)

    def dense(self) -> tuple | None:
        """The tables as compiled code reads them (:func:`dense_value`): each kind's values and stored mask
        (placeholders where a table is not made yet), then which are made; ``None`` unless every table is
        dense."""
        if not all(t.dense for t in self.tables):
            return None
        empty, no = np.zeros(1), np.zeros(1, dtype=np.bool_)
        out: list = []
        for t in self.tables:
            out += [t._array, t._known] if t._array is not None else [empty, no]
        return (*out, np.array([t._array is not None for t in self.tables]))

    def get(self, kind: np.ndarray, idx: np.ndarray) -> np.ndarray:
        dense = self.dense() if kind.ndim == 1 else None
        if dense is not None:  # compiled: one pass over the keys
            out = np.empty(len(idx))
            _get_dense(kind, np.ascontiguousarray(idx, dtype=np.int64), *dense, out)
            return out
        out = np.empty(idx.shape)
        for k, table in enumerate(self.tables):
            sel = kind == k
            if sel.any():
                out[sel] = table.get(idx[sel])
        return out

    def set(self, kind: np.ndarray, idx: np.ndarray, values: np.ndarray) -> None:
        for k, table in enumerate(self.tables):
            sel = kind == k
            if sel.any():
                table.set(idx[sel], values[sel])

    def decode(self, kind: np.ndarray, idx: np.ndarray) -> tuple[np.ndarray, ...]:
        """``(robot, a, b, c)`` of keys (robot 0 for interior triples)."""
        M = self.n_sensors
        H, NONE = home_code(M), none_code(M)
        robot = np.zeros(idx.shape, dtype=np.int64)
        a, b, c = (np.zeros(idx.shape, dtype=np.int64) for _ in range(3))
        s = kind == INTERIOR
        a[s], b[s], c[s] = idx[s] // (M * M), (idx[s] // M) % M, idx[s] % M
        s = kind == FIRST
        robot[s], b[s], c[s] = idx[s] // (M * (M + 1)), (idx[s] // (M + 1)) % M, idx[s] % (M + 1)
        a[s] = H
        s = kind == LAST
        robot[s], a[s], b[s] = idx[s] // (M * M), (idx[s] // M) % M, idx[s] % M
        c[s] = H
        s = kind == BACK
        robot[s], a[s] = idx[s] // M, idx[s] % M
        b[s], c[s] = H, NONE
        return robot, a, b, c


def possible_segments(n_robots: int, n_sensors: int, m_max: int) -> int:
    """Number of distinct segments some tour of at most ``m_max`` sensors uses.

    Interior triples are counted once (they are shared); the others once per robot:
    ``(H, s, H)`` and ``(s, H, none)`` always, ``(H, s, t)`` and ``(s, t, H)`` from
    ``m_max = 2``, ``(s, t, u)`` from ``m_max = 3``.
    """
    N, M, k = n_robots, n_sensors, min(m_max, n_sensors)
    total = 2 * N * M if k >= 1 else 0
    if k >= 2:
        total += 2 * N * M * (M - 1)
    if k >= 3:
        total += M * (M - 1) * (M - 2)
    return total


def segment_poses(robot, a, b, c, homes: np.ndarray, sensor_xy: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Start and goal poses ``(n, 3)`` of segments ``(robot, a, b, c)`` (1-D arrays).

    The heading rule of :func:`mes_bench.tours.triple_poses`, with the same floating-point
    operations (so the same poses, bit for bit), for many robots at once.
    """
    M = len(sensor_xy)
    H = M
    robot = np.asarray(robot, dtype=np.int64)
    a, b, c = (np.asarray(x, dtype=np.int64) for x in (a, b, c))
    # node positions per robot: sensors, its home, none (nan)
    table = np.empty((len(homes), M + 2, 2))
    table[:, :M] = sensor_xy[None]
    table[:, M] = homes[:, :2]
    table[:, M + 1] = np.nan
    pa, pb, pc = table[robot, a], table[robot, b], table[robot, c]
    with np.errstate(invalid="ignore"):
        th_ab = np.arctan2(pb[:, 1] - pa[:, 1], pb[:, 0] - pa[:, 0])
        th_bc = np.arctan2(pc[:, 1] - pb[:, 1], pc[:, 0] - pb[:, 0])
    start_th = np.where(a == H, homes[robot, 2], th_ab)
    goal_th = np.where(b == H, th_ab, th_bc)
    return np.column_stack([pa, start_th]), np.column_stack([pb, goal_th])


def warmup() -> None:
    """Compile (or load from numba's cache) the memo's key and dense-read kernels and the tours' triples
    (:func:`mes_bench.tours.sequence_triples`) on a throwaway memo, outside any timed solve."""
    from mes_bench.tours import sequence_triples

    memo = SegmentMemo(1, 2)
    triples, _ = sequence_triples(np.array([[0, 1]], dtype=np.int64), 2)
    t = triples.reshape(-1, 3)
    kind, idx = memo.keys(np.zeros(len(t), dtype=np.int64), t[:, 0], t[:, 1], t[:, 2])
    memo.get(kind, idx)
