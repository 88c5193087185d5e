"""Progress of long jobs, as the library reports it: a callback ``progress(what, done, total)``
called after each unit of work (``done`` of ``total`` items of the step ``what``; ``total``
0 where it is not known). The library
prints nothing itself; the command line turns the calls into a progress bar on stderr."""

from __future__ import annotations

from collections.abc import Callable, Iterable, Iterator
from typing import TypeVar

ProgressCallback = Callable[[str, int, int], None]

T = TypeVar("T")


def tracked(items: Iterable[T], what: str, total: int, progress: ProgressCallback | None,
            size=lambda item: 1) -> Iterator[T]:
    """Yields ``items``, reporting ``done`` (the sum of ``size(item)`` so far) after each one."""
    done = 0
    if progress is not None:
        progress(what, 0, total)
    for item in items:
        yield item
        done += size(item)
        if progress is not None:
            progress(what, done, total)
