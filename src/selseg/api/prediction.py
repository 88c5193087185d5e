"""Segmenting images: segmentation, OoD score and the rejected region, written per image."""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
from PIL import Image

from selseg.api.arguments import ArgumentError, check_resize, check_scorer
from selseg.conventions import DEFAULT_SCORER
from selseg.data.errors import DatasetError
from selseg.data.image_io import IMAGE_EXTENSIONS, list_images, read_rgb
from selseg.evaluation.calibration import Calibration, calibration_path
from selseg.evaluation.scores import SCORERS
from selseg.model.checkpoint import load_checkpoint
from selseg.progress import ProgressCallback, tracked


@dataclass
class PredictionRun:
    """What :func:`predict` wrote: the images it read, the threshold it rejected at, the folder."""

    images: list[Path]
    threshold: float | None
    out: Path


def gather_inputs(inputs: list[str | Path]) -> list[Path]:
    """Image files, and the images of folders (recursively), in the order given."""
    files: list[Path] = []
    for item in inputs:
        path = Path(item)
        if path.is_dir():
            found = list_images(path, recursive=True)
            if not found:
                raise DatasetError(f"{path}: no images found")
            files += found
        elif path.is_file() and path.suffix.lower() in IMAGE_EXTENSIONS:
            files.append(path)
        else:
            raise DatasetError(f"{path}: not an image file or folder")
    return files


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
    """Segments image files and folders; per image ``STEM_seg_ids.png`` (train ids),
    ``STEM_seg.png`` (palette), ``STEM_ood.npy`` / ``STEM_ood.png`` (the score), with a
    threshold (or a calibrated ``coverage``) ``STEM_rejected.png``, and ``STEM_overlay.png``;
    ``predict.json`` lists what was done."""
    check_scorer(score)
    resize = check_resize(resize)
    t = resolve_threshold(checkpoint, threshold, coverage, score)
    model, meta = load_checkpoint(checkpoint)
    table = meta.class_table
    out_dir = Path(out)
    out_dir.mkdir(parents=True, exist_ok=True)
    files = gather_inputs(inputs)
    for path in tracked(files, "predicting", len(files), progress):
        rgb = read_rgb(path)
        x = torch.from_numpy(rgb).permute(2, 0, 1)[None]
        if resize:
            x = torch.nn.functional.interpolate(x.float(), size=tuple(resize), mode="bilinear", antialias=True,
                                                align_corners=False).round().clamp(0, 255).to(torch.uint8)
        outputs = model(x)
        ids = outputs["seg_logits"][0].argmax(0).numpy().astype(np.uint8)
        s = SCORERS[score](outputs)[0].numpy().astype(np.float32)
        stem = path.stem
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
    (out_dir / "predict.json").write_text(json.dumps({"checkpoint": str(checkpoint), "score": score, "threshold": t,
                                                      "coverage": coverage, "images": [str(p) for p in files]}, indent=2))
    return PredictionRun(files, t, out_dir)
