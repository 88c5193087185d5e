"""A list of frames to train on, a subset of a labelled split: the frames a labelling queue sent
for labels (``selseg select-for-labelling``'s CSV or JSON) or a plain text file of them.

An entry names a frame by its image path's trailing components (``SEQ/ID_image.jpg`` under
IDD's ``leftImg8bit/train``, the path under the pool a queue was drawn from) or, when no image
path ends so, by the frame's name in the split (``SEQ_ID``: the name its test-set folder files
carry, ``SEQ_ID.png``). Every entry must name exactly one frame of the split, and no frame twice.
"""

from __future__ import annotations

import copy
import csv
import json
from pathlib import Path, PurePosixPath

from selseg.data.errors import DatasetError

QUEUE_COLUMN = "frame"


def read_frame_list(path: str | Path) -> list[str]:
    """The entries of a frame list: ``.csv`` (a ``frame`` column, as a labelling queue), ``.json``
    (a queue's ``{"queue": [{"frame": ...}]}`` or a list of names), else one entry per line
    (blank lines and ``#`` comments skipped)."""
    path = Path(path)
    if not path.is_file():
        raise DatasetError(f"{path}: frame list not found")
    try:
        text = path.read_text(encoding="utf-8")
    except (UnicodeDecodeError, OSError) as err:
        raise DatasetError(f"{path}: not a readable text file ({type(err).__name__})") from None
    suffix = path.suffix.lower()
    if suffix == ".csv":
        rows = list(csv.DictReader(text.splitlines()))
        if not rows or QUEUE_COLUMN not in rows[0]:
            raise DatasetError(f"{path}: a CSV frame list needs a {QUEUE_COLUMN!r} column (a labelling queue's)")
        entries = [row[QUEUE_COLUMN] or "" for row in rows]
    elif suffix == ".json":
        try:
            data = json.loads(text)
        except json.JSONDecodeError as err:
            raise DatasetError(f"{path}: not valid JSON ({err.msg} at line {err.lineno})") from None
        items = data.get("queue") if isinstance(data, dict) else data
        if not isinstance(items, list):
            raise DatasetError(f"{path}: a JSON frame list is a labelling queue ({{'queue': [...]}}) or a list")
        entries = [item.get(QUEUE_COLUMN) if isinstance(item, dict) else item for item in items]
        if not all(isinstance(e, str) for e in entries):
            raise DatasetError(f"{path}: every entry must be a frame name (a string, or a queue row's {QUEUE_COLUMN!r})")
    else:
        entries = [line.strip() for line in text.splitlines()]
        entries = [e for e in entries if e and not e.startswith("#")]
    entries = [e.strip().replace("\\", "/") for e in entries]
    if not entries or not all(entries):
        raise DatasetError(f"{path}: " + ("no frames listed" if not entries else "an entry is empty"))
    return entries


class _FrameIndex:
    """The frames of a split by the trailing components of their image paths (one table per
    number of components asked for) and by name."""

    def __init__(self, dataset) -> None:
        self.parts = [PurePosixPath(p.image.as_posix()).parts for p in dataset.pairs]
        self.by_name: dict[str, list[int]] = {}
        for i, p in enumerate(dataset.pairs):
            self.by_name.setdefault(dataset.name_of(p), []).append(i)
        self.by_tail: dict[int, dict[tuple, list[int]]] = {}

    def find(self, entry: str) -> list[int]:
        parts = PurePosixPath(entry).parts
        if len(parts) not in self.by_tail:
            table: dict[tuple, list[int]] = {}
            for i, p in enumerate(self.parts):
                table.setdefault(p[-len(parts):], []).append(i)
            self.by_tail[len(parts)] = table
        found = self.by_tail[len(parts)].get(parts)
        if found:
            return found
        if len(parts) > 1:
            return []
        return self.by_name.get(entry) or self.by_name.get(PurePosixPath(entry).stem, [])


def only_frames(dataset, entries: list[str], source: str | Path):
    """A copy of a :class:`~selseg.data.labelled.LabelledDataset` holding only the frames
    ``entries`` name (in the split's order); an entry that names no frame, or several, or a frame
    named twice is a DatasetError naming ``source``."""
    chosen: dict[int, str] = {}
    where = f"{dataset.root}/{dataset.split}"
    index = _FrameIndex(dataset)
    for entry in entries:
        found = index.find(entry)
        if not found:
            raise DatasetError(f"{source}: {entry!r} is not a frame of {where} ({len(dataset)} frames; an entry is the "
                               "end of an image path, e.g. SEQ/ID_image.jpg, or a frame name)")
        if len(found) > 1:
            names = [dataset.pairs[i].image.as_posix() for i in found[:3]]
            raise DatasetError(f"{source}: {entry!r} names {len(found)} frames of {where} ({names}...): give more of "
                               "its path")
        if found[0] in chosen:
            raise DatasetError(f"{source}: {entry!r} and {chosen[found[0]]!r} name the same frame "
                               f"{dataset.pairs[found[0]].image}")
        chosen[found[0]] = entry
    out = copy.copy(dataset)
    out.pairs = [dataset.pairs[i] for i in sorted(chosen)]
    return out
