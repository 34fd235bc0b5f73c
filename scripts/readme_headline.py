"""Write the README's headline table from the committed reports (``mes_bench.report.headline``).

Usage: ``python scripts/readme_headline.py [--check]``. Without ``--check`` the table between the
README's headline markers is replaced; with it nothing is written and the exit code is 1 when the
README's table is not what the reports give. Run it in the commit that regenerates a report.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from mes_bench.report.headline import HeadlineError, headline_table, readme_section, with_headline  # noqa: E402


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--check", action="store_true", help="only check; exit 1 when the README's table is stale")
    args = ap.parse_args(argv)
    readme = ROOT / "README.md"
    try:
        text = readme.read_text(encoding="utf-8")
        table = headline_table(ROOT)
        if args.check:
            if readme_section(text) != table:
                print("README.md: the headline table is not what the committed reports give; "
                      "run python scripts/readme_headline.py", file=sys.stderr)
                return 1
            return 0
        new = with_headline(text, table)
    except HeadlineError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    if new != text:
        readme.write_text(new, encoding="utf-8")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
