"""Class tables: names, raw label ids, palette and void ids of a labelled dataset.

A dataset's label PNGs hold *raw* ids; a :class:`ClassTable` maps them to train ids
``0 .. K-1`` and the void ids to :data:`~selseg.conventions.IGNORE_INDEX`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from selseg.conventions import IGNORE_INDEX
from selseg.data.errors import DatasetError


@dataclass(frozen=True)
class ClassTable:
    """The classes of one label space.

    Args:
        name: registry name, recorded in checkpoints.
        class_names: the K in-distribution classes, in train-id order.
        raw_ids: raw label id of each class (same order as ``class_names``).
        void_ids: raw ids that carry no class; they become ``IGNORE_INDEX`` and, when the
            training config says so, out-of-distribution pixels.
        palette: one RGB triple per class, for figures.
    """

    name: str
    class_names: tuple[str, ...]
    raw_ids: tuple[int, ...]
    void_ids: tuple[int, ...]
    palette: tuple[tuple[int, int, int], ...]

    def __post_init__(self) -> None:
        if not (len(self.class_names) == len(self.raw_ids) == len(self.palette)):
            raise ValueError(f"class table {self.name!r}: names, ids and palette differ in length")
        if set(self.raw_ids) & set(self.void_ids):
            raise ValueError(f"class table {self.name!r}: an id is both a class and void")

    @property
    def num_classes(self) -> int:
        return len(self.class_names)

    @property
    def known_raw_ids(self) -> frozenset[int]:
        return frozenset(self.raw_ids) | frozenset(self.void_ids)

    def lookup(self) -> np.ndarray:
        """A 256-entry uint8 table mapping raw id -> train id (void -> IGNORE_INDEX)."""
        table = np.full(256, IGNORE_INDEX, dtype=np.uint8)
        for train_id, raw in enumerate(self.raw_ids):
            table[raw] = train_id
        return table

    def unknown_ids(self, raw_label: np.ndarray) -> list[int]:
        """Raw ids present in ``raw_label`` that the table does not know, sorted."""
        present = np.flatnonzero(np.bincount(raw_label.ravel(), minlength=256))
        return sorted(int(i) for i in present if int(i) not in self.known_raw_ids)

    def to_dict(self) -> dict:
        return {
            "name": self.name,
            "class_names": list(self.class_names),
            "raw_ids": list(self.raw_ids),
            "void_ids": list(self.void_ids),
            "palette": [list(c) for c in self.palette],
        }

    @classmethod
    def from_dict(cls, d: dict) -> "ClassTable":
        """The inverse of :meth:`to_dict` (as stored in checkpoints)."""
        return cls(d["name"], tuple(d["class_names"]), tuple(d["raw_ids"]), tuple(d["void_ids"]),
                   tuple(tuple(c) for c in d["palette"]))

    def colorize(self, train_ids: np.ndarray) -> np.ndarray:
        """[H, W] train ids -> [H, W, 3] uint8 RGB (ignore pixels black)."""
        colours = np.zeros((256, 3), dtype=np.uint8)
        colours[: self.num_classes] = np.asarray(self.palette, dtype=np.uint8)
        return colours[train_ids]


CAMVID = ClassTable(
    name="camvid",
    class_names=("sky", "building", "pole", "road", "pavement", "tree", "sign_symbol",
                 "fence", "car", "pedestrian", "bicyclist"),
    raw_ids=tuple(range(11)),
    void_ids=(11,),
    palette=((128, 128, 128), (128, 0, 0), (192, 192, 128), (128, 64, 128), (60, 40, 222),
             (128, 128, 0), (192, 128, 128), (64, 64, 128), (64, 0, 128), (64, 64, 0),
             (0, 128, 192)),
)

SYNTHETIC_STREETS = ClassTable(
    name="synthetic_streets",
    class_names=("sky", "building", "road", "vegetation", "car"),
    raw_ids=(0, 1, 2, 3, 4),
    void_ids=(5,),
    palette=((70, 130, 180), (70, 70, 70), (128, 64, 128), (107, 142, 35), (0, 0, 142)),
)



def _cityscapes_tables() -> tuple[ClassTable, ClassTable]:
    """The 19 Cityscapes evaluation classes from cityscapesscripts' own label table (not a
    copy): ``cityscapes`` reads ``*_labelIds.png`` (raw = label id; the classes the table
    marks ``ignoreInEval`` are void), ``cityscapes_train_ids`` reads masks that already hold
    the train ids 0..18 with 255 as void (BDD100K, Cityscapes' ``*_labelTrainIds.png``)."""
    from cityscapesscripts.helpers.labels import labels

    trained = sorted((lab for lab in labels if not lab.ignoreInEval and 0 <= lab.trainId < 255), key=lambda lab: lab.trainId)
    names = tuple(lab.name.replace(" ", "_") for lab in trained)
    palette = tuple(tuple(lab.color) for lab in trained)
    void = tuple(sorted(lab.id for lab in labels if lab.ignoreInEval and lab.id >= 0))
    return (ClassTable("cityscapes", names, tuple(lab.id for lab in trained), void, palette),
            ClassTable("cityscapes_train_ids", names, tuple(range(len(trained))), (IGNORE_INDEX,), palette))


CITYSCAPES, CITYSCAPES_TRAIN_IDS = _cityscapes_tables()

# IDD (Varma et al., WACV 2019): level-1 ids of IDD Lite, and the 26 level-3 ids its label
# script writes for the full release (its person class holds animals too, its vehicle fallback
# caravans, trailers and trains; names and colours from IDD's own label table)
IDD_LEVEL1 = ClassTable(
    name="idd_level1",
    class_names=("drivable", "non_drivable", "living_things", "vehicles", "roadside_objects", "far_objects", "sky"),
    raw_ids=tuple(range(7)),
    void_ids=(IGNORE_INDEX,),
    palette=((128, 64, 128), (244, 35, 232), (220, 20, 60), (0, 0, 142), (153, 153, 153), (107, 142, 35),
             (70, 130, 180)),
)

IDD_LEVEL3 = ClassTable(
    name="idd_level3",
    class_names=("road", "drivable_fallback", "sidewalk", "non_drivable_fallback", "person", "rider", "motorcycle",
                 "bicycle", "autorickshaw", "car", "truck", "bus", "vehicle_fallback", "curb", "wall", "fence",
                 "guard_rail", "billboard", "traffic_sign", "traffic_light", "pole", "obs_str_bar_fallback",
                 "building", "bridge", "vegetation", "sky"),
    raw_ids=tuple(range(26)),
    void_ids=(IGNORE_INDEX,),
    palette=((128, 64, 128), (81, 0, 81), (244, 35, 232), (152, 251, 152), (220, 20, 60), (255, 0, 0), (0, 0, 230),
             (119, 11, 32), (255, 204, 54), (0, 0, 142), (0, 0, 70), (0, 60, 100), (136, 143, 153), (220, 190, 40),
             (102, 102, 156), (190, 153, 153), (180, 165, 180), (174, 64, 67), (220, 220, 0), (250, 170, 30),
             (153, 153, 153), (169, 187, 214), (70, 70, 70), (150, 100, 100), (107, 142, 35), (70, 130, 180)),
)

CLASS_TABLES: dict[str, ClassTable] = {t.name: t for t in (CAMVID, SYNTHETIC_STREETS, CITYSCAPES, CITYSCAPES_TRAIN_IDS,
                                                            IDD_LEVEL1, IDD_LEVEL3)}


def same_classes(a: ClassTable, b: ClassTable) -> bool:
    """Whether two tables describe one label space (the same classes in the same train-id
    order), whatever their raw encodings: a model trained on one can be scored on the other."""
    return a.class_names == b.class_names


def get_class_table(name: str) -> ClassTable:
    """The registered class table called ``name``."""
    if name not in CLASS_TABLES:
        raise DatasetError(f"unknown class table {name!r}; known: {sorted(CLASS_TABLES)}")
    return CLASS_TABLES[name]
