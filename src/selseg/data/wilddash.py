"""WildDash v1 (``wd_val_01``) in its official layout: frames and Cityscapes-style label-id
maps side by side in one folder (class table ``cityscapes``)."""

from __future__ import annotations

from pathlib import Path

from selseg.data.errors import DatasetError
from selseg.data.image_io import list_images
from selseg.data.labelled import LabelledPair, OfficialLayoutDataset, by_stem, pair_by_key

LAYOUT = """ROOT/wd_{split}_01/NAME_100000.png             frames (.png or .jpg)
ROOT/wd_{split}_01/NAME_100000_labelIds.png    Cityscapes label ids (the other files are not read)"""

FRAME_SUFFIX = "_100000"
LABEL_SUFFIX = "_100000_labelIds"


def wilddash_pairs(root: Path, split: str) -> list[LabelledPair]:
    folder = root / f"wd_{split}_01"
    if not folder.is_dir():
        raise DatasetError(f"{folder}: folder not found; a WildDash v1 root holds\n{LAYOUT}")
    files = list_images(folder, extensions=(".png", ".jpg", ".jpeg"))
    images = by_stem([p for p in files if p.stem.endswith(FRAME_SUFFIX)], len(FRAME_SUFFIX))
    labels = by_stem([p for p in files if p.stem.endswith(LABEL_SUFFIX) and p.suffix == ".png"], len(LABEL_SUFFIX))
    return pair_by_key(images, labels, folder, folder)


class WildDashDataset(OfficialLayoutDataset):
    """WildDash v1: ``split`` ``val`` reads ``ROOT/wd_val_01`` (the labelled public set)."""

    default_class_table = "cityscapes"
    layout = LAYOUT
    splits = ("val",)  # the labelled splits of the official release
    find_pairs = staticmethod(wilddash_pairs)
