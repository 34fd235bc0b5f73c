"""Small file helpers: writes that never leave a half-written file behind, and output checks.

:func:`output_file_problem` and :func:`output_dir_problem` say why an output location cannot
be used, before any work is done; :class:`OutputWriteError` is a write that failed on the
way (a full disk, an I/O error), with a message that says what was kept.
"""

from __future__ import annotations

import os
import re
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


class OutputWriteError(RuntimeError):
    """An output could not be written (or a log read); the message says what was kept."""

    def __init__(self, path: str | Path, message: str):
        self.path = Path(path)
        super().__init__(message)


def _reason(exc: OSError) -> str:
    return (exc.strerror or str(exc)).lower()


#: Entries of a run folder that must be regular files if they exist, and folders that must be folders
#: (neither may be a symbolic link: a run never writes through one).
RUN_FILES = ("cells.jsonl", "traces.jsonl", "results.csv", "groups.csv", "report.md", "run.json", ".lock",
             ".running")
RUN_FOLDERS = ("figures", "plans")


def open_regular(path: str | Path, mode: str):
    """``open(path, mode)`` for a run folder's own files, refusing to follow a symbolic link or to
    open anything but a regular file (a FIFO, a device, a socket).

    ``mode`` is one of ``"r"``, ``"rb"``, ``"rb+"``, ``"w"``, ``"a"``, ``"a+"`` (text modes UTF-8).
    The file is opened without following a link (``O_NOFOLLOW``) and without blocking on a FIFO
    (``O_NONBLOCK``, cleared once it is known to be a regular file), so a link or a special file
    planted under the name raises :class:`OSError` before a byte is read or written.
    """
    # "w" truncates only once the file is known to be regular (never a planted FIFO or device)
    flags = {"r": os.O_RDONLY, "rb": os.O_RDONLY, "rb+": os.O_RDWR, "w": os.O_WRONLY | os.O_CREAT,
             "a": os.O_WRONLY | os.O_CREAT | os.O_APPEND, "a+": os.O_RDWR | os.O_CREAT | os.O_APPEND}[mode]
    flags |= getattr(os, "O_NOFOLLOW", 0) | getattr(os, "O_NONBLOCK", 0) | getattr(os, "O_CLOEXEC", 0)
    fd = os.open(path, flags, 0o666)
    try:
        if not stat.S_ISREG(os.fstat(fd).st_mode):
            raise OSError(f"{path} is not a regular file")
        if hasattr(os, "set_blocking"):
            os.set_blocking(fd, True)
        if mode == "w":
            os.ftruncate(fd, 0)
    except BaseException:
        os.close(fd)
        raise
    if "b" in mode:
        return os.fdopen(fd, mode)
    return os.fdopen(fd, mode, encoding="utf-8")


def output_dir_problem(path: str | Path, files: tuple[str, ...] = RUN_FILES,
                       folders: tuple[str, ...] = RUN_FOLDERS) -> str | None:
    """Why ``path`` cannot be a run's output folder (checked before any work), or ``None``.

    It must be a folder or not exist yet; if it does not, its nearest existing ancestor must
    be a folder where a new one can be made. Inside, ``files`` that exist must be regular
    files and ``folders`` that exist must be folders. Writing is probed with a temporary file
    (created and removed), the only test that holds for every user, root included.
    """
    path = Path(path)
    try:
        if path.exists() or path.is_symlink():
            if not path.is_dir():
                kind = "a file" if path.is_file() else "not a folder (a device, pipe or socket)"
                return f"is {kind}; expected a folder"
            for name in files:
                p = path / name
                if p.is_symlink():
                    return f"{p} is a symbolic link; a run never writes through one: move it away"
                if p.exists() and not p.is_file():
                    return f"{p} is not a regular file (a folder?); move it away"
            for name in folders:
                p = path / name
                if p.is_symlink():
                    return f"{p} is a symbolic link; a run never writes through one: move it away"
                if p.exists() and not p.is_dir():
                    return f"{p} is not a folder; move it away"
            probe_in = path
        else:
            probe_in = path.parent
            while not probe_in.exists() and probe_in != probe_in.parent:
                probe_in = probe_in.parent
            if not probe_in.is_dir():
                return f"{probe_in} is a file, so no folder can be made under it"
        fd, tmp = tempfile.mkstemp(dir=probe_in, prefix=".mes-bench-", suffix=".probe")
    except OSError as exc:
        return f"cannot write in folder {probe_in if 'probe_in' in locals() else path}: {_reason(exc)}"
    os.close(fd)
    Path(tmp).unlink(missing_ok=True)
    return None


# -- file-name stems -------------------------------------------------------------------------------
def safe_name(name: str) -> str:
    """``name`` as a file-name stem (runs of other characters become ``_``)."""
    return re.sub(r"[^A-Za-z0-9_.-]+", "_", name).strip("._") or "instance"


def figure_stems(names, suffixes=("", "_groups"), reserved=()) -> dict[str, str]:
    """A file-name stem per name such that no two figure files can be the same file.

    ``safe_name`` alone maps ``x/evil``, ``x_evil`` and ``x?evil`` to one stem, and an instance
    ``a``'s ``a_groups.png`` is the map of an instance named ``a_groups``. Here a name that
    ``safe_name`` changes gets a short hash of the name itself (``x_evil-3f2a9c1b``); and if any
    ``stem + suffix`` would still meet another (compared case-insensitively, as on macOS and
    Windows file systems) or a ``reserved`` stem, ``-2``, ``-3``, ... is appended. Names that
    ``safe_name`` keeps are served first (they keep their own stem where they can), lower case
    before upper case among names equal up to case; the result depends only on the set of names.

    Parameters
    ----------
    names
        Instance names (duplicates are one name).
    suffixes
        Every file stem derived from a name (``<stem><suffix>.png``).
    reserved
        Stems used by other figures in the same folder.

    Returns
    -------
    dict
        Name -> stem.
    """
    import hashlib

    taken = {r.casefold() for r in reserved}
    out: dict[str, str] = {}
    order = sorted(set(names), key=lambda n: (safe_name(n) != n, n.casefold(), n.swapcase()))
    for name in order:
        stem = safe_name(name)
        if stem != name:
            stem = f"{stem}-{hashlib.sha1(name.encode('utf-8')).hexdigest()[:8]}"
        candidate, k = stem, 1
        while any((candidate + s).casefold() in taken for s in suffixes):
            k += 1
            candidate = f"{stem}-{k}"
        taken.update((candidate + s).casefold() for s in suffixes)
        out[name] = candidate
    return out
