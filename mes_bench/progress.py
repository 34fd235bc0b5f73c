"""Progress bars on stderr (rich), or nothing when disabled.

One bar per stage, started with the stage's total, which must be known before the stage
starts, and advanced once per item the stage writes or finishes (an action table, a cell of
``cells.jsonl``). A stage may carry a note saying what its count is in terms of what the user
sees afterwards (for example how many rows of ``results.csv`` its cells make).
"""

from __future__ import annotations


class Progress:
    """``with Progress() as p: p.start("cells", n, note=...); p.advance("what finished")``.

    ``counts`` records, per stage label, ``[advanced, total]`` whether or not a bar is shown,
    so callers and tests can check that every stage ended at its total.
    """

    def __init__(self, enabled: bool = True):
        self.enabled = enabled
        self._bar = None
        self._task = None
        self._label = None
        self.counts: dict[str, list[int]] = {}

    def __enter__(self) -> "Progress":
        if self.enabled:
            from rich.console import Console
            from rich.progress import (BarColumn, MofNCompleteColumn, Progress as RichProgress,
                                       TextColumn, TimeElapsedColumn, TimeRemainingColumn)

            self._bar = RichProgress(
                TextColumn("[bold]{task.fields[label]}"), BarColumn(), MofNCompleteColumn(),
                TextColumn("{task.fields[note]}"),
                TimeElapsedColumn(), TextColumn("eta"), TimeRemainingColumn(),
                TextColumn("{task.description}"),
                console=Console(stderr=True), transient=False)
            self._bar.__enter__()
        return self

    def start(self, label: str, total: int, note: str = "") -> None:
        """Start the stage ``label`` of ``total`` items (``note``: what the count means, shown beside it)."""
        total = int(total)
        if total < 0:
            raise ValueError(f"a stage's total must be >= 0, got {total}")
        self._label = label
        self.counts[label] = [0, total]
        if self._bar is not None:
            self._task = self._bar.add_task("", total=total, label=label, note=note)

    def note(self, text: str) -> None:
        """Replace the current stage's note."""
        if self._bar is not None and self._task is not None:
            self._bar.update(self._task, note=text)

    def advance(self, description: str = "") -> None:
        """One more item of the current stage is done (``description``: which)."""
        if self._label is not None:
            self.counts[self._label][0] += 1
        if self._bar is not None and self._task is not None:
            self._bar.update(self._task, advance=1, description=description)

    def __exit__(self, *exc) -> None:
        if self._bar is not None:
            self._bar.__exit__(*exc)
