"""A labelled segmentation dataset as a list of (image, label map) file pairs: reading,
mapping raw ids to train ids, and validating. Each official layout (``segnet_layout``,
``cityscapes``, ``bdd100k``, ``wilddash``) only finds its pairs."""

from __future__ import annotations

import copy
import zlib
from collections import Counter
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

import numpy as np
import torch
from torch.utils.data import DataLoader, Dataset

from selseg.data.class_table import ClassTable
from selseg.data.errors import DatasetError
from selseg.data.image_io import image_size, list_images, read_label, read_rgb


@dataclass(frozen=True)
class LabelledPair:
    image: Path
    label: Path


def by_stem(paths: list[Path], cut: int = 0) -> dict[str, Path]:
    """``stem[:len - cut]`` -> file; two files of one stem (``X.jpg`` and ``X.png``) are an
    error naming both, not a silent choice."""
    out: dict[str, Path] = {}
    for p in paths:
        key = p.stem[: len(p.stem) - cut]
        if key in out:
            raise DatasetError(f"{out[key]} and {p}: two files for one frame {key!r}; keep one")
        out[key] = p
    return out


def size_histogram(sizes) -> dict[str, int]:
    """(H, W) sizes -> ``{"HxW": count}``, most common first."""
    return dict(Counter(f"{int(h)}x{int(w)}" for h, w in sizes).most_common())


def by_group_and_suffix(folder: Path, suffix: str, extensions: tuple[str, ...], *, every_file_matches: bool,
                        frame_name: str, group: str, layout: str) -> dict[str, Path]:
    """``GROUP/NAME`` -> file, for the files ``folder/GROUP/NAME{suffix}{ext}`` of a layout whose
    frames lie one folder level down (Cityscapes' cities, IDD's sequences). With
    ``every_file_matches`` another image file there is an error (``frame_name``: what a file
    should be, e.g. "a Cityscapes frame name"); two files of one frame are one too."""
    found: dict[str, Path] = {}
    for path in list_images(folder, recursive=True, extensions=extensions):
        rel = path.relative_to(folder)
        stem = path.name[: -len(path.suffix)]
        if not stem.endswith(suffix):
            if every_file_matches:
                raise DatasetError(f"{path}: not {frame_name} (expected {group.upper()}/NAME{suffix}{extensions[0]}); "
                                   f"the layout is\n{layout}")
            continue
        if len(rel.parts) != 2:
            raise DatasetError(f"{path}: expected {folder}/{group.upper()}/NAME{suffix}{path.suffix} (one {group} "
                               "folder level)")
        key = f"{rel.parts[0]}/{stem[: -len(suffix)]}"
        if key in found:
            raise DatasetError(f"{found[key]} and {path}: two files for one frame {key!r}; keep one")
        found[key] = path
    return found


def pair_by_key(images: dict[str, Path], labels: dict[str, Path], image_dir: Path, label_dir: Path) -> list[LabelledPair]:
    """Pairs of files that share a key (sorted by key); any file without its partner is an
    error that lists the first few of each kind."""
    if not images:
        raise DatasetError(f"{image_dir}: no images found")
    missing = sorted(set(images) - set(labels))
    orphans = sorted(set(labels) - set(images))
    if missing or orphans:
        raise DatasetError(
            f"{image_dir} has {len(images)} images and {label_dir} has {len(labels)} label maps; "
            f"images without labels: {missing[:5]}{'...' if len(missing) > 5 else ''}; "
            f"labels without images: {orphans[:5]}{'...' if len(orphans) > 5 else ''}")
    return [LabelledPair(images[k], labels[k]) for k in sorted(images)]


