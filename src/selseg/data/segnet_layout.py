"""Labelled datasets in the SegNet/CamVid layout: ``{split}/`` frames and ``{split}annot/``
label PNGs with the same stems (any image extension)."""

from __future__ import annotations

from pathlib import Path

from selseg.data.image_io import list_images
from selseg.data.labelled import LabelledPair, OfficialLayoutDataset, by_stem, pair_by_key

LAYOUT = """ROOT/{train,val,test}/NAME.png          frames (any image extension)
ROOT/{train,val,test}annot/NAME.png     label maps, one raw id per pixel (8-bit L or P)"""


def find_pairs(image_dir: Path, label_dir: Path) -> list[LabelledPair]:
    """Pairs of image and label files matched by stem; any unmatched file is an error."""
    images, labels = by_stem(list_images(image_dir)), by_stem(list_images(label_dir))
    return pair_by_key(images, labels, image_dir, label_dir)


def segnet_pairs(root: Path, split: str) -> list[LabelledPair]:
    return find_pairs(root / split, root / f"{split}annot")


class SegNetLayoutDataset(OfficialLayoutDataset):
    """One split (``train``, ``val``, ``test``) of a SegNet-layout dataset (CamVid as
    distributed with SegNet): ``SegNetLayoutDataset(root, split, class_table, transform)``."""

    default_class_table = "camvid"
    layout = LAYOUT
    splits = ("train", "val", "test")  # the labelled splits of the official release
    find_pairs = staticmethod(segnet_pairs)
