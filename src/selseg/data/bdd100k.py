"""BDD100K semantic segmentation (the 10k images) in its official layout: masks hold the 19
Cityscapes train ids and 255 (class table ``cityscapes_train_ids``)."""

from __future__ import annotations

from pathlib import Path

from selseg.data.errors import DatasetError
from selseg.data.image_io import list_images
from selseg.data.labelled import LabelledPair, OfficialLayoutDataset, by_stem, pair_by_key

LAYOUT = """ROOT/images/10k/{train,val,test}/NAME.jpg
ROOT/labels/sem_seg/masks/{train,val}/NAME.png      (train ids 0..18, 255 = void; test has none)"""


def bdd100k_pairs(root: Path, split: str) -> list[LabelledPair]:
    image_dir, label_dir = root / "images" / "10k" / split, root / "labels" / "sem_seg" / "masks" / split
    for folder in (image_dir, label_dir):
        if not folder.is_dir():
            raise DatasetError(f"{folder}: folder not found; a BDD100K root holds\n{LAYOUT}")
    images = by_stem(list_images(image_dir, extensions=(".jpg", ".jpeg", ".png")))
    labels = by_stem(list_images(label_dir, extensions=(".png",)))
    return pair_by_key(images, labels, image_dir, label_dir)


class BDD100KDataset(OfficialLayoutDataset):
    """One split (``train`` or ``val``) of BDD100K's semantic segmentation set."""

    default_class_table = "cityscapes_train_ids"
    layout = LAYOUT
    splits = ("train", "val")  # the labelled splits of the official release
    find_pairs = staticmethod(bdd100k_pairs)
