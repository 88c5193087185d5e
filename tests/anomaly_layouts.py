"""Tiny copies of the road-anomaly benchmarks in their published layouts (file names, nesting,
extensions, label values), for the readers and the benchmark command. Each writer returns the
root and the raw label maps it wrote, by the frame name the suite should give."""

from __future__ import annotations

from pathlib import Path

import numpy as np
from PIL import Image

SIZE = (24, 32)


def _frame(rng, size=SIZE) -> np.ndarray:
    return rng.integers(0, 256, (*size, 3), dtype=np.uint8)


def _label(rng, values: dict[str, int], size=SIZE) -> np.ndarray:
    """Background ``in``, an anomalous block ``anomaly``, a void band ``void`` (when given)."""
    h, w = size
    label = np.full(size, values["in"], np.uint8)
    y, x = rng.integers(2, h // 2), rng.integers(2, w // 2)
    label[y:y + h // 3, x:x + w // 3] = values["anomaly"]
    if "void" in values:
        label[:3] = values["void"]
    return label


def _save(path: Path, array: np.ndarray) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    Image.fromarray(array).save(path)


def write_smiyc_anomaly(root: Path, validation: int = 3, test: int = 2, seed: int = 0) -> tuple[Path, dict]:
    """``dataset_AnomalyTrack/images/validationNNNN.jpg`` (labelled) and ``testNNNN.jpg`` (not)."""
    rng, labels = np.random.default_rng(seed), {}
    base = root / "dataset_AnomalyTrack"
    for i in range(validation):
        fid = f"validation{i:04d}"
        _save(base / "images" / f"{fid}.jpg", _frame(rng))
        labels[fid] = _label(rng, {"in": 0, "anomaly": 1, "void": 255})
        _save(base / "labels_masks" / f"{fid}_labels_semantic.png", labels[fid])
    for i in range(test):
        _save(base / "images" / f"test{i:04d}.jpg", _frame(rng))
    return root, labels


def write_smiyc_obstacle(root: Path, frames: tuple[str, ...] = ("validation_1", "validation_2", "validation_19",
                                                                 "validation_25", "curvy-street_1"),
                         seed: int = 0) -> tuple[Path, dict]:
    """``dataset_ObstacleTrack/images/FID.webp`` with ``labels_masks/FID_labels_semantic.png``
    (road 0, obstacle 1, off-road 255) for every frame given."""
    rng, labels = np.random.default_rng(seed), {}
    base = root / "dataset_ObstacleTrack"
    for fid in frames:
        Image.fromarray(_frame(rng)).save(_mkparent(base / "images" / f"{fid}.webp"), lossless=True)
        labels[fid] = _label(rng, {"in": 0, "anomaly": 1, "void": 255})
        _save(base / "labels_masks" / f"{fid}_labels_semantic.png", labels[fid])
    return root, labels


def _mkparent(path: Path) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    return path


def laf_ids(count: int) -> list[str]:
    """Lost & Found frame ids in its pattern NN_SCENE_SEQ_TIME, sorted, some with the
    NoKnown split's excluded prefixes."""
    scenes = ["01_Hanns_Klemm_Str_45", "02_Hanns_Klemm_Str_44", "10_Schlossberg_9", "15_Rechbergstr_Deckenpfronn"]
    ids = [f"{scenes[i % 4]}_{(i // 4) % 10:06d}_{i:06d}" for i in range(count)]
    return sorted(ids)


def write_lost_and_found(root: Path, count: int = 1203, size: tuple[int, int] = (4, 6), seed: int = 0) -> tuple[Path, dict]:
    """``leftImg8bit/test/SEQ/FID_leftImg8bit.png`` with ``gtCoarse/test/SEQ/FID_gtCoarse_labelIds.png``
    (0 outside the road, 1 road, 2-200 obstacles)."""
    rng, labels = np.random.default_rng(seed), {}
    for fid in laf_ids(count):
        scene = "_".join(fid.split("_")[:-2])
        _save(root / "leftImg8bit" / "test" / scene / f"{fid}_leftImg8bit.png", _frame(rng, size))
        label = np.ones(size, np.uint8)
        label[0] = 0
        label[1, 1:3] = rng.integers(2, 201)
        label[2, 0] = 201  # above the obstacle range: void
        labels[fid] = label
        _save(root / "gtCoarse" / "test" / scene / f"{fid}_gtCoarse_labelIds.png", label)
    return root, labels


def write_fishyscapes_laf(root: Path, laf_root: Path, seed: int = 0) -> tuple[Path, dict]:
    """Fishyscapes' flat label folder ``DDDD_LAFID_labels.png`` (0 / 1, 255 void) for three
    frames of a Lost & Found tree (train and test splits) written under ``laf_root``."""
    rng, labels = np.random.default_rng(seed), {}
    for index, (split, fid) in enumerate([("train", "04_Maurener_Weg_8_000000_000030"),
                                          ("test", "01_Hanns_Klemm_Str_45_000000_000080"),
                                          ("test", "02_Hanns_Klemm_Str_44_000001_000120")]):
        scene = "_".join(fid.split("_")[:-2])
        _save(laf_root / "leftImg8bit" / split / scene / f"{fid}_leftImg8bit.png", _frame(rng))
        name = f"{index:04d}"
        labels[name] = _label(rng, {"in": 0, "anomaly": 1, "void": 255})
        _save(root / f"{name}_{fid}_labels.png", labels[name])
    return root, labels


def write_fishyscapes_static(root: Path, cityscapes_root: Path, seed: int = 0) -> tuple[Path, dict, dict]:
    """Fishyscapes Static as ``fs_val_v3.zip`` unpacks: ``DDDD_CSID_labels.png`` (0 / 1, 255 void)
    and ``DDDD_CSID_rgb.npz`` (an int16 overlay, non-zero on the pasted object, some of it
    pushing pixels past 0 and 255) over Cityscapes frames written under ``cityscapes_root``
    (val split). Returns the root, the labels and the frames the suite should read."""
    rng, labels, frames = np.random.default_rng(seed), {}, {}
    root.mkdir(parents=True, exist_ok=True)
    for index, csid in enumerate(["frankfurt_000000_000294", "lindau_000012_000019", "munster_000087_000019"]):
        base = _frame(rng)
        _save(cityscapes_root / "leftImg8bit" / "val" / csid.split("_")[0] / f"{csid}_leftImg8bit.png", base)
        name = f"{index:04d}"
        labels[name] = _label(rng, {"in": 0, "anomaly": 1, "void": 255})
        overlay = np.where((labels[name] == 1)[..., None], rng.integers(-300, 300, (*SIZE, 3)), 0).astype(np.int16)
        np.savez_compressed(root / f"{name}_{csid}_rgb.npz", rgb=overlay)
        _save(root / f"{name}_{csid}_labels.png", labels[name])
        frames[name] = np.clip(base.astype(int) + overlay, 0, 255).astype(np.uint8)
    return root, labels, frames


def write_road_anomaly(root: Path, names: tuple[str, ...] = ("animals01_Guiguinto_railway_station_Calves",
                                                             "zebra_crossing01", "tractor02"),
                       seed: int = 0) -> tuple[Path, dict]:
    """``frames/NAME.jpg`` with ``frames/NAME.labels/labels_semantic.png`` (0 background, 2 anomaly)."""
    rng, labels = np.random.default_rng(seed), {}
    for name in names:
        _save(root / "frames" / f"{name}.jpg", _frame(rng))
        labels[name] = _label(rng, {"in": 0, "anomaly": 2})
        _save(root / "frames" / f"{name}.labels" / "labels_semantic.png", labels[name])
    (root / "frame_list.json").write_text("[]")
    return root, labels


def write_anomaly_folder(root: Path, count: int = 3, values: dict | None = None, seed: int = 0) -> tuple[Path, dict]:
    """The generic folder suite: ``images/NAME.png`` and ``labels/NAME.png``."""
    rng, labels = np.random.default_rng(seed), {}
    for i in range(count):
        name = f"frame{i}"
        _save(root / "images" / f"{name}.png", _frame(rng))
        labels[name] = _label(rng, values or {"in": 0, "anomaly": 1, "void": 255})
        _save(root / "labels" / f"{name}.png", labels[name])
    return root, labels
