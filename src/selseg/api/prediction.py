"""Segmenting images: segmentation, OoD score and the rejected region, written per image."""

from __future__ import annotations

import json
from collections import defaultdict
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import torch
from PIL import Image

from selseg.api.arguments import ArgumentError, check_fraction, check_resize, check_scorer
from selseg.conventions import DEFAULT_SCORER
from selseg.data.errors import DatasetError
from selseg.data.image_io import IMAGE_EXTENSIONS, list_images, read_rgb
from selseg.evaluation.calibration import Calibration, calibration_path
from selseg.evaluation.scores import SCORERS
from selseg.model.checkpoint import load_checkpoint
from selseg.progress import ProgressCallback, tracked


OUTPUT_SUFFIXES = ("_seg_ids.png", "_seg.png", "_ood.npy", "_ood.png", "_rejected.png", "_overlay.png")


@dataclass
class PredictionRun:
    """What :func:`predict` wrote: the images it read, the threshold it rejected at, the folder,
    and the name each image's outputs start with (``names[i]`` for ``images[i]``)."""

    images: list[Path]
    threshold: float | None
    out: Path
    names: list[str] = field(default_factory=list)


def gather_inputs(inputs: list[str | Path]) -> list[Path]:
    """Image files, and the images of folders (recursively), in the order given; a file
    reached twice (a folder and a file in it) once."""
    files: list[Path] = []
    seen: set[Path] = set()
    for item in inputs:
        path = Path(item)
        if path.is_dir():
            found = list_images(path, recursive=True)
            if not found:
                raise DatasetError(f"{path}: no images found")
        elif path.is_file() and path.suffix.lower() in IMAGE_EXTENSIONS:
            found = [path]
        else:
            raise DatasetError(f"{path}: not an image file or folder")
        for f in found:
            if f.resolve() not in seen:
                seen.add(f.resolve())
                files.append(f)
    return files


def output_names(files: list[Path]) -> list[str]:
    """The name each file's outputs start with: its stem, unique among ``files`` (compared
    without case, as on macOS and Windows file systems). Files whose stems collide are told
    apart by as many of their parent folders as it takes, joined with ``__``
    (``left__frame``, ``right__frame``), and by their extension where only it differs
    (``frame.jpg``, ``frame.png``); every other file keeps its stem. A collision that remains
    is an ArgumentError naming both files."""
    groups: dict[str, list[int]] = defaultdict(list)
    for i, f in enumerate(files):
        groups[f.stem.lower()].append(i)
    names = [f.stem for f in files]
    for members in groups.values():
        if len(members) > 1:
            for i, name in zip(members, _told_apart([files[i].resolve() for i in members])):
                names[i] = name
    first: dict[str, int] = {}
    for i, name in enumerate(names):
        j = first.setdefault(name.lower(), i)
        if j != i:
            raise ArgumentError(f"inputs: {files[j]} and {files[i]} would both write {name}_*; predict them into "
                                f"separate out folders")
    return names


def _told_apart(paths: list[Path]) -> list[str]:
    """Names for files of one stem: the fewest parent folders (then the extension) that make
    them differ; the stems alone where nothing does (the caller refuses those)."""
    depth = max(len(p.parent.parts) for p in paths)
    for k in range(depth + 1):
        for with_suffix in (False, True):
            names = ["__".join([*(p.parent.parts[1:][-k:] if k else ()), p.stem]) + (p.suffix if with_suffix else "")
                     for p in paths]
            if len({n.lower() for n in names}) == len(names):
                return names
    return [p.stem for p in paths]


def resolve_threshold(checkpoint: str | Path, threshold: float | None, coverage: float | None, score: str) -> float | None:
    """The rejection threshold: ``threshold`` itself, or the one the checkpoint's calibration
    file gives ``score`` for ``coverage``."""
    if threshold is not None and coverage is not None:
        raise ArgumentError("give threshold or coverage, not both")
    if coverage is None:
        return threshold
    path = calibration_path(checkpoint)
    if not path.is_file():
        raise ArgumentError(f"coverage needs {path}: run selseg calibrate on a validation set first")
    try:
        return Calibration.read(path).coverage_threshold(score, coverage)
    except KeyError as err:
        raise ArgumentError(err.args[0]) from None


