"""Action tables: every robot's ordered sensor sequences and their energies.

A robot's actions are the ordered sequences of ``0..m_max`` distinct sensors, so
``|A_i| = 1 + sum_{k=1..m_max} M! / (M - k)!`` (17 for ``M = 4, m_max = 2``, 41 for
``m_max = 3``). The sequences are the same for every robot; only energies differ, so
a table stores one ``(n, m_max)`` sequence array and an ``(N, n)`` energy matrix.
Row 0 is the empty action (energy 0). Rows are ordered by length, then
lexicographically by sensor index (``itertools.permutations`` order).

Energies are sums of segment energies (:mod:`mes_bench.tours`), read from the route
oracle (:class:`mes_bench.routes.RouteOracle`): a table is the oracle materialised for
every sequence. Each distinct segment (same start and goal pose, whichever robot or
action it belongs to) is planned once, in one vectorised batch; whole tables are cached
on disk, keyed by a hash of the instance content and the planner's parameters.
"""

from __future__ import annotations

import hashlib
import io
import itertools
import json
import math
import os
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from mes_bench import __version__
from mes_bench.errors import TooLargeError
from mes_bench.fileio import atomic_write_bytes, atomic_write_text
from mes_bench.routes import RouteOracle

#: Largest table (robots x actions) built without complaint: 2e7 entries is 160 MB of
#: energies. Larger instances should be split into groups (``--partition``).
MAX_TABLE_ENTRIES = 20_000_000
#: Bump when the table layout or the energy pipeline changes (invalidates caches).
TABLE_FORMAT = 3


def count_actions(n_sensors: int, m_max: int) -> int:
    """``1 + sum_{k=1}^{m_max} M! / (M - k)!`` (the paper's ``A_i``)."""
    return 1 + sum(math.perm(n_sensors, k) for k in range(1, min(m_max, n_sensors) + 1))


def enumerate_sequences(n_sensors: int, m_max: int) -> np.ndarray:
    """``(n, m_max)`` array of all sequences of ``0..m_max`` distinct sensors, ``-1``-padded."""
    n = count_actions(n_sensors, m_max)
    out = np.full((n, m_max), -1, dtype=np.int32)
    row = 1
    for k in range(1, min(m_max, n_sensors) + 1):
        perms = np.fromiter(itertools.chain.from_iterable(itertools.permutations(range(n_sensors), k)),
                            dtype=np.int32, count=math.perm(n_sensors, k) * k).reshape(-1, k)
        out[row:row + len(perms), :k] = perms
        row += len(perms)
    return out


