"""Dubins words: the six shortest-path candidates between two poses, written once.

A Dubins path (forward motion, curvature at most ``1 / radius``) between two poses is
one of six words ``LSL, RSR, LSR, RSL, RLR, LRL``: arcs of the smallest radius turning
left (``L``) or right (``R``) and a straight piece (``S``). In the normalised frame of
Shkel and Lumelsky (2001) (the goal along the x axis at distance ``d = D / radius``,
start heading ``alpha``, goal heading ``beta``), each word has closed forms for its
three pieces: two turning angles and a straight length (in radii), or three turning
angles. :func:`_words` holds those formulas, in the form of A. Walker's ``dubins``
library; the two consumers differ only in how they wrap angles and decide that a word
exists:

* :func:`dubins_words` (the continuous planner, :mod:`mes_bench.paths.continuous`):
  the pieces of all six words, angles in ``[0, 2 pi)`` with values within ``1e-10`` of
  a full turn counted as zero, ``nan`` where a word does not exist;
* :func:`dubins_length` (the lattice planner's admissible heuristic,
  :mod:`mes_bench.paths.lattice`): the length of the shortest word, guarded so that
  round-off can only shorten it.

Both public functions run compiled (:mod:`mes_bench.paths._dubins_kernels`, numba, loaded on
first use), the one implementation; an independent numpy form, kept with the tests
(``tests/reference_dubins.py``), agrees with them to round-off (``tests/paths/test_dubins.py``).
"""

from __future__ import annotations

import numpy as np

from mes_bench.paths.geometry import Arc, Line, Pose

#: The six words, in the order of the ``word`` axis of :func:`dubins_words`.
WORDS = ("LSL", "RSR", "LSR", "RSL", "RLR", "LRL")


def word_pieces(start: Pose, word: str, radius: float, params) -> list:
    """The ``Line``/``Arc`` pieces of one word from ``start`` (``params``: normalised lengths)."""
    pieces = []
    pose = Pose(*map(float, start))
    for letter, value in zip(word, params):
        length = float(value) * radius
        if length <= 1e-12:
            continue
        if letter == "S":
            piece = Line(pose, length)
        else:
            piece = Arc(pose, radius, float(value) if letter == "L" else -float(value))
        pieces.append(piece)
        pose = piece.end
    return pieces


def dubins_words(starts: np.ndarray, goals: np.ndarray, radius) -> np.ndarray:
    """Normalised piece lengths ``(n, 6, 3)`` of the six words (``nan`` where a word does not exist).

    Compiled; the conventions are those of the numpy reference in
    ``tests/reference_dubins.py``. ``radius``: one for all, or ``(n,)``, one per segment.
    """
    starts = np.asarray(starts, dtype=float).reshape(-1, 3)
    goals = np.asarray(goals, dtype=float).reshape(-1, 3)
    r = np.ascontiguousarray(np.broadcast_to(np.asarray(radius, dtype=float), (len(starts),)))
    cols = [np.ascontiguousarray(a[:, k]) for a in (starts, goals) for k in range(3)]
    from mes_bench.paths._dubins_kernels import words_kernel

    return words_kernel(*cols, r)


def dubins_length(x, y, theta, goal: tuple[float, float, float], radius: float) -> np.ndarray:
    """Length (m) of the shortest forward path with curvature ``<= 1 / radius`` to ``goal``.

    Compiled; guarded against round-off so that it can only shorten the
    length (the guards are spelled out in ``tests/reference_dubins.py``), vectorised over the start
    poses and the goal, broadcast together.
    """
    gx, gy, gth = goal
    arrs = np.broadcast_arrays(*(np.asarray(v, dtype=float) for v in (x, y, theta, gx, gy, gth)))
    shape = arrs[0].shape
    cols = [np.ascontiguousarray(a.reshape(-1)) for a in arrs]
    from mes_bench.paths._dubins_kernels import length_kernel

    return length_kernel(*cols, float(radius)).reshape(shape)


def warm_kernels() -> None:
    """Compile (or load from numba's cache) both compiled forms outside any timed solve."""
    start, goal = np.array([[0.0, 0.0, 0.0]]), np.array([[1.0, 0.5, 0.3]])
    dubins_words(start, goal, 1.0)
    dubins_length(0.0, 0.0, 0.0, (1.0, 0.5, 0.3), 1.0)


__all__ = ["WORDS", "dubins_length", "dubins_words", "warm_kernels", "word_pieces"]
