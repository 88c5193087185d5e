"""The command line's progress bar: the library's ``progress(what, done, total)`` calls drawn
with rich on stderr (items, items/s, elapsed and remaining time), one line per step; silent
when stderr is not a terminal or with ``--quiet``."""

from __future__ import annotations

import sys
from contextlib import contextmanager

from rich.console import Console
from rich.progress import (BarColumn, MofNCompleteColumn, Progress, ProgressColumn, TextColumn, TimeElapsedColumn,
                           TimeRemainingColumn)
from rich.text import Text


class RateColumn(ProgressColumn):
    """Items per second (rich's own speed column is for bytes)."""

    def render(self, task) -> Text:
        return Text("?/s" if task.speed is None else f"{task.speed:.1f}/s", style="progress.data.speed")


class ProgressBar:
    """A callable ``(what, done, total)`` that keeps one rich task per ``what``; the display
    starts at the first call (so it never sits beside another bar, e.g. Lightning's while a
    training runs before its evaluation)."""

    def __init__(self, stream) -> None:
        self.stream, self.progress, self.tasks = stream, None, {}

    def __call__(self, what: str, done: int, total: int) -> None:
        if self.progress is None:
            columns = (TextColumn("[bold]{task.description}"), BarColumn(), MofNCompleteColumn(), RateColumn(),
                       TimeElapsedColumn(), TextColumn("eta"), TimeRemainingColumn())
            self.progress = Progress(*columns, console=Console(file=self.stream), redirect_stdout=False,
                                     redirect_stderr=False)
            self.progress.start()
        total = total or None  # 0: not known (a video that does not say how many frames it holds)
        if what not in self.tasks:
            self.tasks[what] = self.progress.add_task(what, total=total)
        self.progress.update(self.tasks[what], completed=done, total=total)

    def close(self) -> None:
        if self.progress is not None:
            self.progress.stop()


@contextmanager
def progress_bar(quiet: bool = False, stream=None):
    """Yields a progress callback for the library, or None when there is nothing to draw on."""
    stream = stream if stream is not None else sys.stderr
    if quiet or not stream.isatty():
        yield None
        return
    bar = ProgressBar(stream)
    try:
        yield bar
    finally:
        bar.close()
