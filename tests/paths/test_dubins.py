"""The compiled Dubins words and lengths against their numpy reference forms."""

from __future__ import annotations

import numpy as np
import pytest

from mes_bench.paths import dubins as D
from tests import reference_dubins as R


def _poses(seed: int, n: int = 20000):
    """Random start and goal poses with the edge cases of the closed forms mixed in:
    coincident points, goals straight ahead along the start heading, identical poses,
    headings far outside [0, 2 pi)."""
    rng = np.random.default_rng(seed)
    S = np.c_[rng.uniform(-10, 10, (n, 2)), rng.uniform(-20, 20, n)]
    G = np.c_[rng.uniform(-10, 10, (n, 2)), rng.uniform(-20, 20, n)]
    k = n // 10
    S[:k, :2] = G[:k, :2]
    ahead = slice(k, 2 * k)
    S[ahead, 2] = np.arctan2(G[ahead, 1] - S[ahead, 1], G[ahead, 0] - S[ahead, 0])
    G[ahead, 2] = S[ahead, 2]
    S[2 * k:3 * k] = G[2 * k:3 * k]
    return S, G, rng.uniform(0.3, 4.0, n)


@pytest.mark.parametrize("seed", [0, 1])
def test_compiled_words_equal_the_numpy_words(seed):
    S, G, r = _poses(seed)
    ref = R._dubins_words_numpy(S, G, r)
    got = D.dubins_words(S, G, r)
    assert got.shape == ref.shape == (len(S), 6, 3)
    assert np.array_equal(np.isnan(got), np.isnan(ref))  # the same words exist
    assert np.nanmax(np.abs(got - ref)) <= 1e-9
    # one radius for all broadcasts as in the numpy form
    np.testing.assert_allclose(D.dubins_words(S[:50], G[:50], 1.5), R._dubins_words_numpy(S[:50], G[:50], 1.5),
                               atol=1e-9)


@pytest.mark.parametrize("radius", [0.4, 2.5])
def test_compiled_length_equals_the_numpy_length_and_broadcasts(radius):
    S, G, _ = _poses(3)
    goal = (G[:, 0], G[:, 1], G[:, 2])
    ref = R._dubins_length_numpy(S[:, 0], S[:, 1], S[:, 2], goal, radius)
    got = D.dubins_length(S[:, 0], S[:, 1], S[:, 2], goal, radius)
    np.testing.assert_allclose(got, ref, rtol=0, atol=1e-9)
    assert np.all(got >= np.hypot(G[:, 0] - S[:, 0], G[:, 1] - S[:, 1]) - 1e-9)  # never below the distance
    # the lattice planner's use: a grid of start points against a row of goal headings
    px, py = S[:7, 0], S[:7, 1]
    th = np.linspace(-np.pi, np.pi, 5)
    grid = D.dubins_length(px[:, None], py[:, None], th[None, :], (1.0, 2.0, 0.3), radius)
    assert grid.shape == (7, 5)
    np.testing.assert_allclose(grid, R._dubins_length_numpy(px[:, None], py[:, None], th[None, :], (1.0, 2.0, 0.3),
                                                            radius), atol=1e-9)
