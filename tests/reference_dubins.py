"""The numpy reference of the compiled Dubins kernels (:mod:`mes_bench.paths.dubins`): the six
words' closed forms in the form of A. Walker's ``dubins`` library, used only to check the
compiled forms (``tests/paths/test_dubins.py``)."""

from __future__ import annotations

import numpy as np

from mes_bench.paths.geometry import TWO_PI


def _frame(dx, dy, theta_start, theta_goal, radius: float, wrap):
    """Normalised distance ``d``, headings ``alpha, beta`` (wrapped by ``wrap``) and their sines and cosines."""
    d = np.hypot(dx, dy) / radius
    phi = np.where(d > 0, np.arctan2(dy, dx), 0.0)
    alpha, beta = wrap(theta_start - phi), wrap(theta_goal - phi)
    return d, alpha, beta, np.sin(alpha), np.sin(beta), np.cos(alpha), np.cos(beta), np.cos(alpha - beta)


def _words(d, alpha, beta, sa, sb, ca, cb, cab, turn):
    """``(first, middle, last, test)`` of each word, in the order of :data:`WORDS`.

    ``turn`` wraps turning angles. For the words with a straight piece ``middle`` is its
    length in radii and ``test`` is ``p^2`` (the word exists iff ``p^2 >= 0``); for
    ``RLR`` and ``LRL`` ``middle`` is the middle turning angle and ``test`` the cosine
    of its supplement (the word exists iff ``|test| <= 1``). Entries of words that do
    not exist are meaningless (but finite where the inputs are).
    """
    out = []
    with np.errstate(invalid="ignore"):
        # LSL
        p2 = 2 + d * d - 2 * cab + 2 * d * (sa - sb)
        t1 = np.arctan2(cb - ca, d + sa - sb)
        out.append((turn(t1 - alpha), np.sqrt(np.maximum(p2, 0)), turn(beta - t1), p2))
        # RSR
        p2 = 2 + d * d - 2 * cab + 2 * d * (sb - sa)
        t1 = np.arctan2(ca - cb, d - sa + sb)
        out.append((turn(alpha - t1), np.sqrt(np.maximum(p2, 0)), turn(t1 - beta), p2))
        # LSR
        p2 = -2 + d * d + 2 * cab + 2 * d * (sa + sb)
        p = np.sqrt(np.maximum(p2, 0))
        t0 = np.arctan2(-ca - cb, d + sa + sb) - np.arctan2(-2.0, p)
        out.append((turn(t0 - alpha), p, turn(t0 - beta), p2))
        # RSL
        p2 = -2 + d * d + 2 * cab - 2 * d * (sa + sb)
        p = np.sqrt(np.maximum(p2, 0))
        t0 = np.arctan2(ca + cb, d - sa - sb) - np.arctan2(2.0, p)
        out.append((turn(alpha - t0), p, turn(beta - t0), p2))
        # RLR
        c = (6 - d * d + 2 * cab + 2 * d * (sa - sb)) / 8
        p = turn(TWO_PI - np.arccos(np.clip(c, -1, 1)))
        t = turn(alpha - np.arctan2(ca - cb, d - sa + sb) + p / 2)
        out.append((t, p, turn(alpha - beta - t + p), c))
        # LRL
        c = (6 - d * d + 2 * cab + 2 * d * (sb - sa)) / 8
        p = turn(TWO_PI - np.arccos(np.clip(c, -1, 1)))
        t = turn(-alpha - np.arctan2(ca - cb, d + sa - sb) + p / 2)
        out.append((t, p, turn(beta - alpha - t + p), c))
    return out


def _mod2pi(x):
    """``x`` mod ``2 pi`` in ``[0, 2 pi)``; within ``1e-10`` below a full turn counts as 0."""
    out = np.mod(x, TWO_PI)
    return np.where(out > TWO_PI - 1e-10, 0.0, out)


def _dubins_words_numpy(starts: np.ndarray, goals: np.ndarray, radius: float) -> np.ndarray:
    """Normalised piece lengths ``(n, 6, 3)`` of the six words (``nan`` where a word does not exist).

    Parameters
    ----------
    starts, goals
        ``(n, 3)`` poses ``(x, y, theta)`` (m, m, rad).
    radius
        Turning radius of the arcs, m: one for all, or ``(n,)``, one per segment.

    Returns
    -------
    numpy.ndarray
        For arcs the entry is the turning angle (rad), for the straight piece its length
        divided by ``radius``; multiply by ``radius`` for metres. Words in the order of
        :data:`WORDS`; a word exists when ``p^2 >= -1e-12`` (straight piece) or the
        cosine lies in ``[-1, 1]`` (three arcs).
    """
    frame = _frame(goals[:, 0] - starts[:, 0], goals[:, 1] - starts[:, 1], starts[:, 2], goals[:, 2], radius,
                   _mod2pi)
    out = np.full((len(starts), 6, 3), np.nan)
    for k, (first, middle, last, test) in enumerate(_words(*frame, _mod2pi)):
        ok = test >= -1e-12 if k < 4 else np.abs(test) <= 1
        out[ok, k] = np.column_stack([first, middle, last])[ok]
    return out


def _dubins_length_numpy(x, y, theta, goal: tuple[float, float, float], radius: float) -> np.ndarray:
    """Length (m) of the shortest forward path with curvature ``<= 1 / radius`` to ``goal``.

    The Dubins distance (the shortest of the six words), vectorised over the start poses
    ``(x, y, theta)``. It bounds the length of every forward path of bounded curvature
    from below (the lattice planner's heuristic relies on it), so the closed forms are
    guarded so that round-off can only shorten a word, never lengthen it:

    * turn angles within ``1e-6`` rad below a full turn count as (slightly negative)
      zero turns, so a path leaving or arriving straight along its line is not charged a
      spurious loop;
    * LSL and RSR with a straight piece below ``1e-6`` radii (coincident turning
      circles, where the tangent direction is ill-conditioned) are the single arc
      ``mod(beta - alpha)`` resp. ``mod(alpha - beta)``, and existence tests are relaxed
      by ``1e-9`` (``p^2`` of a single arc rounds to about ``-1e-16``).

    Parameters
    ----------
    x, y, theta
        Start poses (m, m, rad), broadcast together.
    goal
        Goal pose ``(x, y, theta)``.
    radius
        Smallest turning radius, m.

    Returns
    -------
    numpy.ndarray
        The lengths, m, in the broadcast shape of the start poses.
    """
    gx, gy, gth = goal
    x, y, theta = np.broadcast_arrays(*(np.asarray(v, dtype=float) for v in (x, y, theta)))
    frame = _frame(gx - x, gy - y, theta, gth, radius, lambda a: np.mod(a, TWO_PI))
    alpha, beta = frame[1], frame[2]
    exists, tiny = 1e-9, 1e-6

    def turn(a):  # mod 2 pi into [-tiny, 2 pi - tiny)
        return np.mod(a + tiny, TWO_PI) - tiny

    best = np.full(x.shape, np.inf)
    singles = (beta - alpha, alpha - beta)  # LSL, RSR with coincident circles: one arc
    for k, (first, middle, last, test) in enumerate(_words(*frame, turn)):
        if k < 2:
            length = np.where(middle < tiny, turn(singles[k]) + middle, first + middle + last)
        else:
            length = first + middle + last
        ok = test >= -exists if k < 4 else np.abs(test) <= 1 + exists
        best = np.fmin(best, np.where(ok, length, np.inf))
    return np.maximum(best, 0.0) * radius
