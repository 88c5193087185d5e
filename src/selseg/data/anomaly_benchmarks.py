"""The field's road-anomaly benchmarks, read from their published layouts.

Each suite finds its frames under a root as the benchmark's own download unpacks them, turns
its label values into selseg's OoD target (0 in-distribution, 1 anomaly, 255 void: outside
the region of interest or unlabelled) and names the frames as the benchmark's evaluator does
(its frame ids: the names of its submission files). Layouts and values as the
SegmentMeIfYouCan toolkit (``road-anomaly-benchmark``: ``datasets/tracks.py``,
``tracks_extra.py``, ``lost_and_found.py``), the Fishyscapes repositories and the RoadAnomaly
release read them:

- ``smiyc-anomaly``: ``dataset_AnomalyTrack/images/FID.jpg`` with
  ``dataset_AnomalyTrack/labels_masks/FID_labels_semantic.png`` (0 / 1 / 255) for the 10
  validation frames; the 100 test frames have no labels (exported, not scored).
- ``smiyc-obstacle``: ``dataset_ObstacleTrack/images/FID.webp`` and ``labels_masks/...`` (road 0,
  obstacle 1, 255 off the road: the road is the region of interest); the toolkit's validation
  split is the ``validation_*`` frames less ``validation_19`` and ``validation_21``-``_29``.
- ``smiyc-laf-noknown``: Lost & Found's test split as the toolkit's ``LostAndFound-testNoKnown``
  takes it (``leftImg8bit/test/SEQ/FID_leftImg8bit.png`` with
  ``gtCoarse/test/SEQ/FID_gtCoarse_labelIds.png``: 1 road, 2-200 obstacles, anything else void):
  the 1203 test frames sorted by id, less the 17 without labels (positions in that order) and
  the frames of children and bicycles (four id prefixes): 1043 frames.
- ``road-anomaly``: ``frames/NAME.jpg`` (or ``.webp``) with
  ``frames/NAME.labels/labels_semantic.png`` (background 0, anomaly 2; no void).
- ``fishyscapes-laf``: the Fishyscapes Lost & Found validation labels as published (a flat
  folder of ``DDDD_LAFID_labels.png``: 0 / 1, anything else void) and the Lost & Found images
  they are cut from (``leftImg8bit/{train,test}/SEQ/LAFID_leftImg8bit.png`` under ``images_root``).
- ``fishyscapes-static``: the Fishyscapes Static validation release (``fs_val_v3.zip``, or v1 /
  v2) as unpacked: a flat folder of ``DDDD_CSID_labels.png`` (0 / 1, anything else void) and
  ``DDDD_CSID_rgb.npz`` (key ``rgb``: the overlay that pastes the objects), over the Cityscapes
  frame ``CSID_leftImg8bit.png`` under ``images_root``'s ``leftImg8bit/``: the frame is
  ``clip(cityscapes + overlay, 0, 255)``, as the Fishyscapes dataset builder makes it.
- ``folder``: ``images/NAME.ext`` with ``labels/NAME.png`` and explicit label values.

The component size filters are the toolkit's (predicted, ground truth) pixels at the
benchmark's native resolution: 500 / 100 for the anomaly track, 50 / 10 for the obstacle
track; the suites without component metrics on their leaderboard use the anomaly track's.
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

import numpy as np
import torch
from torch.utils.data import Dataset

from selseg.conventions import IGNORE_INDEX
from selseg.data.errors import DatasetError
from selseg.data.image_io import list_images, read_label, read_rgb

ANOMALY_SIZES = (500, 100)
OBSTACLE_SIZES = (50, 10)


@dataclass(frozen=True)
class Frame:
    """One frame of a benchmark: ``name`` is its frame id (its submission file's stem);
    ``label`` is None for a frame without published labels (a test frame); ``overlay``, where
    set, an ``.npz`` whose ``rgb`` array is added to the image (Fishyscapes Static)."""
    name: str
    image: Path
    label: Path | None
    overlay: Path | None = None


@dataclass(frozen=True)
class LabelValues:
    """Which label values are in-distribution and which anomalous; every other value is void."""
    in_dist: tuple[int, ...]
    anomaly: tuple[int, ...]

    def __post_init__(self) -> None:
        both = set(self.in_dist) & set(self.anomaly)
        if both:
            raise ValueError(f"label values {sorted(both)} are both in-distribution and anomalous")
        bad = [v for v in (*self.in_dist, *self.anomaly) if not 0 <= v <= 255]
        if bad:
            raise ValueError(f"label values {bad} are not 8-bit")

    def target(self, label: np.ndarray) -> np.ndarray:
        """0 in-distribution, 1 anomaly, 255 void, as uint8 (the toolkit's own conversion)."""
        lut = np.full(256, IGNORE_INDEX, dtype=np.uint8)
        lut[list(self.in_dist)] = 0
        lut[list(self.anomaly)] = 1
        return lut[label]


@dataclass(frozen=True)
class BenchmarkSuite:
    """A benchmark as published: how to find its frames under a root, its label values, the
    folder name its submission files go under (``persistence_name``), and its component size
    filters (predicted, ground truth) in pixels at native resolution."""
    name: str
    title: str
    find_frames: Callable[..., list[Frame]]
    labels: LabelValues
    persistence_name: str
    component_sizes: tuple[int, int] = ANOMALY_SIZES
    layout: str = ""
    component_metrics: bool = True  # on its leaderboard
    options: tuple[str, ...] = field(default=())  # keyword arguments find_frames needs besides the root


def _folder(path: Path, what: str) -> Path:
    if not path.is_dir():
        raise DatasetError(f"{path}: folder not found ({what})")
    return path


def _labelled_or_not(images: list[Path], label_of: Callable[[Path], Path]) -> list[Frame]:
    return [Frame(p.stem, p, label_of(p) if label_of(p).is_file() else None) for p in images]


def _no_orphan_labels(frames: list[Frame], labels: Path, suffix: str) -> list[Frame]:
    """A label ``labels/NAME{suffix}`` whose image is missing is an error naming it (a frame
    would otherwise go unscored without a word)."""
    if labels.is_dir():
        named = {f.name for f in frames}
        orphans = sorted(p for p in labels.iterdir() if p.name.endswith(suffix) and p.name[: -len(suffix)] not in named)
        if orphans:
            raise DatasetError(f"{orphans[0]}: a label without its image (no image named {orphans[0].name[: -len(suffix)]}"
                               f"{' and ' + str(len(orphans) - 1) + ' more labels like it' if len(orphans) > 1 else ''})")
    return frames


def _nonempty(frames: list[Frame], root: Path, layout: str) -> list[Frame]:
    if not frames:
        raise DatasetError(f"{root}: no frames found in the layout {layout}")
    return frames


def _smiyc(folder: str, extension: str) -> Callable[[Path], list[Frame]]:
    def find(root: Path) -> list[Frame]:
        base = _folder(Path(root) / folder, f"the SegmentMeIfYouCan folder {folder}")
        images = [p for p in list_images(_folder(base / "images", "its images")) if p.suffix.lower() == extension]
        labels = base / "labels_masks"
        frames = _labelled_or_not(images, lambda p: labels / f"{p.stem}_labels_semantic.png")
        return _no_orphan_labels(_nonempty(frames, root, f"{folder}/images/*{extension}"), labels,
                                 "_labels_semantic.png")
    return find


_OBSTACLE_VALIDATION_DROPPED = re.compile(r"^validation_(19|2[1-9])(_|$)")


def _smiyc_obstacle(root: Path) -> list[Frame]:
    """Every ObstacleTrack frame; the toolkit's validation split's labels only (its
    ``ObstacleTrack-validation``: scene ``validation`` less frames ``validation_19``, ``_21``-``_29``)."""
    frames = _smiyc("dataset_ObstacleTrack", ".webp")(root)
    return [f if f.name.split("_")[0] == "validation" and not _OBSTACLE_VALIDATION_DROPPED.match(f.name)
            else Frame(f.name, f.image, None) for f in frames]


LAF_TEST_FRAMES = 1203
# tracks.py's exclude_frame_indices of LostAndFound-testNoKnown: frames whose labels are empty
LAF_TEST_UNLABELLED = (17, 37, 55, 72, 91, 110, 129, 153, 174, 197, 218, 353, 490, 618, 686, 792, 793)
LAF_KNOWN_OBJECTS = ("15_Rechbergstr_Deckenpfronn", "01_Hanns_Klemm_Str_45_000006", "01_Hanns_Klemm_Str_45_000007",
                     "10_Schlossberg_9_000004")  # children, bicycles
_LAF_ID = re.compile(r"^([0-9]{2})_(.*)_([0-9]{6})_([0-9]{6})$")


def _laf_no_known(root: Path) -> list[Frame]:
    base = _folder(Path(root) / "leftImg8bit" / "test", "Lost & Found's test images")
    for extension in (".png", ".webp", ".jpg"):  # the toolkit's order: the first that has files
        images = sorted(base.glob(f"*/*_leftImg8bit{extension}"))
        if images:
            break
    by_id = sorted(((p.stem[: -len("_leftImg8bit")], p) for p in images), key=lambda x: x[0])
    if len(by_id) != LAF_TEST_FRAMES:
        raise DatasetError(f"{base}: {len(by_id)} frames, but Lost & Found's test split has {LAF_TEST_FRAMES}; the "
                           "toolkit's LostAndFound-testNoKnown drops frames by their position in the whole split")
    drop = set(LAF_TEST_UNLABELLED)
    frames = []
    for position, (fid, image) in enumerate(by_id):
        if position in drop or fid.startswith(LAF_KNOWN_OBJECTS):
            continue
        match = _LAF_ID.match(fid)
        if match is None:
            raise DatasetError(f"{image}: not a Lost & Found frame name (NN_SCENE_SEQ_TIME_leftImg8bit)")
        label = Path(root) / "gtCoarse" / "test" / image.parent.name / f"{fid}_gtCoarse_labelIds.png"
        if not label.is_file():
            raise DatasetError(f"{label}: label of {image} not found")
        frames.append(Frame(fid, image, label))
    return frames


def _road_anomaly(root: Path) -> list[Frame]:
    frames_dir = _folder(Path(root) / "frames", "RoadAnomaly's frames")
    images = list_images(frames_dir, extensions=(".jpg", ".jpeg", ".webp", ".png"))
    frames = _labelled_or_not(images, lambda p: p.with_suffix(".labels") / "labels_semantic.png")
    return _nonempty(frames, root, "frames/NAME.jpg with frames/NAME.labels/labels_semantic.png")


_FISHY_LABEL = re.compile(r"^(\d{4})_(.+)_labels$")


def _cityscapes_like_images(images_root: Path, what: str) -> tuple[Path, dict[str, list[Path]]]:
    """``ID`` -> the ``ID_leftImg8bit.*`` files under ``images_root/leftImg8bit`` (any split)."""
    base = _folder(Path(images_root) / "leftImg8bit", what)
    found: dict[str, list[Path]] = {}
    for p in list_images(base, recursive=True):
        if p.stem.endswith("_leftImg8bit"):
            found.setdefault(p.stem[: -len("_leftImg8bit")], []).append(p)
    return base, found


def _fishyscapes_frames(root: Path, images_root, suite: str, source: str) -> list[tuple[str, Path, Path]]:
    """(index, image, label) of every ``DDDD_ID_labels.png`` under ``root``, the image the
    frame of ``ID`` under ``images_root/leftImg8bit``."""
    if images_root is None:
        raise DatasetError(f"{root}: {suite} needs the {source} images (images_root: the folder that holds "
                           "leftImg8bit/): Fishyscapes publishes only the labels")
    labels = [p for p in list_images(_folder(Path(root), "Fishyscapes' labels")) if _FISHY_LABEL.match(p.stem)]
    base, found = _cityscapes_like_images(images_root, f"{source}'s images")
    out = []
    for label in labels:
        index, frame_id = _FISHY_LABEL.match(label.stem).groups()
        images = found.get(frame_id, [])
        if len(images) != 1:
            raise DatasetError(f"{label}: {source} frame {frame_id} is "
                               + ("not under " if not images else f"{len(images)} times under ") + str(base))
        out.append((index, images[0], label))
    return out


def _fishyscapes_laf(root: Path, images_root: str | Path | None = None) -> list[Frame]:
    """Frames named by Fishyscapes' index (``DDDD``: its submission files ``DDDD_anomaly.npy``);
    the image of each is Lost & Found's frame of the id the label names."""
    frames = [Frame(index, image, label) for index, image, label in
              _fishyscapes_frames(Path(root), images_root, "fishyscapes-laf", "Lost & Found")]
    return _nonempty(frames, root, "DDDD_LAFID_labels.png")


def _fishyscapes_static(root: Path, images_root: str | Path | None = None) -> list[Frame]:
    """Frames named ``DDDD``; each image is its Cityscapes frame plus the overlay ``DDDD_*rgb.npz``."""
    frames = []
    for index, image, label in _fishyscapes_frames(Path(root), images_root, "fishyscapes-static", "Cityscapes"):
        overlays = sorted(Path(root).glob(f"{index}_*rgb.npz"))
        if len(overlays) != 1:
            raise DatasetError(f"{label}: " + (f"no overlay {index}_*_rgb.npz beside it" if not overlays else
                                                f"{len(overlays)} overlays {index}_*_rgb.npz beside it"))
        frames.append(Frame(index, image, label, overlays[0]))
    return _nonempty(frames, root, "DDDD_CSID_labels.png + DDDD_CSID_rgb.npz")


def read_overlaid(frame: Frame) -> np.ndarray:
    """The frame's image, with its overlay added (clipped to 0..255) when it has one."""
    image = read_rgb(frame.image)
    if frame.overlay is None:
        return image
    try:
        with np.load(frame.overlay, allow_pickle=False) as data:
            overlay = np.asarray(data["rgb"])
    except (OSError, ValueError, KeyError) as err:
        raise DatasetError(f"{frame.overlay}: not an overlay .npz with an 'rgb' array ({type(err).__name__})") from None
    if overlay.shape != image.shape:
        raise DatasetError(f"{frame.overlay}: overlay is {overlay.shape} but its image {frame.image} is {image.shape}")
    return np.clip(image.astype(np.int64) + overlay.astype(np.int64), 0, 255).astype(np.uint8)


def _folder_pairs(root: Path) -> list[Frame]:
    images = list_images(_folder(Path(root) / "images", "the folder suite's images"))
    labels = _folder(Path(root) / "labels", "the folder suite's labels")
    frames = _nonempty(_labelled_or_not(images, lambda p: labels / f"{p.stem}.png"), root, "images/NAME.ext, labels/NAME.png")
    return _no_orphan_labels(frames, labels, ".png")


SUITES: dict[str, BenchmarkSuite] = {s.name: s for s in (
    BenchmarkSuite("smiyc-anomaly", "SegmentMeIfYouCan AnomalyTrack", _smiyc("dataset_AnomalyTrack", ".jpg"),
                   LabelValues((0,), (1,)), "AnomalyTrack-all", ANOMALY_SIZES,
                   "dataset_AnomalyTrack/images/FID.jpg, dataset_AnomalyTrack/labels_masks/FID_labels_semantic.png"),
    BenchmarkSuite("smiyc-obstacle", "SegmentMeIfYouCan ObstacleTrack", _smiyc_obstacle,
                   LabelValues((0,), (1,)), "ObstacleTrack-all", OBSTACLE_SIZES,
                   "dataset_ObstacleTrack/images/FID.webp, dataset_ObstacleTrack/labels_masks/FID_labels_semantic.png"),
    BenchmarkSuite("smiyc-laf-noknown", "SegmentMeIfYouCan LostAndFound-testNoKnown", _laf_no_known,
                   LabelValues((1,), tuple(range(2, 201))), "LostAndFound-test", OBSTACLE_SIZES,
                   "leftImg8bit/test/SEQ/FID_leftImg8bit.png, gtCoarse/test/SEQ/FID_gtCoarse_labelIds.png"),
    BenchmarkSuite("road-anomaly", "RoadAnomaly (Lis et al., 2019)", _road_anomaly,
                   LabelValues((0,), (2,)), "RoadAnomaly", ANOMALY_SIZES,
                   "frames/NAME.jpg, frames/NAME.labels/labels_semantic.png", component_metrics=False),
    BenchmarkSuite("fishyscapes-laf", "Fishyscapes Lost & Found (validation)", _fishyscapes_laf,
                   LabelValues((0,), (1,)), "FishyscapesLAF", OBSTACLE_SIZES,
                   "DDDD_LAFID_labels.png (images_root: Lost & Found's leftImg8bit/)", component_metrics=False,
                   options=("images_root",)),
    BenchmarkSuite("fishyscapes-static", "Fishyscapes Static (validation)", _fishyscapes_static,
                   LabelValues((0,), (1,)), "FishyscapesStatic", ANOMALY_SIZES,
                   "DDDD_CSID_labels.png + DDDD_CSID_rgb.npz (images_root: Cityscapes' leftImg8bit/)",
                   component_metrics=False, options=("images_root",)),
)}


def folder_suite(in_dist: tuple[int, ...] = (0,), anomaly: tuple[int, ...] = (1,),
                 component_sizes: tuple[int, int] = ANOMALY_SIZES) -> BenchmarkSuite:
    """The generic suite: ``images/NAME.ext`` and ``labels/NAME.png`` with these label values."""
    return BenchmarkSuite("folder", "a labelled folder", _folder_pairs, LabelValues(tuple(in_dist), tuple(anomaly)),
                          "folder", tuple(component_sizes), "images/NAME.ext, labels/NAME.png")


SUITE_NAMES = (*SUITES, "folder")


def suite_named(name: str, **folder_values) -> BenchmarkSuite:
    if name == "folder":
        return folder_suite(**folder_values)
    if name not in SUITES:
        raise KeyError(f"no benchmark suite {name!r}; known: {', '.join(SUITE_NAMES)}")
    return SUITES[name]


class BenchmarkFrames(Dataset):
    """The frames of a suite at native resolution: items ``{"image": uint8 [3, H, W],
    "seg": IGNORE_INDEX everywhere (no classes), "ood_target": 0 / 1 / IGNORE_INDEX, "name",
    "labelled"}``. Only the labelled frames, unless ``labelled_only`` is False: a frame without
    labels is then all void (exported, not scored). A label of another size than its image is
    an error naming both."""

    def __init__(self, suite: BenchmarkSuite, frames: list[Frame], labelled_only: bool = True) -> None:
        self.suite = suite
        self.frames = [f for f in frames if f.label is not None or not labelled_only]

    def __len__(self) -> int:
        return len(self.frames)

    def __getitem__(self, i: int) -> dict:
        frame = self.frames[i]
        image = read_overlaid(frame)
        if frame.label is None:
            target = torch.full(image.shape[:2], IGNORE_INDEX, dtype=torch.int64)
        else:
            label = read_label(frame.label)
            if label.shape != image.shape[:2]:
                raise DatasetError(f"{frame.label}: label is {label.shape[1]}x{label.shape[0]} but its image "
                                   f"{frame.image} is {image.shape[1]}x{image.shape[0]}")
            target = torch.from_numpy(self.suite.labels.target(label).astype(np.int64))
        return {"image": torch.from_numpy(np.ascontiguousarray(image.transpose(2, 0, 1))),
                "seg": torch.full_like(target, IGNORE_INDEX), "ood_target": target, "name": frame.name,
                "labelled": frame.label is not None}


__all__ = ["ANOMALY_SIZES", "OBSTACLE_SIZES", "BenchmarkFrames", "BenchmarkSuite", "Frame", "LabelValues",
           "SUITES", "SUITE_NAMES", "folder_suite", "read_overlaid", "suite_named"]
