"""Tiny datasets written in the exact official layouts (file names, folder nesting, pixel
encodings) of Cityscapes, BDD100K, WildDash v1, ImageNet and COCO, with the scenes of
:func:`selseg.data.synthetic.render_scene`. Each writer returns the dataset root and, where
labels exist, the raw label maps it wrote (for tests to compare against)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
from PIL import Image

from selseg.data.synthetic import BUILDING, CAR, ROAD, SKY, VEGETATION, VOID, render_scene

# the synthetic classes in Cityscapes label ids (void -> "static", 4) and in train ids (BDD100K)
CITYSCAPES_ID = {SKY: 23, BUILDING: 11, ROAD: 7, VEGETATION: 21, CAR: 26, VOID: 4}
TRAIN_ID = {SKY: 10, BUILDING: 2, ROAD: 0, VEGETATION: 8, CAR: 13, VOID: 255}


def _encode(label: np.ndarray, ids: dict[int, int]) -> np.ndarray:
    table = np.zeros(256, np.uint8)
    for synthetic, raw in ids.items():
        table[synthetic] = raw
    return table[label]


def write_cityscapes(root: Path, splits: dict[str, dict[str, int]] | None = None, size: tuple[int, int] = (32, 64),
                     seed: int = 0) -> tuple[Path, dict[str, np.ndarray]]:
    """``leftImg8bit/SPLIT/CITY/CITY_SEQ_FRAME_leftImg8bit.png`` and the gtFine files beside each
    label-id map (``_color.png``, ``_instanceIds.png``, ``_labelTrainIds.png``, ``_polygons.json``),
    as the official archives (with cityscapesscripts' createTrainIdLabelImgs run) hold them."""
    rng = np.random.default_rng(seed)
    written = {}
    for split, cities in (splits or {"train": {"aachen": 2, "bochum": 2}, "val": {"frankfurt": 2}}).items():
        for city, count in cities.items():
            (root / "leftImg8bit" / split / city).mkdir(parents=True, exist_ok=True)
            (root / "gtFine" / split / city).mkdir(parents=True, exist_ok=True)
            for i in range(count):
                stem = f"{city}_{i:06d}_{19 + i:06d}"
                image, label = render_scene(rng, *size)
                raw = _encode(label, CITYSCAPES_ID)
                Image.fromarray(image).save(root / "leftImg8bit" / split / city / f"{stem}_leftImg8bit.png")
                gt = root / "gtFine" / split / city / f"{stem}_gtFine"
                Image.fromarray(raw).save(f"{gt}_labelIds.png")
                Image.fromarray(_encode(label, TRAIN_ID)).save(f"{gt}_labelTrainIds.png")
                Image.fromarray(np.stack([raw] * 3, -1)).save(f"{gt}_color.png")
                Image.fromarray(raw.astype(np.uint16) * 1000).save(f"{gt}_instanceIds.png")
                Path(f"{gt}_polygons.json").write_text(json.dumps({"imgHeight": size[0], "imgWidth": size[1], "objects": []}))
                written[f"{split}/{stem}"] = raw
    return root, written


def write_bdd100k(root: Path, splits: dict[str, int] | None = None, size: tuple[int, int] = (36, 64), seed: int = 0,
                  test_images: int = 2) -> tuple[Path, dict[str, np.ndarray]]:
    """``images/10k/SPLIT/NAME.jpg`` and ``labels/sem_seg/masks/SPLIT/NAME.png`` (train ids,
    255 void); the test split has images only, as published."""
    rng = np.random.default_rng(seed)
    written = {}
    for split, count in {**(splits or {"train": 3, "val": 2}), "test": 0}.items():
        (root / "images" / "10k" / split).mkdir(parents=True, exist_ok=True)
        n = test_images if split == "test" else count
        if split != "test":
            (root / "labels" / "sem_seg" / "masks" / split).mkdir(parents=True, exist_ok=True)
        for i in range(n):
            stem = f"{rng.integers(0, 16**8):08x}-{rng.integers(0, 16**8):08x}"
            image, label = render_scene(rng, *size)
            Image.fromarray(image).save(root / "images" / "10k" / split / f"{stem}.jpg", quality=95)
            if split != "test":
                raw = _encode(label, TRAIN_ID)
                Image.fromarray(raw).save(root / "labels" / "sem_seg" / "masks" / split / f"{stem}.png")
                written[f"{split}/{stem}"] = raw
    return root, written


def write_wilddash(root: Path, count: int = 3, size: tuple[int, int] = (32, 48), seed: int = 0) -> tuple[Path, dict[str, np.ndarray]]:
    """WildDash v1's ``wd_val_01/``: ``CC0000_100000.png`` frames beside their
    ``_labelIds.png`` (Cityscapes ids) and ``_instanceIds.png`` maps."""
    rng = np.random.default_rng(seed)
    folder = root / "wd_val_01"
    folder.mkdir(parents=True, exist_ok=True)
    written = {}
    for i in range(count):
        stem = f"{('cn', 'de', 'us')[i % 3]}{i:04d}"
        image, label = render_scene(rng, *size)
        raw = _encode(label, CITYSCAPES_ID)
        Image.fromarray(image).save(folder / f"{stem}_100000.png")
        Image.fromarray(raw).save(folder / f"{stem}_100000_labelIds.png")
        Image.fromarray(raw.astype(np.uint16) * 1000).save(folder / f"{stem}_100000_instanceIds.png")
        written[stem] = raw
    return root, written


def write_imagenet(root: Path, synsets: int = 3, per_synset: int = 2, size: tuple[int, int] = (30, 40), seed: int = 0) -> Path:
    """ImageNet's ``train/nXXXXXXXX/nXXXXXXXX_N.JPEG`` tree (upper-case extension) with one
    CMYK and one greyscale JPEG, as the real train set has, and its flat ``val/`` folder."""
    rng = np.random.default_rng(seed)
    for s in range(synsets):
        wnid = f"n{1440764 + s:08d}"
        (root / "train" / wnid).mkdir(parents=True, exist_ok=True)
        for i in range(per_synset):
            image = Image.fromarray(rng.integers(0, 255, (*size, 3), dtype=np.uint8))
            if (s, i) == (0, 0):
                image = image.convert("CMYK")
            elif (s, i) == (1, 0):
                image = image.convert("L")
            image.save(root / "train" / wnid / f"{wnid}_{100 + i}.JPEG")
    (root / "val").mkdir(exist_ok=True)
    Image.fromarray(rng.integers(0, 255, (*size, 3), dtype=np.uint8)).save(root / "val" / "ILSVRC2012_val_00000001.JPEG")
    return root


def write_coco(root: Path, split: str = "val2017") -> tuple[Path, Path]:
    """``annotations/instances_SPLIT.json`` and ``SPLIT/000000000001.jpg``...: two images, a
    'kite' polygon, a 'person' polygon (a driving class) and a crowd 'kite' (left out)."""
    (root / split).mkdir(parents=True, exist_ok=True)
    (root / "annotations").mkdir(exist_ok=True)
    for i in (1, 2):
        Image.fromarray(np.full((60, 80, 3), 40 * i, np.uint8)).save(root / split / f"{i:012d}.jpg")
    square = [[10, 10, 50, 10, 50, 40, 10, 40]]
    box = [10, 10, 40, 30]
    ann = [{"id": 1, "image_id": 1, "category_id": 38, "segmentation": square, "area": 1200.0, "bbox": box, "iscrowd": 0},
           {"id": 2, "image_id": 2, "category_id": 1, "segmentation": square, "area": 1200.0, "bbox": box, "iscrowd": 0},
           {"id": 3, "image_id": 2, "category_id": 38, "segmentation": {"counts": [0, 4800], "size": [60, 80]},
            "area": 4800.0, "bbox": [0, 0, 80, 60], "iscrowd": 1}]
    data = {"images": [{"id": i, "file_name": f"{i:012d}.jpg", "height": 60, "width": 80} for i in (1, 2)],
            "annotations": ann, "categories": [{"id": 1, "name": "person", "supercategory": "person"},
                                               {"id": 38, "name": "kite", "supercategory": "sports"}]}
    path = root / "annotations" / f"instances_{split}.json"
    path.write_text(json.dumps(data))
    return path, root / split


# the synthetic classes in IDD's level-1 ids (IDD Lite) and level-3 ids (the full release)
IDD_LEVEL1_ID = {SKY: 6, BUILDING: 5, ROAD: 0, VEGETATION: 5, CAR: 3, VOID: 255}
IDD_LEVEL3_ID = {SKY: 25, BUILDING: 22, ROAD: 0, VEGETATION: 24, CAR: 9, VOID: 255}


def write_idd(root: Path, sequences: dict[str, list[str]] | None = None, full: bool = False,
              size: tuple[int, int] = (28, 40), seed: int = 0) -> tuple[Path, dict[str, np.ndarray]]:
    """IDD's ``leftImg8bit/train/SEQ/ID_image.jpg`` + ``gtFine/train/SEQ/ID_label.png`` (the lite
    release: level-1 ids) or, with ``full``, ``ID_leftImg8bit.png`` + the level-3 id maps IDD's
    createLabels.py writes (``ID_gtFine_labellevel3Ids.png``, beside the ``_polygons.json`` and
    a level-1 map that are not read). Frame ids repeat across sequences, as in the release; the
    written raw maps are keyed ``SEQ_ID``."""
    rng = np.random.default_rng(seed)
    written = {}
    for seq, frames in (sequences or {"0": ["frame0005", "frame0010"], "17": ["frame0005"], "203": ["021987"]}).items():
        (root / "leftImg8bit" / "train" / seq).mkdir(parents=True, exist_ok=True)
        (root / "gtFine" / "train" / seq).mkdir(parents=True, exist_ok=True)
        for frame in frames:
            image, label = render_scene(rng, *size)
            if full:
                raw = _encode(label, IDD_LEVEL3_ID)
                Image.fromarray(image).save(root / "leftImg8bit" / "train" / seq / f"{frame}_leftImg8bit.png")
                gt = root / "gtFine" / "train" / seq / f"{frame}_gtFine"
                Image.fromarray(raw).save(f"{gt}_labellevel3Ids.png")
                Image.fromarray(_encode(label, IDD_LEVEL1_ID)).save(f"{gt}_labellevel1Ids.png")
                Path(f"{gt}_polygons.json").write_text(json.dumps({"imgHeight": size[0], "imgWidth": size[1],
                                                                   "objects": []}))
            else:
                raw = _encode(label, IDD_LEVEL1_ID)
                Image.fromarray(image).save(root / "leftImg8bit" / "train" / seq / f"{frame}_image.jpg", quality=95)
                Image.fromarray(raw).save(root / "gtFine" / "train" / seq / f"{frame}_label.png")
            written[f"{seq}_{frame}"] = raw
    return root, written
