"""Where a number came from: package versions, Python, machine and git commit."""

from __future__ import annotations

import datetime as _dt
import os
import platform
import subprocess
import sys
from functools import lru_cache
from importlib import metadata
from pathlib import Path

from mes_bench import __version__

PACKAGES = ("numpy", "scipy", "pandas", "cvxpy", "highspy", "casadi", "pydantic", "matplotlib")


def package_versions() -> dict[str, str]:
    out = {"mes-bench": __version__}
    for name in PACKAGES:
        try:
            out[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            out[name] = "not installed"
    return out


@lru_cache(maxsize=1)
def git_commit() -> str:
    """Commit of the mes-bench checkout (``+dirty`` if it has uncommitted changes), else ``unknown``.

    Changes under ``reports/`` do not count: the committed reports are this code's outputs,
    and a study rewrites its own before it renders the page that names the commit.
    """
    here = Path(__file__).resolve().parent
    try:
        sha = subprocess.run(["git", "-C", str(here), "rev-parse", "HEAD"], capture_output=True,
                             text=True, timeout=5, check=True).stdout.strip()
        dirty = subprocess.run(["git", "-C", str(here), "status", "--porcelain", "--untracked-files=no", "--",
                                ":(top)", ":(top,exclude)reports"],
                               capture_output=True, text=True, timeout=5, check=True).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        return "unknown"
    return sha[:12] + ("+dirty" if dirty else "")


@lru_cache(maxsize=1)
def cpu_model() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.lower().startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def machine() -> str:
    return f"{platform.system()} {platform.machine()}, {cpu_model()}, {os.cpu_count()} CPUs"


def provenance() -> dict[str, str]:
    """Flat provenance record, repeated on every results row."""
    return {
        "mes_bench_version": __version__,
        "git_commit": git_commit(),
        "python": platform.python_version(),
        "machine": machine(),
        "versions": ";".join(f"{k}={v}" for k, v in package_versions().items()),
    }


def now_utc() -> str:
    return _dt.datetime.now(_dt.timezone.utc).strftime("%Y-%m-%dT%H:%M:%SZ")


#: Arguments of the current ``mes-bench`` invocation (set by :func:`mes_bench.cli.main`).
ARGV: list[str] | None = None


def command_line() -> str:
    """The ``mes-bench ...`` command being run (for reports)."""
    args = ARGV if ARGV is not None else sys.argv[1:]
    return " ".join(["mes-bench", *args])
