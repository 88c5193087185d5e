"""A labelled split of a dataset in its published layout, used as a coverage test set as it
comes, without building a test folder first: ``FORMAT:ROOT:SPLIT`` or ``FORMAT:ROOT:SPLIT:PART``
(e.g. ``idd_lite:../shared/data/idd-lite:train:test``, the test part of IDD Lite's train split).
Every labelled pixel is in-distribution (there are no OoD labels); void stays void."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import torch
from torch.utils.data import Dataset

from selseg.conventions import IGNORE_INDEX, IN_DIST
from selseg.data.errors import DatasetError
from selseg.data.formats import LABELLED_FORMATS, labelled_dataset
from selseg.data.labelled import PARTS
from selseg.data.transforms import PairedTransform


@dataclass(frozen=True)
class SplitSpec:
    format: str
    root: Path
    split: str
    part: str | None = None  # a fixed part of the split (LabelledDataset.part), None: all of it

    def __str__(self) -> str:
        return ":".join([self.format, str(self.root), self.split] + ([self.part] if self.part else []))


def parse_split_spec(text: str) -> SplitSpec:
    """``FORMAT:ROOT:SPLIT[:PART]`` -> :class:`SplitSpec`. The root may hold a colon
    (``C:/data``) unless the split is named like a part (``val``, ``test``) and no part follows:
    then the text is read as ROOT-up-to-the-colon, SPLIT, PART."""
    fmt, _, rest = text.partition(":")
    pieces = rest.rsplit(":", 2)
    part = None
    if len(pieces) == 3 and pieces[2] in PARTS:
        part = pieces.pop()
    if len(pieces) == 3:  # the root held a colon
        pieces = [":".join(pieces[:2]), pieces[2]]
    if fmt not in LABELLED_FORMATS or len(pieces) != 2 or not all(pieces):
        raise DatasetError(f"test set {text!r} must be FORMAT:ROOT:SPLIT or FORMAT:ROOT:SPLIT:PART, FORMAT one of "
                           f"{sorted(LABELLED_FORMATS)}, PART one of {list(PARTS)}")
    return SplitSpec(fmt, Path(pieces[0]), pieces[1], part)


class SplitTestSet(Dataset):
    """Items ``{"image", "seg" (train ids of the format's class table), "ood_target" (in-distribution
    where labelled, IGNORE_INDEX on void), "name"}`` of the split (or part) ``spec``, resized to
    ``resize`` (labels nearest). ``pairs`` and ``class_table`` are the split's."""

    def __init__(self, spec: SplitSpec | str, resize: tuple[int, int] | None = None,
                 class_table: str | None = None) -> None:
        self.spec = parse_split_spec(spec) if isinstance(spec, str) else spec
        data = labelled_dataset(self.spec.format, self.spec.root, self.spec.split, class_table,
                                PairedTransform(resize=resize))
        self.data = data.part(self.spec.part) if self.spec.part else data
        self.pairs, self.class_table = self.data.pairs, self.data.class_table

    def __len__(self) -> int:
        return len(self.data)

    def __getitem__(self, index: int) -> dict:
        item = self.data[index]
        seg = item["seg"]
        ood = torch.where(seg == IGNORE_INDEX, IGNORE_INDEX, IN_DIST).to(torch.uint8)
        return {**item, "ood_target": ood}
