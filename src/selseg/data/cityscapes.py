"""Cityscapes in its official layout, label ids mapped with cityscapesscripts' label table
(class table ``cityscapes``)."""

from __future__ import annotations

from pathlib import Path

from selseg.data.errors import DatasetError
from selseg.data.image_io import list_images
from selseg.data.labelled import LabelledPair, OfficialLayoutDataset, pair_by_key

LAYOUT = """ROOT/leftImg8bit/{train,val,test}/CITY/CITY_SEQ_FRAME_leftImg8bit.png
ROOT/gtFine/{train,val,test}/CITY/CITY_SEQ_FRAME_gtFine_labelIds.png   (the other gtFine files are not read)"""

IMAGE_SUFFIX = "_leftImg8bit.png"


def _by_key(folder: Path, suffix: str, every_file_matches: bool) -> dict[str, Path]:
    """``CITY/CITY_SEQ_FRAME`` -> file, for the files of ``folder/CITY/`` ending in ``suffix``."""
    found = {}
    for path in list_images(folder, recursive=True, extensions=(".png",)):
        rel = path.relative_to(folder)
        if not path.name.endswith(suffix):
            if every_file_matches:
                raise DatasetError(f"{path}: not a Cityscapes frame name (expected CITY_SEQ_FRAME{suffix})")
            continue
        if len(rel.parts) != 2:
            raise DatasetError(f"{path}: expected {folder}/CITY/NAME{suffix} (one city folder level)")
        found[rel.as_posix()[: -len(suffix)]] = path
    return found


def cityscapes_pairs(root: Path, split: str, annotation: str = "gtFine") -> list[LabelledPair]:
    image_dir, label_dir = root / "leftImg8bit" / split, root / annotation / split
    for folder in (image_dir, label_dir):
        if not folder.is_dir():
            raise DatasetError(f"{folder}: folder not found; a Cityscapes root holds\n{LAYOUT}")
    images = _by_key(image_dir, IMAGE_SUFFIX, every_file_matches=True)
    labels = _by_key(label_dir, f"_{annotation}_labelIds.png", every_file_matches=False)
    return pair_by_key(images, labels, image_dir, label_dir)


class CityscapesDataset(OfficialLayoutDataset):
    """One split of Cityscapes with its fine labels: ``split`` is ``train``, ``val`` or
    ``test`` (whose official labels are all void)."""

    default_class_table = "cityscapes"
    layout = LAYOUT
    splits = ("train", "val", "test")  # the labelled splits of the official release
    find_pairs = staticmethod(cityscapes_pairs)
