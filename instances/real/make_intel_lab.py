"""Write ``instances/real/intel_lab.json`` from the Intel Berkeley Research Lab mote positions.

The 54 Mica2Dot motes of the Intel Lab Data deployment (28 Feb - 5 Apr 2004) become the
sensors; eight robots wait at docking points on the walls of the 40.5 m x 31 m floor. Every
choice is a constant below and is explained in ``instances/README.md``. The script is
deterministic (no randomness): running it again rewrites the committed file byte for byte.

Usage (from the repository root)::

    python instances/real/make_intel_lab.py [--source FILE] [--out FILE]

``--source`` defaults to ``instances/real/intel-lab-mote-locs.txt``, a verbatim copy of the
data set's ``mote_locs.txt`` (columns: mote id, x, y in metres, from the upper right corner
of the lab). Bad source rows are reported with file, line and reason (exit status 2).
"""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent
DEFAULT_SOURCE = HERE / "intel-lab-mote-locs.txt"
DEFAULT_OUT = HERE / "intel_lab.json"

#: The floor, metres, in the data set's frame (every mote lies in [0, W] x [0, H]).
FLOOR_WIDTH_M = 40.5
FLOOR_HEIGHT_M = 31.0
#: Expected header and number of motes of the published file.
HEADER = ("moteid", "x_location", "y_location")
N_MOTES = 54

#: Docking points: three along each long wall (at 1/6, 1/2 and 5/6 of its length) and one
#: at the middle of each short wall, counter-clockwise from the lower left; each robot faces
#: into the room, perpendicular to its wall. Pairwise at least 13.5 m apart.
DOCKS = (
    (FLOOR_WIDTH_M / 6, 0.0, math.pi / 2),
    (FLOOR_WIDTH_M / 2, 0.0, math.pi / 2),
    (5 * FLOOR_WIDTH_M / 6, 0.0, math.pi / 2),
    (FLOOR_WIDTH_M, FLOOR_HEIGHT_M / 2, math.pi),
    (5 * FLOOR_WIDTH_M / 6, FLOOR_HEIGHT_M, -math.pi / 2),
    (FLOOR_WIDTH_M / 2, FLOOR_HEIGHT_M, -math.pi / 2),
    (FLOOR_WIDTH_M / 6, FLOOR_HEIGHT_M, -math.pi / 2),
    (0.0, FLOOR_HEIGHT_M / 2, 0.0),
)
#: Most motes one robot reads in one tour: 8 robots x 8 = 64 >= 54 motes, with room for the
#: Voronoi rebalancing; no group table exceeds 8 sensors (109,601 actions).
M_MAX = 8
#: Robot-to-robot radio range, metres (the motes' CC1000 radio, indoors): see instances/README.md.
COMM_RANGE_M = 12.0
NAME = "intel_lab"


def read_motes(path: Path) -> list[tuple[int, float, float]]:
    """``(mote id, x, y)`` rows of ``path``, checked: header, count, ids, duplicates, floor.

    Raises
    ------
    mes_bench.errors.InputError
        Listing every bad row (file, ``line N`` and the reason).
    """
    from mes_bench.errors import InputError, Issue

    try:
        lines = path.read_text(encoding="utf-8").splitlines()
    except (OSError, UnicodeDecodeError) as exc:
        raise InputError(path, [Issue("(file)", f"cannot read: {exc}")]) from None
    issues: list[Issue] = []
    if not lines or tuple(lines[0].split()) != HEADER:
        issues.append(Issue("line 1", f"expected the header {' '.join(HEADER)!r}, got {lines[0] if lines else ''!r}"))
    motes: list[tuple[int, float, float]] = []
    first_line: dict[int, int] = {}
    first_point: dict[tuple[float, float], int] = {}
    for k, line in enumerate(lines[1:], start=2):
        parts = line.split()
        if not parts:
            issues.append(Issue(f"line {k}", "blank line"))
            continue
        if len(parts) != 3:
            issues.append(Issue(f"line {k}", f"expected 3 columns (mote id, x, y), got {len(parts)}: {line!r}"))
            continue
        try:
            mote, x, y = int(parts[0]), float(parts[1]), float(parts[2])
        except ValueError:
            issues.append(Issue(f"line {k}", f"expected an integer id and two numbers, got {line!r}"))
            continue
        if not (math.isfinite(x) and math.isfinite(y)):
            issues.append(Issue(f"line {k}", f"coordinates must be finite, got {line!r}"))
            continue
        if mote in first_line:
            issues.append(Issue(f"line {k}", f"mote {mote} already given on line {first_line[mote]}"))
            continue
        if (x, y) in first_point:
            issues.append(Issue(f"line {k}", f"mote {mote} is at the same point as the mote on line "
                                             f"{first_point[(x, y)]}"))
            continue
        if not (0.0 <= x <= FLOOR_WIDTH_M and 0.0 <= y <= FLOOR_HEIGHT_M):
            issues.append(Issue(f"line {k}", f"mote {mote} at ({x}, {y}) lies outside the "
                                             f"{FLOOR_WIDTH_M} m x {FLOOR_HEIGHT_M} m floor"))
            continue
        first_line[mote], first_point[(x, y)] = k, k
        motes.append((mote, x, y))
    if not issues and sorted(m for m, _, _ in motes) != list(range(1, N_MOTES + 1)):
        issues.append(Issue("(file)", f"expected motes 1..{N_MOTES}, got {len(motes)} motes "
                                      f"({sorted(m for m, _, _ in motes)})"))
    if issues:
        raise InputError(path, issues)
    return motes


def build(source: Path = DEFAULT_SOURCE):
    """The validated :class:`mes_bench.instance.Instance` (no file is written)."""
    from mes_bench.instance import SCHEMA_VERSION, parse_instance

    motes = read_motes(source)
    data = {
        "schema_version": SCHEMA_VERSION,
        "name": NAME,
        "robots": [{"id": f"A{i + 1}", "x": round(x, 4), "y": round(y, 4), "theta": round(theta, 4)}
                   for i, (x, y, theta) in enumerate(DOCKS)],
        "sensors": [{"id": f"T{mote}", "x": x, "y": y} for mote, x, y in motes],
        "m_max": M_MAX,
        "comm_range": COMM_RANGE_M,
    }
    return parse_instance(data, source=f"{NAME} built from {source}")


def main(argv: list[str] | None = None) -> int:
    from mes_bench.errors import InputError
    from mes_bench.fileio import atomic_write_text
    from mes_bench.instance import load_instance

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--source", type=Path, default=DEFAULT_SOURCE, help="mote positions (moteid x y)")
    parser.add_argument("--out", type=Path, default=DEFAULT_OUT, help="instance JSON to write")
    args = parser.parse_args(argv)
    try:
        inst = build(args.source)
    except InputError as exc:
        print(f"make_intel_lab: error: {exc}", file=sys.stderr)
        return 2
    atomic_write_text(args.out, inst.to_json())
    load_instance(args.out)  # what was written reads back as a valid instance
    print(f"wrote {args.out}: {inst.n_robots} robots, {inst.n_sensors} sensors, m_max {inst.m_max}, "
          f"comm_range {inst.comm_range} m")
    return 0


if __name__ == "__main__":
    sys.exit(main())
