"""The labelled dataset formats by name, as configs and ``selseg data check`` name them."""

from __future__ import annotations

from pathlib import Path

from selseg.data.bdd100k import BDD100KDataset
from selseg.data.cityscapes import CityscapesDataset
from selseg.data.class_table import ClassTable, get_class_table
from selseg.data.errors import DatasetError
from selseg.data.idd import IDDDataset, IDDLiteDataset
from selseg.data.labelled import LabelledDataset, OfficialLayoutDataset
from selseg.data.segnet_layout import SegNetLayoutDataset
from selseg.data.wilddash import WildDashDataset

LABELLED_FORMATS: dict[str, type[OfficialLayoutDataset]] = {
    "segnet": SegNetLayoutDataset,
    "cityscapes": CityscapesDataset,
    "bdd100k": BDD100KDataset,
    "wilddash": WildDashDataset,
    "idd_lite": IDDLiteDataset,
    "idd": IDDDataset,
}


def format_class(fmt: str) -> type[OfficialLayoutDataset]:
    if fmt not in LABELLED_FORMATS:
        raise DatasetError(f"unknown dataset format {fmt!r}; known: {sorted(LABELLED_FORMATS)}")
    return LABELLED_FORMATS[fmt]


def format_class_table(fmt: str, name: str | None = None) -> ClassTable:
    """The class table ``name``, or the format's own encoding when ``name`` is None."""
    return get_class_table(name or format_class(fmt).default_class_table)


def labelled_dataset(fmt: str, root: str | Path, split: str, class_table: str | None = None,
                     transform=None) -> LabelledDataset:
    """Split ``split`` of the ``fmt`` dataset at ``root``."""
    return format_class(fmt)(root, split, format_class_table(fmt, class_table), transform)
