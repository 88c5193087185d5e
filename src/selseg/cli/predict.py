"""``selseg predict``: segmentation, OoD score and rejected region for images or folders."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import torch
from PIL import Image

from selseg.cli.calibrate import calibration_path
from selseg.cli.export import model_from_checkpoint
from selseg.config import ConfigError
from selseg.data.class_table import ClassTable
from selseg.data.errors import DatasetError
from selseg.data.image_io import IMAGE_EXTENSIONS, list_images, read_rgb
from selseg.evaluation.scores import SCORERS
from selseg.training.module import Normalize


def gather_inputs(inputs: list[str]) -> list[Path]:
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


def resolve_threshold(checkpoint: str, threshold: float | None, coverage: float | None, score: str) -> float | None:
    if threshold is not None and coverage is not None:
        raise ConfigError("give --threshold or --coverage, not both")
    if coverage is None:
        return threshold
    path = calibration_path(checkpoint)
    if not path.is_file():
        raise ConfigError(f"--coverage needs {path}: run selseg calibrate on a validation set first")
    table = json.loads(path.read_text())["scorers"].get(score, {}).get("coverage_thresholds", {})
    key = next((k for k in table if abs(float(k) - coverage) < 1e-9), None)
    if key is None:
        raise ConfigError(f"{path} has no {score} threshold for coverage {coverage}; it has {sorted(table)}")
    return float(table[key])


def heat(score: np.ndarray) -> np.ndarray:
    import matplotlib

    return (matplotlib.colormaps["magma"](np.clip(score, 0, 1))[..., :3] * 255).astype(np.uint8)


@torch.no_grad()
def run_predict(checkpoint: str, inputs: list[str], out: str, threshold: float | None = None,
                coverage: float | None = None, score: str = "ood_decoder", resize=None) -> list[Path]:
    if score not in SCORERS:
        raise ConfigError(f"--score {score!r} is not a scorer; known: {sorted(SCORERS)}")
    t = resolve_threshold(checkpoint, threshold, coverage, score)
    model, meta = model_from_checkpoint(checkpoint)
    table = ClassTable.from_dict(meta["class_table"])
    out_dir = Path(out)
    out_dir.mkdir(parents=True, exist_ok=True)
    normalize = Normalize()
    files = gather_inputs(inputs)
    for path in files:
        rgb = read_rgb(path)
        x = torch.from_numpy(rgb).permute(2, 0, 1)[None]
        if resize:
            x = torch.nn.functional.interpolate(x.float(), size=tuple(resize), mode="bilinear", antialias=True,
                                                align_corners=False).round().clamp(0, 255).to(torch.uint8)
        outputs = model(normalize(x))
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
    return files
