"""``selseg make-shifted-testset``: the frames of a labelled folder under distribution shifts
(``corruptions.py``), written as a labelled folder again (``images/``, ``labels/``, the labels
unchanged but for a nearest-neighbour resize) with a manifest naming each frame's source,
corruption, family and severity. Built on a pasted-OoD folder it gives the OoD task under shift
(objects pasted first, then the whole frame corrupted, as a camera would see them)."""

from __future__ import annotations

import itertools
import json
from pathlib import Path

import numpy as np
from PIL import Image

from selseg.conventions import IGNORE_INDEX
from selseg.data.image_io import read_label, read_rgb, resized
from selseg.data.segnet_layout import find_pairs
from selseg.evaluation.corruptions import CORRUPTIONS, SEVERITIES, corrupt
from selseg.files import atomic_write_text
from selseg.progress import ProgressCallback, tracked

SEPARATOR = "__"  # NAME__CORRUPTION-sSEVERITY


def shifted_name(stem: str, corruption: str, severity: int) -> str:
    return f"{stem}{SEPARATOR}{corruption}-s{severity}"


def assignments(frames: int, corruptions: list[str], severities: list[int], copies: int | None,
                seed: int) -> list[list[tuple[str, int]]]:
    """Per frame, its (corruption, severity) pairs: every pair (``copies=None``), or ``copies``
    distinct pairs dealt from shuffled rounds of all pairs, so each pair gets as many frames as
    the pool allows (counts differ by at most one)."""
    grid = list(itertools.product(corruptions, severities))
    if copies is None:
        return [list(grid) for _ in range(frames)]
    if not 1 <= copies <= len(grid):
        raise ValueError(f"copies={copies} must be between 1 and the {len(grid)} (corruption, severity) pairs")
    rng = np.random.default_rng(seed)
    deck: list[tuple[str, int]] = []
    out = []
    for _ in range(frames):
        mine: list[tuple[str, int]] = []
        while len(mine) < copies:
            if not deck:
                deck = [grid[i] for i in rng.permutation(len(grid))]
            pick = next((p for p in deck if p not in mine), None)  # distinct within a frame
            deck.remove(pick)
            mine.append(pick)
        out.append(mine)
    return out


class FolderFrames:
    """The frames of a labelled folder (``images/`` + ``labels/``, same stems), labels as stored."""

    def __init__(self, images: str | Path, labels: str | Path) -> None:
        self.images, self.labels = Path(images), Path(labels)
        self.pairs = find_pairs(self.images, self.labels)
        manifest = self.images.parent / "manifest.json"
        self.manifest = json.loads(manifest.read_text()) if manifest.is_file() else {}

    def __len__(self) -> int:
        return len(self.pairs)

    def __getitem__(self, index: int) -> tuple[str, np.ndarray, np.ndarray]:
        pair = self.pairs[index]
        image, label = read_rgb(pair.image), read_label(pair.label)
        if image.shape[:2] != label.shape:
            raise ValueError(f"{pair.image} is {image.shape[:2]} (HxW) but its label {pair.label} is {label.shape}")
        return pair.image.stem, image, label

    def describe(self) -> dict:
        return {"images": str(self.images), "labels": str(self.labels)}


class DatasetFrames:
    """The frames of a labelled dataset split (:func:`selseg.data.formats.labelled_dataset`),
    labels as train ids with void written as ``ignore_id``."""

    def __init__(self, dataset, ignore_id: int, description: dict) -> None:
        self.dataset, self.ignore_id, self.description = dataset, ignore_id, description
        table = getattr(dataset, "class_table", None)
        self.manifest = {"class_table": table.to_dict() if table is not None else None, "ignore_id": ignore_id}

    def __len__(self) -> int:
        return len(self.dataset)

    def __getitem__(self, index: int) -> tuple[str, np.ndarray, np.ndarray]:
        item = self.dataset[index]
        seg = item["seg"].numpy()
        return item["name"], item["image"].permute(1, 2, 0).numpy(), np.where(seg == IGNORE_INDEX, self.ignore_id,
                                                                             seg).astype(np.uint8)

    def describe(self) -> dict:
        return self.description


def frame_groups(images: str | Path, key: str) -> dict[str, str]:
    """Image name -> the ``key`` (e.g. ``family``, ``corruption``, ``severity``) its test set's
    manifest records for it; a subset written by ``select-hardest`` is looked up in the set it
    was selected from. A ValueError names the manifest that lacks it."""
    manifest_path = Path(images).parent / "manifest.json"
    if not manifest_path.is_file():
        raise ValueError(f"{manifest_path}: no manifest, so no {key!r} per image (build the set with "
                         "make-shifted-testset)")
    manifest = json.loads(manifest_path.read_text())
    frames = manifest.get("frames")
    if "selected_from" in manifest and isinstance(frames, list):
        source = frame_groups(manifest["selected_from"], key)
        return {name: source[name] for name in frames}
    if not isinstance(frames, dict) or not all(isinstance(f, dict) and key in f for f in frames.values()):
        raise ValueError(f"{manifest_path}: its frames do not record {key!r}")
    return {name: str(frame[key]) for name, frame in frames.items()}


