"""The generic labelled OoD test format: ``IMAGES/NAME.ext`` and ``LABELS/NAME.png`` with the
same stems. Label pixels equal to ``ood_id`` are OoD, ``ignore_id`` is void (excluded from
every metric); every other pixel is in-distribution with its class (train) id, or, with
``ood_only`` (benchmarks labelled 0 / 1 / 255), in-distribution without a class."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch
from torch.utils.data import Dataset

from selseg.conventions import IGNORE_INDEX, IN_DIST, OOD, OOD_LABEL
from selseg.data.errors import DatasetError
from selseg.data.image_io import read_label, read_rgb
from selseg.data.segnet_layout import find_pairs
from selseg.data.transforms import PairedTransform


class LabelledOoDFolder(Dataset):
    """Items ``{"image": uint8 [3, H, W], "seg": train ids (IGNORE_INDEX on OoD and void),
    "ood_target": 0 / 1 / IGNORE_INDEX, "name"}``.

    Args:
        images, labels: the two folders.
        num_classes: K of the model; class ids must be < K (unless ``ood_only``).
        ood_id, ignore_id: the label values of OoD and void pixels.
        ood_only: labels carry no classes (0 = in-distribution).
        resize: (H, W) to resize to (labels nearest), or None.
    """

    def __init__(self, images: str | Path, labels: str | Path, num_classes: int, ood_id: int = OOD_LABEL,
                 ignore_id: int = IGNORE_INDEX, ood_only: bool = False, resize: tuple[int, int] | None = None) -> None:
        if ood_id == ignore_id:
            raise ValueError("ood_id and ignore_id must differ")
        self.pairs = find_pairs(Path(images), Path(labels))
        self.num_classes, self.ood_id, self.ignore_id, self.ood_only = num_classes, ood_id, ignore_id, ood_only
        self.transform = PairedTransform(resize=resize)

    def __len__(self) -> int:
        return len(self.pairs)

    def _check(self, path: Path, label: np.ndarray) -> None:
        present = set(np.flatnonzero(np.bincount(label.ravel(), minlength=256)).tolist())
        allowed = {self.ood_id, self.ignore_id} | ({0} if self.ood_only else set(range(self.num_classes)))
        bad = sorted(present - allowed)
        if bad:
            what = "0 (in-distribution)" if self.ood_only else f"class ids 0-{self.num_classes - 1}"
            raise DatasetError(f"{path}: label values {bad} are neither {what}, the OoD id {self.ood_id} "
                               f"nor the ignore id {self.ignore_id}")

    def __getitem__(self, index: int) -> dict:
        pair = self.pairs[index]
        image, label = read_rgb(pair.image), read_label(pair.label)
        if image.shape[:2] != label.shape:
            raise DatasetError(f"{pair.image} is {image.shape[:2]} (HxW) but its label {pair.label} is {label.shape}")
        self._check(pair.label, label)
        ood = np.full(label.shape, IN_DIST, np.uint8)
        ood[label == self.ood_id] = OOD
        ood[label == self.ignore_id] = IGNORE_INDEX
        seg = np.full(label.shape, IGNORE_INDEX, np.uint8) if self.ood_only else label.copy()
        seg[(label == self.ood_id) | (label == self.ignore_id)] = IGNORE_INDEX
        image_t, both = self.transform(torch.from_numpy(image).permute(2, 0, 1).contiguous(),
                                       torch.from_numpy(np.stack([seg, ood])))
        return {"image": image_t, "seg": both[0], "ood_target": both[1], "name": pair.image.stem}
