"""Small file helpers: writes that never leave a half-written file behind."""

from __future__ import annotations

import os
import stat
import tempfile
from pathlib import Path


def atomic_write_text(path: str | Path, text: str) -> None:
    """Write ``text`` to ``path`` via a temporary file and an atomic rename."""
    atomic_write_bytes(path, text.encode("utf-8"))


def current_umask() -> int:
    """The process umask (read from ``/proc/self/status`` where it is, else set and restored)."""
    try:
        with open("/proc/self/status", encoding="ascii") as f:
            for line in f:
                if line.startswith("Umask:"):
                    return int(line.split()[1], 8)
    except (OSError, ValueError, IndexError):
        pass
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


def atomic_write_bytes(path: str | Path, data: bytes) -> None:
    """Write ``data`` to ``path`` via a temporary file and an atomic rename.

    The file gets the permissions a plain ``open(path, "w")`` would give it: those of the
    file it replaces, else ``0o666`` less the umask (``tempfile`` alone would leave 0600).
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    try:
        mode = stat.S_IMODE(os.stat(path).st_mode)
    except OSError:
        mode = 0o666 & ~current_umask()
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(data)
            os.fchmod(f.fileno(), mode)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def output_file_problem(path: str | Path) -> str | None:
    """Why a file cannot be written at ``path`` (checked before any work), or ``None``.

    The folder must exist and take a new file (a temporary file is created and removed,
    the only test that holds for every user, root included); an existing ``path`` must be
    a regular file (never a folder, ``/dev/null``, a pipe or a socket).
    """
    path = Path(path)
    folder = path.parent
    try:
        if not folder.exists():
            return f"folder {folder} does not exist"
        if not folder.is_dir():
            return f"{folder} is not a folder"
        if path.is_dir():
            return "is a folder; expected a file name"
        if path.exists() and not path.is_file():
            return "exists and is not a regular file"
        fd, tmp = tempfile.mkstemp(dir=folder, prefix=f".{path.name}.", suffix=".probe")
    except OSError as exc:
        return f"cannot write in folder {folder}: {(exc.strerror or str(exc)).lower()}"
    os.close(fd)
    Path(tmp).unlink(missing_ok=True)
    return None
