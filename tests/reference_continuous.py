"""Reference energies of the continuous planner, computed by the code before the speed-up.

``tests/data/continuous_reference.npz`` holds the energies that commit b9a1051 (the
free-time pieces and the junction-speed optimisation in numpy, before
:mod:`mes_bench.energy._kernels`) returned for

* ``random``: :data:`N_RANDOM` random segments (:func:`random_segments`) in one
  ``batch`` call of the default continuous planner;
* ``table/<instance>/<group>``: every ``batch`` call made while building the action
  table of each instance under ``instances/`` (each communication group of an instance
  with a ``comm_range``, as ``run`` partitions it by default), concatenated in call order.

Next to each energy array the file keeps the inputs it was computed for (the SHA-256 of
the random segments, which a seeded generator draws bit for bit on any machine; the
start and goal poses of each table's segments as float32, since headings computed with
numpy's trigonometry differ in the last bit between CPUs), so a test tells "the
planner's results changed" from "the segments changed" (a new instance, another
partition). Regenerate with ``python -m tests.reference_continuous``
from the repository root: it overwrites the file with the energies of the code on
``sys.path``, so do that only when the inputs changed and the planner is trusted.
"""

from __future__ import annotations

import hashlib
import math
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
REFERENCE = REPO / "tests" / "data" / "continuous_reference.npz"
N_RANDOM, RANDOM_SEED, RANDOM_SIDE_M = 20_000, 20_260_101, 20.0


def digest(*arrays: np.ndarray) -> str:
    """SHA-256 of float64 arrays (C order), in order."""
    h = hashlib.sha256()
    for a in arrays:
        h.update(np.ascontiguousarray(a, dtype=np.float64).tobytes())
    return h.hexdigest()


def random_segments(n: int = N_RANDOM, seed: int = RANDOM_SEED, side_m: float = RANDOM_SIDE_M):
    """``(starts, goals)`` ``(n, 3)``: uniform positions in a ``side_m`` square, uniform headings."""
    rng = np.random.default_rng(seed)
    xy = rng.uniform(0.0, side_m, size=(2, n, 2))
    th = rng.uniform(-math.pi, math.pi, size=(2, n, 1))
    return np.concatenate([xy[0], th[0]], axis=1), np.concatenate([xy[1], th[1]], axis=1)


def random_batch():
    """``(digest of the inputs, energies)`` of the random segments under the default continuous planner."""
    from mes_bench.energy import DEFAULT_ENERGY
    from mes_bench.paths import ContinuousPlanner

    starts, goals = random_segments()
    return digest(starts, goals), ContinuousPlanner(DEFAULT_ENERGY, 0.5, 1.0).batch(starts, goals)[0]


def table_batches(names=None):
    """``{name: (inputs, energies)}`` over every ``batch`` call of every table.

    ``inputs`` is ``(n, 6)``: each segment's start and goal pose, in call order.

    ``names`` restricts the result to those ``<instance>/<group>`` names (all by default).
    """
    from mes_bench.actions import build_action_table
    from mes_bench.instance import find_instance_files, load_instance
    from mes_bench.partition import split
    from mes_bench.paths import make_planner

    out = {}
    for path in find_instance_files([REPO / "instances"]):
        stem = path.relative_to(REPO / "instances").with_suffix("").as_posix()
        if names is not None and not any(n.startswith(stem + "/") for n in names):
            continue
        inst = load_instance(path)
        units = [(inst, 0)]
        if inst.comm_range is not None:
            units = [(g.instance, g.index) for g in split(inst, boundary_cells=None).groups if g.instance is not None]
        for sub, group in units:
            name = f"{stem}/{group}"
            if names is not None and name not in names:
                continue
            planner = make_planner("continuous", sub)
            inputs, energies = [], []
            batch = planner.batch

            def capture(starts, goals, batch=batch, inputs=inputs, energies=energies):
                result = batch(starts, goals)
                inputs.append(np.concatenate([np.asarray(starts, dtype=float), np.asarray(goals, dtype=float)], axis=1))
                energies.append(np.array(result[0]))
                return result

            planner.batch = capture
            build_action_table(sub, planner, use_cache=False)
            out[name] = (np.concatenate(inputs), np.concatenate(energies))
    return out


def compute() -> dict[str, np.ndarray]:
    """The arrays of the reference file, computed with the code on ``sys.path``."""
    key, energy = random_batch()
    arrays = {"random/sha256": np.array(key), "random/energy": energy}
    for name, (inputs, energy) in table_batches().items():
        arrays[f"table/{name}/inputs"] = inputs.astype(np.float32)
        arrays[f"table/{name}/energy"] = energy
    return arrays


if __name__ == "__main__":
    REFERENCE.parent.mkdir(parents=True, exist_ok=True)
    np.savez_compressed(REFERENCE, **compute())
    print(f"wrote {REFERENCE}")