def sequence_masks(seqs: np.ndarray, n_sensors: int) -> np.ndarray:
    """Sensor bitmasks, ``(n, W)`` uint64 words with ``W = ceil(M / 64)``; bit ``s % 64`` of word ``s // 64``."""
    n_words = max(1, -(-n_sensors // 64))
    masks = np.zeros((len(seqs), n_words), dtype=np.uint64)
    for col in range(seqs.shape[1]):
        s = seqs[:, col]
        ok = s >= 0
        rows = np.flatnonzero(ok)
        words = (s[ok] // 64).astype(np.int64)
        bits = np.left_shift(np.uint64(1), (s[ok] % 64).astype(np.uint64))
        np.bitwise_or.at(masks, (rows, words), bits)
    return masks


def sequence_codes(seqs: np.ndarray, n_sensors: int) -> np.ndarray | None:
    """One int64 per ``-1``-padded sequence of sensor indices (digits ``s + 1`` in base ``n_sensors + 1``,
    padding 0: distinct sequences get distinct codes, and sequences padded in the same places sort as
    their sensors do), or ``None`` where ``(n_sensors + 1)^width`` does not fit."""
    base, width = n_sensors + 1, seqs.shape[1]
    if base ** max(width, 1) >= 1 << 62:
        return None
    codes = np.zeros(len(seqs), dtype=np.int64)
    for j in range(width):  # column by column: one int64 per row at a time, never (n, width) of them
        codes *= base
        codes += seqs[:, j]
        codes += 1
    return codes


@dataclass
class ActionTable:
    """All robots' actions and energies for one instance.

    Attributes
    ----------
    robot_ids, sensor_ids
        Labels, in instance order.
    m_max
        Longest sequence.
    seqs
        ``(n, m_max)`` int32 sensor indices, ``-1``-padded; row 0 is the empty action.
    energy_j
        ``(N, n)`` float64 energy of each robot's action, J.
    key
        Cache key (hash of the instance content and planner parameters).
    build_s
        Seconds spent computing the table (0 if read from the cache); ``cached`` says which.
    segment_triples, segment_energy_j
        The segment table: ``(U, 3)`` node triples ``(a, b, c)`` (sensors ``0..M-1``, home
        ``M``, none ``M + 1``; see :mod:`mes_bench.tours`) and their ``(N, U)`` energies.
        Each action's energy is the sum of its segments' (what a route-based model such
        as the compact MILP needs).
    """

    robot_ids: list[str]
    sensor_ids: list[str]
    m_max: int
    seqs: np.ndarray
    energy_j: np.ndarray
    key: str = ""
    planner: str = ""
    build_s: float = 0.0
    cached: bool = False
    n_segments: int = 0
    segment_triples: np.ndarray | None = field(default=None, repr=False)
    segment_energy_j: np.ndarray | None = field(default=None, repr=False)
    _masks: np.ndarray | None = field(default=None, repr=False)
    _index: dict | None = field(default=None, repr=False)
    _codes: np.ndarray | None = field(default=None, repr=False)   # sorted sequence codes (build_index)
    _order: np.ndarray | None = field(default=None, repr=False)   # the row of each sorted code

    @property
    def n_robots(self) -> int:
        return len(self.robot_ids)

    @property
    def n_sensors(self) -> int:
        return len(self.sensor_ids)

    @property
    def n_actions(self) -> int:
        return len(self.seqs)

    @property
    def sizes(self) -> np.ndarray:
        """Number of sensors in each action, ``(n,)``."""
        return (self.seqs >= 0).sum(axis=1)

    @property
    def masks(self) -> np.ndarray:
        """Sensor bitmasks ``(n, W)`` uint64."""
        if self._masks is None:
            self._masks = sequence_masks(self.seqs, self.n_sensors)
        return self._masks

    def sequence(self, action: int) -> list[int]:
        row = self.seqs[action]
        return [int(s) for s in row[row >= 0]]

    def label(self, action: int) -> str:
        """Sensor ids joined by ``-`` (empty string for the empty action)."""
        return "-".join(self.sensor_ids[s] for s in self.sequence(action))

    def build_index(self) -> None:
        """Build what :meth:`index_of` and :meth:`indices_of` read: the sorted codes of every row (two
        int64 per action, numpy, about 0.1 s per million actions), or a dict where codes would not
        fit. Called once when the table is built or read, so no solver pays for it inside its clock."""
        if self._codes is not None or self._index is not None:
            return
        codes = sequence_codes(self.seqs, self.n_sensors)
        if codes is None:
            self._index = {tuple(int(s) for s in row[row >= 0]): i for i, row in enumerate(self.seqs)}
            return
        order = np.argsort(codes, kind="stable")
        self._codes, self._order = codes[order], order.astype(np.int64)

    def indices_of(self, seqs) -> np.ndarray:
        """Rows of sequences (``(n, w)`` sensor indices, ``-1``-padded, ``w <= m_max``); ``KeyError``
        naming the first that is not an action."""
        seqs = np.asarray(seqs, dtype=np.int64)
        if seqs.ndim != 2 or seqs.shape[1] > self.m_max:
            raise KeyError(f"expected an (n, <= {self.m_max}) array of sensor indices, got shape {seqs.shape}")
        self.build_index()
        padded = np.full((len(seqs), self.m_max), -1, dtype=np.int64)
        padded[:, :seqs.shape[1]] = seqs
        if self._index is not None:
            return np.array([self.index_of(row[row >= 0]) for row in padded], dtype=np.int64)
        ok = (padded >= -1) & (padded < self.n_sensors)
        codes = sequence_codes(np.where(ok, padded, -1), self.n_sensors)
        pos = np.minimum(np.searchsorted(self._codes, codes), len(self._codes) - 1)
        found = ok.all(axis=1) & (self._codes[pos] == codes)
        if not found.all():
            bad = padded[int(np.flatnonzero(~found)[0])]
            raise KeyError(tuple(int(s) for s in bad[bad >= 0]))
        return self._order[pos]

    def index_of(self, sequence) -> int:
        """Row of a sequence of sensor indices (``KeyError`` if not an action)."""
        seq = [int(s) for s in sequence]
        if len(seq) > self.m_max:
            raise KeyError(tuple(seq))
        self.build_index()
        if self._index is not None:
            return self._index[tuple(seq)]
        return int(self.indices_of(np.array([seq], dtype=np.int64).reshape(1, len(seq)))[0])

    def to_frame(self):
        """Long table: ``robot, action, n_sensors, energy_j`` (one row per robot x action)."""
        import pandas as pd

        labels = [self.label(a) for a in range(self.n_actions)]
        n = self.n_actions
        return pd.DataFrame({
            "robot": np.repeat(self.robot_ids, n),
            "action": labels * self.n_robots,
            "n_sensors": np.tile(self.sizes, self.n_robots),
            "energy_j": self.energy_j.reshape(-1),
        })

    def write_csv(self, path: str | Path) -> None:
        atomic_write_text(path, self.to_frame().to_csv(index=False))


def table_key(instance, planner) -> str:
    payload = {"format": TABLE_FORMAT, "instance": instance.content_hash(), "planner": planner.cache_key()}
    return hashlib.sha256(json.dumps(payload, sort_keys=True).encode()).hexdigest()[:32]


def default_cache_dir() -> Path:
    """``$MES_BENCH_CACHE``, else ``$XDG_CACHE_HOME/mes-bench``, else ``~/.cache/mes-bench``."""
    if os.environ.get("MES_BENCH_CACHE"):
        return Path(os.environ["MES_BENCH_CACHE"])
    base = os.environ.get("XDG_CACHE_HOME") or (Path.home() / ".cache")
    return Path(base) / "mes-bench"


def compute_energies(instance, planner, seqs: np.ndarray, oracle=None):
    """Action energies ``(N, n)``, distinct segments planned, and the segment table.

    The segment table is ``(triples (U, 3), energy (N, U))``: every segment triple
    ``(a, b, c)`` used by some action (node codes of :mod:`mes_bench.tours`) and its
    energy for each robot. The energies come from ``oracle`` (a new
    :class:`~mes_bench.routes.RouteOracle` of ``instance`` and ``planner`` if none is
    given): the segments it does not know yet are planned in one batch.
    """
    if oracle is None:
        oracle = RouteOracle(instance, planner)
    return oracle.materialise(seqs)


def build_action_table(instance, planner, *, cache_dir: str | Path | None = None,
                       use_cache: bool = True, max_entries: int | None = None, oracle=None) -> ActionTable:
    """The action table of ``instance`` under ``planner``, from the cache when possible.

    ``oracle``, a :class:`~mes_bench.routes.RouteOracle` of the same instance and planner,
    supplies (and keeps) the segment energies when the table is computed; segments it
    already knows are not planned again.

    Raises
    ------
    TooLargeError
        If ``robots x actions`` exceeds ``max_entries`` (default :data:`MAX_TABLE_ENTRIES`).
    """
    N, M, K = instance.n_robots, instance.n_sensors, instance.m_max
    max_entries = MAX_TABLE_ENTRIES if max_entries is None else max_entries
    n = count_actions(M, K)
    if N * n > max_entries:
        raise TooLargeError(
            f"{instance.name}: the action table would hold {N} robots x {n:,} actions = {N * n:,} "
            f"entries (limit {max_entries:,}); lower m_max or split the team (--partition)")
    key = table_key(instance, planner)
    cache_file = Path(cache_dir or default_cache_dir()) / "tables" / f"{key}.npz"
    if use_cache and (cache_file.exists() or cache_file.is_symlink()):
        table = _read_cache(cache_file, key, instance, planner)
        if table is not None:
            table.build_index()  # here, not inside the first solver's clock
            return table
    t0 = time.perf_counter()
    seqs = enumerate_sequences(M, K)
    energy, n_segments, (triples, seg_energy) = compute_energies(instance, planner, seqs, oracle)
    build_s = time.perf_counter() - t0
    table = ActionTable(instance.robot_ids, instance.sensor_ids, K, seqs, energy, key=key,
                        planner=planner.name, build_s=build_s, cached=False, n_segments=n_segments,
                        segment_triples=triples, segment_energy_j=seg_energy)
    if use_cache:
        _write_cache(cache_file, table)
    table.build_index()
    return table


class CacheWarning(UserWarning):
    """A cached action table could not be used (unreadable, damaged, for another key) and is rebuilt."""


#: Arrays of a cache file, in the order the checksum reads them.
_CACHE_ARRAYS = ("seqs", "energy_j", "segment_triples", "segment_energy_j")
#: Segments (robot, triple) re-planned from scratch when a cached table is read (a spot check).
CACHE_SPOT_SEGMENTS = 4
#: Actions whose cached energies are re-added from the cached segment table when it is read.
CACHE_SPOT_ACTIONS = 256


def content_checksum(arrays: dict) -> str:
    """SHA-256 of the table's arrays: dtype, shape and bytes of each, in a fixed order."""
    h = hashlib.sha256()
    for name in _CACHE_ARRAYS:
        a = np.ascontiguousarray(arrays[name])
        h.update(f"{name}:{a.dtype.str}:{a.shape};".encode())
        h.update(memoryview(a).cast("B"))
    return h.hexdigest()


def _warn(path: Path, reason: str) -> None:
    import warnings

    warnings.warn(f"{path}: {reason}; the action table is rebuilt and the cache file replaced",
                  CacheWarning, stacklevel=3)


def _read_cache(path: Path, key: str, instance, planner) -> ActionTable | None:
    """The cached table at ``path``, or ``None`` (with a :class:`CacheWarning`) if it cannot be trusted.

    Checked, in order: the file reads as an ``.npz`` without pickles; its metadata names
    ``key``; the SHA-256 of its arrays equals the one stored when it was written; the arrays
    have the shapes and types of this instance's table; a sample of action energies equals
    the sums of their segments' energies; and a few segments re-planned now give the stored
    energies. Any failure, of any kind, is a warning and a rebuild, never an error.
    """
    try:
        with np.load(path, allow_pickle=False) as z:
            meta = json.loads(str(z["meta"]))
            arrays = {name: np.array(z[name]) for name in _CACHE_ARRAYS}
    except Exception as exc:  # truncated, empty, not a zip, bit-flipped, a folder: rebuild
        _warn(path, f"unreadable cached action table ({type(exc).__name__}: {exc})")
        return None
    reason = _cache_problem(meta, arrays, key, instance, planner)
    if reason is not None:
        _warn(path, reason)
        return None
    return ActionTable(instance.robot_ids, instance.sensor_ids, instance.m_max, arrays["seqs"], arrays["energy_j"],
                       key=key, planner=planner.name, build_s=0.0, cached=True,
                       n_segments=int(meta.get("n_segments", 0)),
                       segment_triples=arrays["segment_triples"], segment_energy_j=arrays["segment_energy_j"])


def _cache_problem(meta, arrays: dict, key: str, instance, planner) -> str | None:
    """Why a cache file's content cannot be used for ``key`` (``None``: it can)."""
    if not isinstance(meta, dict):
        return "cache metadata is not an object"
    if meta.get("key") != key:
        return f"cached table was built for key {meta.get('key')!r}, not {key!r}"
    if meta.get("checksum") != content_checksum(arrays):
        return "cached table's content does not match its checksum (damaged or edited)"
    N, M, K = instance.n_robots, instance.n_sensors, instance.m_max
    n = count_actions(M, K)
    seqs, energy = arrays["seqs"], arrays["energy_j"]
    triples, seg = arrays["segment_triples"], arrays["segment_energy_j"]
    expected = {"seqs": ((n, K), np.int32), "energy_j": ((N, n), np.float64),
                "segment_triples": ((len(triples), 3), np.int32), "segment_energy_j": ((N, len(triples)), np.float64)}
    for name, (shape, dtype) in expected.items():
        a = arrays[name]
        if a.shape != shape or a.dtype != dtype:
            return f"cached {name} has shape {a.shape} and type {a.dtype}, expected {shape} and {np.dtype(dtype)}"
    if not (np.all(np.isfinite(energy)) and np.all(np.isfinite(seg))):
        return "cached energies are not all finite"
    return _spot_check(seqs, energy, triples, seg, instance, planner)


def _spot_check(seqs, energy, triples, seg, instance, planner) -> str | None:
    """Re-add a sample of action energies from the segment table; re-plan a few segments."""
    from mes_bench.tours import sequence_triples

    N, M = instance.n_robots, instance.n_sensors
    rng = np.random.default_rng(0)  # the same sample every time: a check, not an experiment
    n = len(seqs)
    rows = np.unique(np.concatenate([[n - 1], rng.integers(0, n, size=min(n, CACHE_SPOT_ACTIONS))]))
    base = M + 2
    codes = (triples[:, 0].astype(np.int64) * base + triples[:, 1]) * base + triples[:, 2]
    order = np.argsort(codes)
    trip, valid = sequence_triples(seqs[rows], M)
    flat = (trip[..., 0] * base + trip[..., 1]) * base + trip[..., 2]
    pos = np.searchsorted(codes[order], flat[valid])
    pos = np.minimum(pos, len(codes) - 1)
    if len(codes) == 0 and valid.any() or not np.all(codes[order][pos] == flat[valid]):
        return "cached segment table lacks a segment of some action"
    index = np.zeros(valid.shape, dtype=np.int64)
    index[valid] = order[pos]
    for r in range(N):
        sums = np.where(valid, seg[r][index], 0.0).sum(axis=1)
        if not np.array_equal(sums, energy[r, rows]):
            return "cached action energies differ from the sums of their segments' energies"
    if len(triples) == 0:
        return None
    picks = rng.choice(len(triples), size=min(len(triples), CACHE_SPOT_SEGMENTS), replace=False)
    robot = rng.integers(0, N, size=len(picks))
    t = triples[picks].astype(np.int64)
    planned = RouteOracle(instance, planner).segment_energy(robot, t[:, 0], t[:, 1], t[:, 2])
    stored = seg[robot, picks]
    if not np.allclose(planned, stored, rtol=1e-9, atol=1e-9):
        worst = int(np.argmax(np.abs(planned - stored)))
        return (f"cached segment energy {stored[worst]:.6g} J differs from the planner's {planned[worst]:.6g} J "
                f"(robot {instance.robot_ids[robot[worst]]}, segment {t[worst].tolist()})")
    return None


#: Cache folders already said to be links (one warning per folder and process).
_LINKED_CACHE_SAID: set[str] = set()


def _say_if_linked(folder: Path) -> None:
    """A cache folder (or its ``tables/``) that is a symbolic link is used, but never silently: the tables
    go where the link points, which is said once."""
    import warnings

    for f in (folder.parent, folder):
        if f.is_symlink() and str(f) not in _LINKED_CACHE_SAID:
            _LINKED_CACHE_SAID.add(str(f))
            warnings.warn(f"{f}: the cache folder is a symbolic link; action tables are written to {f.resolve()}",
                          CacheWarning, stacklevel=4)


def _write_cache(path: Path, table: ActionTable) -> None:
    """Write ``table`` to ``path`` atomically, with its key and a checksum of its content."""
    _say_if_linked(path.parent)
    arrays = {"seqs": table.seqs, "energy_j": table.energy_j, "segment_triples": table.segment_triples,
              "segment_energy_j": table.segment_energy_j}
    meta = {"key": table.key, "planner": table.planner, "mes_bench": __version__,
            "n_segments": table.n_segments, "build_s": table.build_s, "checksum": content_checksum(arrays)}
    buf = io.BytesIO()
    np.savez(buf, **arrays, meta=np.array(json.dumps(meta)))
    try:
        atomic_write_bytes(path, buf.getvalue())
    except OSError as exc:  # a cache that cannot be written is not an error, but say so
        import warnings

        warnings.warn(f"{path}: action table not cached: {(exc.strerror or str(exc)).lower()}", CacheWarning,
                      stacklevel=3)
