"""Training one network on datasets labelled in tables of different coarseness: CamVid's 11
classes and IDD Lite's 7 level-1 classes, whose "far objects" hold CamVid's building and tree.

A pixel of the coarse dataset says only that its class is one of a group of the network's
classes. Its training id is the network's class when the group has one member (IDD's sky is
CamVid's sky), else ``K + g`` for the g-th group of several members; the segmentation loss
reads such a pixel as the log of its group's summed probability (a partial label:
``-log sum_{k in group} p_k``, :func:`selseg.losses.weighted_ce.weighted_cross_entropy`), which
is the ordinary cross-entropy for a one-member group. The network keeps the fine classes and
learns the coarse domain's frames.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch
from torch.utils.data import Dataset

from selseg.conventions import IGNORE_INDEX, UNLABELLED_NOT_OOD
from selseg.data.class_map import ClassMap
from selseg.data.errors import DatasetError


@dataclass(frozen=True)
class LabelGroups:
    """The groups of several network classes that the coarse datasets of one training label.

    ``groups[g]`` holds the network train ids of training id ``num_classes + g``; ``names[g]``
    names it (``"far_objects (building+tree)"``)."""

    num_classes: int
    groups: tuple[tuple[int, ...], ...] = ()
    names: tuple[str, ...] = ()

    @classmethod
    def of(cls, num_classes: int, class_maps: list[ClassMap]) -> "LabelGroups":
        groups, names = [], []
        for class_map in class_maps:
            for target, members in _members(class_map).items():
                if len(members) > 1 and members not in groups:
                    groups.append(members)
                    names.append(f"{class_map.target.class_names[target]} "
                                 f"({'+'.join(class_map.source.class_names[m] for m in members)})")
        if num_classes + len(groups) >= UNLABELLED_NOT_OOD:
            raise DatasetError(f"{num_classes} classes and {len(groups)} label groups exceed the uint8 training ids")
        return cls(num_classes, tuple(groups), tuple(names))

    @property
    def num_ids(self) -> int:
        """Training ids in use: the classes, then the groups."""
        return self.num_classes + len(self.groups)

    def training_ids(self, class_map: ClassMap) -> np.ndarray:
        """[T] the training id of each target class of ``class_map``."""
        ids = np.empty(class_map.target.num_classes, dtype=np.int64)
        for target, members in _members(class_map).items():
            ids[target] = members[0] if len(members) == 1 else self.num_classes + self.groups.index(members)
        return ids

    def lookup(self, class_map: ClassMap, void_is_ood: bool) -> np.ndarray:
        """A 256-entry uint8 table: the coarse dataset's train id -> training id; its void
        (IGNORE_INDEX) stays void when ``void_is_ood``, else becomes UNLABELLED_NOT_OOD."""
        table = np.full(256, IGNORE_INDEX if void_is_ood else UNLABELLED_NOT_OOD, dtype=np.uint8)
        ids = self.training_ids(class_map)
        table[: len(ids)] = ids
        return table

    @staticmethod
    def lookup_void_not_ood() -> np.ndarray:
        """A 256-entry table keeping train ids and making void UNLABELLED_NOT_OOD."""
        table = np.arange(256, dtype=np.uint8)
        table[IGNORE_INDEX] = UNLABELLED_NOT_OOD
        return table

    def pixel_counts(self, class_map: ClassMap, counts: torch.Tensor) -> torch.Tensor:
        """[num_ids] the coarse dataset's [T] class pixel counts at their training ids."""
        out = torch.zeros(self.num_ids, dtype=torch.float64)
        out.index_add_(0, torch.from_numpy(self.training_ids(class_map)), counts.double())
        return out


def _members(class_map: ClassMap) -> dict[int, tuple[int, ...]]:
    """Target class -> the source (network) classes it holds, in train-id order."""
    out: dict[int, list[int]] = {t: [] for t in range(class_map.target.num_classes)}
    for source, target in enumerate(class_map.assignment):
        if target >= 0:
            out[target].append(source)
    return {t: tuple(m) for t, m in out.items()}


class CoarselyLabelled(Dataset):
    """Items of ``dataset`` (labels in a coarse table) with their labels as training ids."""

    def __init__(self, dataset, lookup: np.ndarray) -> None:
        self.dataset = dataset
        self._lookup = torch.from_numpy(lookup)

    def __len__(self) -> int:
        return len(self.dataset)

    def __getitem__(self, index: int) -> dict:
        item = dict(self.dataset[index])
        item["seg"] = self._lookup[item["seg"].long()]
        return item
