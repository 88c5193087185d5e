"""A training DataLoader that a checkpoint taken in the middle of an epoch can continue.

Lightning restarts an interrupted epoch with a fresh iterator: a new shuffle, drawn from the
random streams as they stood at the checkpoint. A run resumed from a checkpoint inside an epoch
(every CamVid one: 45 steps an epoch, a checkpoint every 100) then trained the rest of that
epoch on another sample of frames than the uninterrupted run: some twice, some not at all.

:class:`ResumableLoader` is a ``_Stateful`` loader, which Lightning stores in its checkpoints
and restores from them (``state_dict`` / ``load_state_dict``). It records each epoch's order of
items as its sampler draws it and how many batches it has handed out; a resumed epoch loads the
rest of the recorded order. Lightning's data fetcher reads no batch ahead of a loader whose
length it knows, so at a checkpoint every batch handed out has been trained on. With the random
streams the module's checkpoint restores (single process, ``num_workers: 0``), the resumed run
trains on the same batches as an uninterrupted one, bit for bit
(``tests/training/test_faults.py``); with loader workers the frames come in the same order and
their augmentation is drawn anew.
"""

from __future__ import annotations

from typing import Any, Iterator

import torch
from torch.utils.data import DataLoader, Sampler


class RecordedOrder(Sampler[int]):
    """The order ``base`` draws for an epoch, drawn when the epoch's first item is asked for
    (as ``base`` itself would) and kept; or, after :meth:`continue_from`, the rest of a recorded
    order, drawing nothing."""

    def __init__(self, base: Sampler[int]) -> None:
        self.base = base
        self.order: list[int] | None = None
        self._replay: tuple[list[int], int] | None = None

    def __len__(self) -> int:
        return len(self.base)

    def continue_from(self, order: list[int], start: int) -> None:
        """The next epoch is ``order[start:]``."""
        self._replay = (order, start)

    def __iter__(self) -> Iterator[int]:
        if self._replay is not None:
            (self.order, start), self._replay = self._replay, None
        else:
            self.order, start = list(self.base), 0
        yield from self.order[start:]


class ResumableLoader(DataLoader):
    """A DataLoader over ``RecordedOrder(sampler)`` whose epoch continues where a checkpoint
    left it (module docstring). Takes DataLoader's arguments; ``sampler`` is required (a
    ``RandomSampler`` draws exactly what ``shuffle=True`` would)."""

    def __init__(self, dataset, *, sampler: Sampler[int], **kwargs: Any) -> None:
        super().__init__(dataset, sampler=RecordedOrder(sampler), **kwargs)
        if self.batch_size is None:
            raise ValueError("ResumableLoader needs a batch_size: it resumes whole batches")
        self._handed_out = 0  # batches of the running epoch handed out
        self._resuming = False

    def state_dict(self) -> dict[str, Any]:
        """The running epoch: its recorded order and the number of batches handed out. Empty
        before the first epoch and once an epoch's batches are all handed out."""
        if self.sampler.order is None or self._handed_out >= len(self):
            return {}
        return {"order": torch.tensor(self.sampler.order, dtype=torch.int64), "handed_out": self._handed_out,
                "batch_size": self.batch_size}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        """The next ``iter`` continues the epoch of ``state`` after its handed-out batches."""
        if not state:
            return
        order = state["order"].tolist()
        if state["batch_size"] != self.batch_size or len(order) != len(self.sampler) or (
                order and max(order) >= len(self.dataset)):
            raise ValueError(f"the checkpoint's epoch ({len(order)} items of up to index {max(order, default=-1)}, "
                             f"batches of {state['batch_size']}) was not drawn for this training set "
                             f"({len(self.dataset)} items, {len(self.sampler)} an epoch, batches of "
                             f"{self.batch_size})")
        self.sampler.continue_from(order, state["handed_out"] * self.batch_size)
        self._handed_out, self._resuming = state["handed_out"], True

    def __iter__(self) -> Iterator[Any]:
        resuming, self._resuming = self._resuming, False
        if not resuming:
            self._handed_out = 0
        # creating DataLoader's iterator draws a base seed from torch's stream, used only to seed
        # workers; the uninterrupted run drew it at the epoch's start, before the checkpoint, so
        # without workers a resumed epoch puts the stream back (with workers the draw seeds them)
        state = torch.get_rng_state() if resuming and self.num_workers == 0 else None
        batches = super().__iter__()
        if state is not None:
            torch.set_rng_state(state)
        return self._counted(batches)

    def _counted(self, batches: Iterator[Any]) -> Iterator[Any]:
        for batch in batches:
            self._handed_out += 1
            yield batch
