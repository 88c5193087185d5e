"""Labelled datasets in the SegNet/CamVid layout: ``{split}/`` frames and ``{split}annot/``
label PNGs with the same stems (any image extension)."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
from torch.utils.data import Dataset

from selseg.data.class_table import ClassTable
from selseg.data.errors import DatasetError
from selseg.data.image_io import image_size, list_images, read_label, read_rgb


@dataclass(frozen=True)
class LabelledPair:
    image: Path
    label: Path


def find_pairs(image_dir: Path, label_dir: Path) -> list[LabelledPair]:
    """Pairs of image and label files matched by stem; any unmatched file is an error."""
    images = {p.stem: p for p in list_images(image_dir)}
    labels = {p.stem: p for p in list_images(label_dir)}
    if not images:
        raise DatasetError(f"{image_dir}: no images found")
    missing = sorted(set(images) - set(labels))
    orphans = sorted(set(labels) - set(images))
    if missing or orphans:
        raise DatasetError(
            f"{image_dir} has {len(images)} images and {label_dir} has {len(labels)} label maps; "
            f"images without labels: {missing[:5]}{'...' if len(missing) > 5 else ''}; "
            f"labels without images: {orphans[:5]}{'...' if len(orphans) > 5 else ''}")
    return [LabelledPair(images[s], labels[s]) for s in sorted(images)]


class SegNetLayoutDataset(Dataset):
    """One split of a SegNet-layout dataset (CamVid as distributed with SegNet).

    Items are dicts ``{"image": uint8 [3, H, W], "seg": uint8 [H, W] train ids with void ->
    IGNORE_INDEX, "name": str}`` after ``transform`` (a callable on (image, seg) tensors).

    Args:
        root: folder holding ``{split}/`` and ``{split}annot/``.
        split: ``train``, ``val`` or ``test``.
        class_table: the label space of the label PNGs.
        transform: paired transform, or None.
    """

    def __init__(self, root: str | Path, split: str, class_table: ClassTable, transform=None) -> None:
        self.root = Path(root)
        self.split = split
        self.class_table = class_table
        self.transform = transform
        self.pairs = find_pairs(self.root / split, self.root / f"{split}annot")
        self._lookup = class_table.lookup()

    def __len__(self) -> int:
        return len(self.pairs)

    def check_label(self, pair: LabelledPair, label: np.ndarray) -> None:
        unknown = self.class_table.unknown_ids(label)
        if unknown:
            raise DatasetError(
                f"{pair.label}: label ids {unknown} are not in class table {self.class_table.name!r} "
                f"(classes {sorted(self.class_table.raw_ids)}, void {sorted(self.class_table.void_ids)})")

    def scan(self, verify: str = "header") -> torch.Tensor:
        """Validates every pair (readable, same size, known ids) and returns the [K] pixel
        count of each class, for the class weights. Reads every label map once; images are
        checked by header, or decoded in full with ``verify="full"``."""
        counts = np.zeros(256, dtype=np.int64)
        for pair in self.pairs:
            label = read_label(pair.label)
            size = image_size(pair.image, verify)
            if size != label.shape:
                raise DatasetError(f"{pair.image} is {size} (HxW) but its label {pair.label} is {label.shape}")
            self.check_label(pair, label)
            counts += np.bincount(self._lookup[label].ravel(), minlength=256)
        return torch.from_numpy(counts[: self.class_table.num_classes])

    def __getitem__(self, index: int) -> dict:
        pair = self.pairs[index]
        image, label = read_rgb(pair.image), read_label(pair.label)
        if image.shape[:2] != label.shape:
            raise DatasetError(f"{pair.image} is {image.shape[:2]} (HxW) but its label {pair.label} is {label.shape}")
        self.check_label(pair, label)
        image_t = torch.from_numpy(image).permute(2, 0, 1).contiguous()
        seg_t = torch.from_numpy(self._lookup[label])
        if self.transform is not None:
            image_t, seg_t = self.transform(image_t, seg_t)
        return {"image": image_t, "seg": seg_t, "name": pair.image.stem}
