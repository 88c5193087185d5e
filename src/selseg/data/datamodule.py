"""The Lightning DataModule: in-distribution training items paired with OoD images, and the
in-distribution validation split."""

from __future__ import annotations

import lightning as L
import torch
from torch.utils.data import DataLoader

from selseg.data.class_table import ClassTable, get_class_table
from selseg.data.errors import DatasetError
from selseg.data.image_folder import UnlabelledImageFolder
from selseg.data.paired_with_ood import WithOoDImage
from selseg.data.segnet_layout import SegNetLayoutDataset
from selseg.data.transforms import OoDImageTransform, PairedTransform

DATASET_FORMATS = {"segnet": SegNetLayoutDataset}


def build_labelled(data_cfg, split: str, transform=None):
    """The in-distribution split ``split`` described by a DataConfig."""
    fmt = data_cfg.in_dist.format
    if fmt not in DATASET_FORMATS:
        raise DatasetError(f"unknown dataset format {fmt!r}; known: {sorted(DATASET_FORMATS)}")
    table = get_class_table(data_cfg.in_dist.class_table)
    return DATASET_FORMATS[fmt](data_cfg.in_dist.root, split, table, transform)


def eval_transform(data_cfg) -> PairedTransform:
    return PairedTransform(resize=data_cfg.resize)


class SelSegDataModule(L.LightningDataModule):
    """Builds and checks the datasets once, in the constructor, so a wrong path or a bad file
    fails before any training starts.

    Args:
        data_cfg: a :class:`~selseg.config.DataConfig`.
    """

    def __init__(self, data_cfg) -> None:
        super().__init__()
        self.cfg = data_cfg
        self.class_table: ClassTable = get_class_table(data_cfg.in_dist.class_table)
        train_tf = PairedTransform(resize=data_cfg.resize, crop=data_cfg.crop_size, hflip=data_cfg.hflip)
        self.train_set = build_labelled(data_cfg, data_cfg.in_dist.train_split, train_tf)
        self.val_set = build_labelled(data_cfg, data_cfg.in_dist.val_split, eval_transform(data_cfg))
        ood_cfg = data_cfg.ood
        # part "none": training never reads an OoD image (the segmentation-only baseline)
        self.ood_set = None if ood_cfg.part == "none" else UnlabelledImageFolder(
            ood_cfg.root, ood_cfg.part, ood_cfg.holdout_fraction,
            OoDImageTransform(tuple(data_cfg.crop_size), tuple(ood_cfg.scale), data_cfg.hflip))
        if len(self.train_set) < data_cfg.batch_size:
            raise DatasetError(f"{self.train_set.root}/{self.train_set.split}: {len(self.train_set)} images, "
                               f"fewer than one batch of {data_cfg.batch_size}")
        self.class_pixel_counts: torch.Tensor = self.train_set.scan(data_cfg.verify_images)
        self.val_set.scan(data_cfg.verify_images)
        if self.ood_set is not None:
            self.ood_set.verify(data_cfg.verify_images)

    def training_items(self):
        """The training dataset: in-distribution items, each with a random OoD image unless
        the OoD part is ``none``."""
        return self.train_set if self.ood_set is None else WithOoDImage(self.train_set, self.ood_set)

    def train_dataloader(self) -> DataLoader:
        return DataLoader(self.training_items(), batch_size=self.cfg.batch_size, shuffle=True,
                          drop_last=True, num_workers=self.cfg.num_workers,
                          persistent_workers=self.cfg.num_workers > 0, pin_memory=torch.cuda.is_available())

    def val_dataloader(self) -> DataLoader:
        return DataLoader(self.val_set, batch_size=self.cfg.val_batch_size, shuffle=False,
                          num_workers=self.cfg.num_workers, persistent_workers=self.cfg.num_workers > 0)