def _resized(image: np.ndarray, label: np.ndarray, size: tuple[int, int] | None) -> tuple[np.ndarray, np.ndarray]:
    return (image, label) if size is None else (resized(image, size), resized(label, size, nearest=True))


def make_shifted_testset(frames, out: str | Path, corruptions: list[str], severities: tuple[int, ...] = SEVERITIES,
                         copies: int | None = None, seed: int = 0, resize: tuple[int, int] | None = None,
                         class_table: dict | None = None, ood_id: int | None = None, ignore_id: int | None = None,
                         limit: int | None = None, progress: ProgressCallback | None = None) -> Path:
    """Writes ``out/images/NAME__CORRUPTION-sS.png``, the matching ``out/labels/`` and
    ``out/manifest.json`` for ``frames`` (:class:`FolderFrames` or :class:`DatasetFrames`).

    ``resize`` (H, W): frames are corrupted at this size (ImageNet-C's parameters are in pixels:
    corrupt at the size the model will see). ``class_table`` / ``ood_id`` / ``ignore_id`` are
    recorded in the manifest; unset, they are taken from the source's manifest when it has one.
    Frame ``i``'s corruption ``c`` at severity ``s`` is seeded by (seed, i, c, s)."""
    for name in corruptions:
        if name not in CORRUPTIONS:
            raise ValueError(f"unknown corruption {name!r}: known are {list(CORRUPTIONS)}")
    bad = [s for s in severities if s not in SEVERITIES]
    if bad or not severities:
        raise ValueError(f"severities {list(severities)} must be a non-empty subset of {list(SEVERITIES)}")
    count = len(frames) if limit is None else min(limit, len(frames))
    recorded = frames.manifest
    out = Path(out)
    (out / "images").mkdir(parents=True, exist_ok=True)
    (out / "labels").mkdir(parents=True, exist_ok=True)
    plan = assignments(count, list(corruptions), list(severities), copies, seed)
    manifest = {"source": frames.describe(),
                "class_table": class_table if class_table is not None else recorded.get("class_table"),
                "ood_id": ood_id if ood_id is not None else recorded.get("ood_id"),
                "ignore_id": ignore_id if ignore_id is not None else recorded.get("ignore_id"),
                "seed": seed, "severities": list(severities), "copies": copies,
                "resize": list(resize) if resize else None,
                "corruptions": {c: CORRUPTIONS[c].family for c in corruptions}, "frames": {}}
    jobs = [(index, corruption, severity) for index, mine in enumerate(plan) for corruption, severity in mine]
    order = {c: i for i, c in enumerate(CORRUPTIONS)}
    loaded = (None, "", None, None)  # (index, stem, image, label) of the frame being corrupted
    for index, corruption, severity in tracked(jobs, "corrupting frames", len(jobs), progress):
        if loaded[0] != index:
            stem, image, label = frames[index]
            loaded = (index, stem, *_resized(image, label, resize))
        _, stem, image, label = loaded
        name = shifted_name(stem, corruption, severity)
        frame_seed = int(np.random.SeedSequence((seed, index, order[corruption], severity)).generate_state(1)[0])
        Image.fromarray(corrupt(image, corruption, severity, frame_seed)).save(out / "images" / f"{name}.png")
        Image.fromarray(label).save(out / "labels" / f"{name}.png")
        manifest["frames"][name] = {"source": stem, "corruption": corruption,
                                    "family": CORRUPTIONS[corruption].family, "severity": severity}
    atomic_write_text(out / "manifest.json", json.dumps(manifest, indent=2))
    return out


def preview_corruptions(image: np.ndarray, out: str | Path, corruptions: list[str] | None = None,
                        severities: tuple[int, ...] = (1, 3, 5), seed: int = 0, title: str | None = None) -> Path:
    """A PNG grid of ``image`` under every corruption (rows) at ``severities`` (columns), the
    clean frame first, for docs/."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    corruptions = list(corruptions or CORRUPTIONS)
    columns = len(severities) + 1
    aspect = image.shape[1] / image.shape[0]
    fig, axes = plt.subplots(len(corruptions), columns, figsize=(1.6 * aspect * columns, 1.6 * len(corruptions)),
                             squeeze=False)
    for row, name in enumerate(corruptions):
        axes[row, 0].imshow(image)
        axes[row, 0].set_ylabel(f"{name}\n({CORRUPTIONS[name].family})", fontsize=7)
        for col, severity in enumerate(severities, start=1):
            axes[row, col].imshow(corrupt(image, name, severity, seed))
        for col in range(columns):
            axes[row, col].set_xticks([])
            axes[row, col].set_yticks([])
            if row == 0:
                axes[row, col].set_title("clean" if col == 0 else f"severity {severities[col - 1]}", fontsize=8)
    if title:
        fig.suptitle(title, fontsize=9)
    fig.tight_layout(rect=(0, 0, 1, 0.985 if title else 1))
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=90)  # .jpg keeps a 17-row grid of noisy frames small enough for docs/
    plt.close(fig)
    return out