def heat(score: np.ndarray) -> np.ndarray:
    import matplotlib

    return (matplotlib.colormaps["magma"](np.clip(score, 0, 1))[..., :3] * 255).astype(np.uint8)


@torch.no_grad()
def predict(checkpoint: str | Path, inputs: list[str | Path], *, out: str | Path, threshold: float | None = None,
            coverage: float | None = None, score: str = DEFAULT_SCORER, resize: tuple[int, int] | None = None,
            progress: ProgressCallback | None = None) -> PredictionRun:
    """Segments image files and folders; per image ``NAME_seg_ids.png`` (train ids),
    ``NAME_seg.png`` (palette), ``NAME_ood.npy`` / ``NAME_ood.png`` (the score), with a
    threshold (or a calibrated ``coverage``) ``NAME_rejected.png``, and ``NAME_overlay.png``;
    NAME is the image's stem, or where stems collide (two folders holding ``frame.png``,
    ``frame.png`` beside ``frame.jpg``) the names :func:`output_names` gives. ``predict.json``
    lists what was done: every image and the files written for it."""
    check_scorer(score)
    resize = check_resize(resize)
    if threshold is not None:
        check_fraction(threshold, "threshold")  # every scorer's values lie in [0, 1]
    if coverage is not None:
        check_fraction(coverage, "coverage", zero=False)
    t = resolve_threshold(checkpoint, threshold, coverage, score)
    files = gather_inputs(inputs)
    names = output_names(files)  # before anything is written
    model, meta = load_checkpoint(checkpoint)
    table = meta.class_table
    out_dir = Path(out)
    out_dir.mkdir(parents=True, exist_ok=True)
    written = []
    for path, stem in tracked(list(zip(files, names)), "predicting", len(files), progress):
        rgb = read_rgb(path)
        x = torch.from_numpy(rgb).permute(2, 0, 1)[None]
        if resize:
            x = torch.nn.functional.interpolate(x.float(), size=tuple(resize), mode="bilinear", antialias=True,
                                                align_corners=False).round().clamp(0, 255).to(torch.uint8)
        outputs = model(x)
        ids = outputs["seg_logits"][0].argmax(0).numpy().astype(np.uint8)
        s = SCORERS[score](outputs)[0].numpy().astype(np.float32)
        Image.fromarray(ids).save(out_dir / f"{stem}_seg_ids.png")
        Image.fromarray(table.colorize(ids)).save(out_dir / f"{stem}_seg.png")
        np.save(out_dir / f"{stem}_ood.npy", s)
        Image.fromarray(heat(s)).save(out_dir / f"{stem}_ood.png")
        image = x[0].permute(1, 2, 0).numpy()
        overlay = (0.5 * image + 0.5 * table.colorize(ids)).astype(np.uint8)
        if t is not None:
            rejected = s >= t
            Image.fromarray(rejected.astype(np.uint8) * 255).save(out_dir / f"{stem}_rejected.png")
            overlay[rejected] = (0.4 * image[rejected] + 0.6 * np.array([255, 0, 255])).astype(np.uint8)
        Image.fromarray(overlay).save(out_dir / f"{stem}_overlay.png")
        written.append({"image": str(path), "name": stem, "outputs": [
            f"{stem}{suffix}" for suffix in OUTPUT_SUFFIXES if t is not None or suffix != "_rejected.png"]})
    (out_dir / "predict.json").write_text(json.dumps({"checkpoint": str(checkpoint), "score": score, "threshold": t,
                                                      "coverage": coverage, "images": [str(p) for p in files],
                                                      "outputs": written}, indent=2))
    return PredictionRun(files, t, out_dir, names)
