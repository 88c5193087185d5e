"""The India Driving Dataset (IDD) in its published layouts: the lite release (class table
``idd_level1``, 7 classes) as it comes, and the full segmentation release after IDD's own
label script has written its level-3 id maps (class table ``idd_level3``, 26 classes).

Frames live in sequence folders, ``leftImg8bit/SPLIT/SEQ/ID...``; the key of a frame is
``SEQ/ID``, so two sequences may reuse a frame id."""

from __future__ import annotations

from pathlib import Path

from selseg.data.errors import DatasetError
from selseg.data.labelled import LabelledPair, OfficialLayoutDataset, by_group_and_suffix, pair_by_key

LITE_LAYOUT = """ROOT/leftImg8bit/{train,val,test}/SEQ/ID_image.jpg
ROOT/gtFine/{train,val}/SEQ/ID_label.png      (level-1 ids 0..6, 255 = void)"""

FULL_LAYOUT = """ROOT/leftImg8bit/{train,val,test}/SEQ/ID_leftImg8bit.png
ROOT/gtFine/{train,val}/SEQ/ID_gtFine_labellevel3Ids.png   (written by IDD's createLabels.py --id-type level3Ids;
                                                           the other gtFine files are not read)"""


def _pairs(root: Path, split: str, image_suffix: str, label_suffix: str, layout: str) -> list[LabelledPair]:
    image_dir, label_dir = root / "leftImg8bit" / split, root / "gtFine" / split
    for folder in (image_dir, label_dir):
        if not folder.is_dir():
            raise DatasetError(f"{folder}: folder not found; an IDD root holds\n{layout}")
    names = dict(frame_name="an IDD frame name", group="sequence", layout=layout)
    images = by_group_and_suffix(image_dir, image_suffix, (".jpg", ".jpeg", ".png"), every_file_matches=True, **names)
    labels = by_group_and_suffix(label_dir, label_suffix, (".png",), every_file_matches=False, **names)
    return pair_by_key(images, labels, image_dir, label_dir)


def idd_lite_pairs(root: Path, split: str) -> list[LabelledPair]:
    return _pairs(root, split, "_image", "_label", LITE_LAYOUT)


def idd_pairs(root: Path, split: str) -> list[LabelledPair]:
    return _pairs(root, split, "_leftImg8bit", "_gtFine_labellevel3Ids", FULL_LAYOUT)


class _SequenceFrames(OfficialLayoutDataset):
    """Frames named ``SEQ_ID`` (frame ids repeat across sequences) and grouped by sequence:
    frames of one sequence are near-duplicates, so a validation / test division keeps each
    sequence on one side."""

    image_suffix: str

    def name_of(self, pair: LabelledPair) -> str:
        return f"{pair.image.parent.name}_{pair.image.stem.removesuffix(self.image_suffix)}"

    def group_of(self, pair: LabelledPair) -> str:
        return pair.image.parent.name


class IDDLiteDataset(_SequenceFrames):
    """One split of IDD Lite (320x227 frames, 7 level-1 classes). Its ``test`` split has no
    labels, as published."""

    default_class_table = "idd_level1"
    layout = LITE_LAYOUT
    splits = ("train", "val")  # the labelled splits of the release
    find_pairs = staticmethod(idd_lite_pairs)
    image_suffix = "_image"


class IDDDataset(_SequenceFrames):
    """One split of IDD's segmentation release (IDD 20k / Part I), read through the level-3 id
    maps its label script writes (26 classes; ``--set data.in_dist.class_table=...`` for others)."""

    default_class_table = "idd_level3"
    layout = FULL_LAYOUT
    splits = ("train", "val")
    find_pairs = staticmethod(idd_pairs)
    image_suffix = "_leftImg8bit"