# fixed divisions of one labelled split into parts (for a domain whose other splits are not at
# hand: IDD Lite's train split), each by the CRC32 of its salt and the frame group:
# - "val" / "test": a validation third and a test two thirds (the shifted-domain test sets)
# - "zoo-train" / "zoo-val" / "zoo-test": 65% to train on, 10% to choose settings on, 25% held
#   out as the shipped networks' test part (configs/zoo/); never trained on
VALIDATION_SHARE = 1 / 3
DIVISIONS = {"part": (("val", VALIDATION_SHARE), ("test", 1 - VALIDATION_SHARE)),
             "zoo": (("zoo-test", 0.25), ("zoo-val", 0.1), ("zoo-train", 0.65))}
PARTS = tuple(name for parts in DIVISIONS.values() for name, _ in parts)


def part_of(group: str, validation_share: float = VALIDATION_SHARE, division: str = "part") -> str:
    """The part a group of frames (a sequence, or one frame) falls in: by the CRC32 of
    ``division + ":" + group`` modulo 10000, in the division's parts' shares (independent of
    file order and of the machine, and stable when frames are added). ``validation_share``
    sets the "val" share of the default division."""
    bucket = zlib.crc32((division + ":" + group).encode()) % 10000
    parts = DIVISIONS[division] if division != "part" else (("val", validation_share), ("test", 1 - validation_share))
    edge = 0
    for name, share in parts[:-1]:
        edge += round(share * 10000)
        if bucket < edge:
            return name
    return parts[-1][0]


def division_of(part: str) -> str:
    """The division a part name belongs to."""
    for division, parts in DIVISIONS.items():
        if part in (name for name, _ in parts):
            return division
    raise DatasetError(f"part {part!r} must be one of {list(PARTS)}")


class LabelledDataset(Dataset):
    """Items are dicts ``{"image": uint8 [3, H, W], "seg": uint8 [H, W] train ids with void ->
    IGNORE_INDEX, "name": str}`` after ``transform`` (a callable on (image, seg) tensors).
    Decoding, id mapping (one table lookup, no loop over pixels) and the transform run in the
    DataLoader's worker processes.

    Args:
        pairs: the (image, label) files.
        class_table: the raw encoding of the label maps.
        transform: paired transform, or None.
        root, split: where the pairs were found (for messages).
    """

    part_name: str | None = None  # the part of the split (:meth:`part`), None: all of it

    def __init__(self, pairs: list[LabelledPair], class_table: ClassTable, transform=None,
                 root: str | Path = "", split: str = "") -> None:
        self.pairs, self.class_table, self.transform = pairs, class_table, transform
        self.root, self.split = Path(root), split
        self._lookup = class_table.lookup()

    def __len__(self) -> int:
        return len(self.pairs)

    def name_of(self, pair: LabelledPair) -> str:
        """The frame's name in items and in test folders built from it (unique in the split)."""
        return pair.image.stem

    def group_of(self, pair: LabelledPair) -> str:
        """The frames that stand or fall together when a split is divided (:meth:`part`): by
        default each frame alone; a layout of video sequences groups each sequence."""
        return self.name_of(pair)

    def part(self, part: str, validation_share: float = VALIDATION_SHARE) -> "LabelledDataset":
        """The frames of this split in the fixed ``part`` (``val`` or ``test``, see
        :func:`part_of`), whole groups (:meth:`group_of`) on one side."""
        division = division_of(part)
        out = copy.copy(self)
        out.pairs = [p for p in self.pairs if part_of(self.group_of(p), validation_share, division) == part]
        if not out.pairs:
            raise DatasetError(f"{self.root} {self.split}: the {part} part (validation share {validation_share:.3f}) "
                               f"of its {len(self.pairs)} frames is empty")
        out.part_name = part
        return out

    def check_pair(self, pair: LabelledPair, image_size_hw: tuple[int, int], label: np.ndarray) -> None:
        """Image and label of one size, every label id known to the class table."""
        if tuple(image_size_hw) != label.shape:
            raise DatasetError(f"{pair.image} is {tuple(image_size_hw)} (HxW) but its label {pair.label} is {label.shape}")
        unknown = self.class_table.unknown_ids(label)
        if unknown:
            raise DatasetError(
                f"{pair.label}: label ids {unknown} are not in class table {self.class_table.name!r} "
                f"(classes {sorted(self.class_table.raw_ids)}, void {sorted(self.class_table.void_ids)})")

    def raw_id_counts(self, index: int, verify: str = "header") -> tuple[np.ndarray, tuple[int, int]]:
        """([256] pixel count of each raw id, (H, W)) of pair ``index``, after checking it
        (readable, image and label of one size, ids known to the class table)."""
        pair = self.pairs[index]
        label = read_label(pair.label)
        size = image_size(pair.image, verify)
        self.check_pair(pair, size, label)
        return np.bincount(label.ravel(), minlength=256), size

    def scan_raw(self, verify: str = "header", num_workers: int = 0) -> tuple[np.ndarray, dict[str, int]]:
        """([256] raw-id pixel counts over every pair, ``"HxW"`` -> number of frames, most
        common first), each pair validated (see :meth:`raw_id_counts`); ``num_workers``
        processes read the label maps."""
        counts, sizes = np.zeros(256, dtype=np.int64), []
        for c, size in worker_results(_RawCounts(self, verify), num_workers):
            counts += np.asarray(c)
            sizes.append(size)
        return counts, size_histogram(sizes)

    def scan(self, verify: str = "header", num_workers: int = 0, records=None) -> torch.Tensor:
        """Validates every pair and returns the [K] pixel count of each class, for the class
        weights. Reads every label map once; images are checked by header, or decoded in
        full with ``verify="full"``. ``records`` (:class:`~selseg.data.scan_cache.ScanRecords`):
        a scan of the same files recorded earlier is used instead."""
        raw, self.frame_sizes = (self.scan_raw(verify, num_workers) if records is None
                                 else records.scan(self, verify, num_workers))  # "HxW" -> frames, for the crop check
        train = np.bincount(self._lookup, weights=raw, minlength=256).astype(np.int64)
        return torch.from_numpy(train[: self.class_table.num_classes])

    def __getitem__(self, index: int) -> dict:
        pair = self.pairs[index]
        image, label = read_rgb(pair.image), read_label(pair.label)
        self.check_pair(pair, image.shape[:2], label)
        image_t = torch.from_numpy(image).permute(2, 0, 1).contiguous()
        seg_t = torch.from_numpy(self._lookup[label])
        if self.transform is not None:
            image_t, seg_t = self.transform(image_t, seg_t)
        return {"image": image_t, "seg": seg_t, "name": self.name_of(pair)}


