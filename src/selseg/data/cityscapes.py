"""Cityscapes in its official layout, label ids mapped with cityscapesscripts' label table
(class table ``cityscapes``)."""

from __future__ import annotations

from pathlib import Path

from selseg.data.errors import DatasetError
from selseg.data.labelled import LabelledPair, OfficialLayoutDataset, by_group_and_suffix, pair_by_key

LAYOUT = """ROOT/leftImg8bit/{train,val,test}/CITY/CITY_SEQ_FRAME_leftImg8bit.png
ROOT/gtFine/{train,val,test}/CITY/CITY_SEQ_FRAME_gtFine_labelIds.png   (the other gtFine files are not read)"""

IMAGE_SUFFIX = "_leftImg8bit"


def cityscapes_pairs(root: Path, split: str, annotation: str = "gtFine") -> list[LabelledPair]:
    image_dir, label_dir = root / "leftImg8bit" / split, root / annotation / split
    for folder in (image_dir, label_dir):
        if not folder.is_dir():
            raise DatasetError(f"{folder}: folder not found; a Cityscapes root holds\n{LAYOUT}")
    names = dict(frame_name="a Cityscapes frame name", group="city", layout=LAYOUT)
    images = by_group_and_suffix(image_dir, IMAGE_SUFFIX, (".png",), every_file_matches=True, **names)
    labels = by_group_and_suffix(label_dir, f"_{annotation}_labelIds", (".png",), every_file_matches=False, **names)
    return pair_by_key(images, labels, image_dir, label_dir)


class CityscapesDataset(OfficialLayoutDataset):
    """One split of Cityscapes with its fine labels: ``split`` is ``train``, ``val`` or
    ``test`` (whose official labels are all void)."""

    default_class_table = "cityscapes"
    layout = LAYOUT
    splits = ("train", "val", "test")  # the labelled splits of the official release
    find_pairs = staticmethod(cityscapes_pairs)
