"""Errors raised for bad user input.

Every message names the file, the field path and the reason, so a user can fix the
input without reading code. The CLI prints ``str(error)`` and exits with status 2.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path


@dataclass(frozen=True)
class Issue:
    """One problem found in one input file.

    Parameters
    ----------
    field
        Dotted path of the offending field, e.g. ``robots[1].theta``; ``"(file)"``
        for problems with the file as a whole (unreadable, malformed JSON).
    reason
        What is wrong and, where it helps, what is allowed.
    """

    field: str
    reason: str


class InputError(ValueError):
    """Bad user input: one or more :class:`Issue` found in one file."""

    def __init__(self, source: str | Path, issues: list[Issue]):
        self.source = str(source)
        self.issues = list(issues)
        super().__init__(self._format())

    def _format(self) -> str:
        source = _one_line(self.source)
        lines = [f"{source}: {_one_line(i.field)}: {_one_line(i.reason)}" for i in self.issues]
        return "\n".join(lines)


def _one_line(text: str) -> str:
    """``text`` with control and line-break characters escaped: one issue, one line."""
    if text.isprintable():
        return text
    return "".join(ch if ch.isprintable() else ch.encode("unicode_escape").decode("ascii") for ch in text)


class TooLargeError(ValueError):
    """A requested computation exceeds a documented size limit."""


class InputErrors(ValueError):
    """Several files with bad input; ``str()`` lists every issue of every file."""

    def __init__(self, errors: list[InputError]):
        self.errors = list(errors)
        super().__init__("\n".join(str(e) for e in self.errors))