class OfficialLayoutDataset(LabelledDataset):
    """One split of a dataset in a documented on-disk layout. Subclasses set
    ``default_class_table`` (the raw encoding of the layout's label maps), ``layout`` (the
    text that errors show), ``splits`` (the labelled ones) and ``find_pairs(root, split)``."""

    default_class_table: str
    layout: str
    splits: tuple[str, ...]
    find_pairs: Callable[[Path, str], list[LabelledPair]]  # a staticmethod of the subclass

    def __init__(self, root: str | Path, split: str, class_table: ClassTable, transform=None) -> None:
        root = Path(root)
        super().__init__(self.find_pairs(root, split), class_table, transform, root, split)


class _RawCounts(Dataset):
    """Per-pair raw-id counts, each pair validated; a bad pair's error is the item."""

    def __init__(self, data: LabelledDataset, verify: str) -> None:
        self.data, self.verify = data, verify

    def __len__(self) -> int:
        return len(self.data)

    def __getitem__(self, index: int) -> tuple[np.ndarray, tuple[int, int]] | DatasetError:
        try:
            return self.data.raw_id_counts(index, self.verify)
        except DatasetError as err:  # returned, so that the message is not buried in a worker traceback
            return err


def worker_results(dataset: Dataset, num_workers: int):
    """The items of ``dataset`` computed in ``num_workers`` processes; an item that is a
    DatasetError is raised here, in the main process, with its own message."""
    for item in DataLoader(dataset, batch_size=None, num_workers=num_workers):
        if isinstance(item, DatasetError):
            raise item
        yield item
