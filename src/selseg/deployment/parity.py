"""What a faster inference path costs: an exported graph against the PyTorch checkpoint on the
same frames, through the same evaluation code. Per path: mIoU on a labelled set and its change,
OoD AUROC / AP on a pasted-OoD set and their change, and the share of pixels whose rejection
(at the PyTorch scores' threshold for a coverage) is the same."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import torch
from torch.utils.data import DataLoader

from selseg.conventions import DEFAULT_SCORER, IGNORE_INDEX, OOD_LABEL
from selseg.data.labelled_ood_folder import LabelledOoDFolder
from selseg.deployment.predictor import GraphNetwork, Predictor
from selseg.evaluation.evaluate import evaluate
from selseg.evaluation.scores import SCORERS
from selseg.files import atomic_write_text
from selseg.model.checkpoint import load_checkpoint


def _scores(network, data, score: str) -> list[np.ndarray]:
    out = []
    with torch.no_grad():
        for batch in DataLoader(data, batch_size=1):
            out.append(SCORERS[score](network(batch["image"]))[0].numpy())
    return out


def parity(checkpoint: str | Path, graphs: dict[str, str | Path], *, images: str | Path, labels: str | Path,
           ood_images: str | Path | None = None, ood_labels: str | Path | None = None, score: str = DEFAULT_SCORER,
           coverage: float = 0.6, resize: tuple[int, int] | None = None, ood_id: int = OOD_LABEL,
           ignore_id: int = IGNORE_INDEX, ood_ignore_id: int = IGNORE_INDEX, out: str | Path | None = None) -> dict:
    """{"pytorch": numbers, NAME: numbers and deltas, ...} for each graph of ``graphs``
    (name -> .onnx); written to ``out`` as JSON when given. ``ignore_id``: void in ``labels``,
    ``ood_ignore_id`` in ``ood_labels``."""
    model, meta = load_checkpoint(checkpoint)
    k, names = meta.num_classes, meta.class_names
    clean = LabelledOoDFolder(images, labels, k, ood_id, ignore_id, False, resize)
    pasted = (LabelledOoDFolder(ood_images, ood_labels, k, ood_id, ood_ignore_id, False, resize)
              if ood_images is not None else None)
    networks = {"pytorch": model, **{name: GraphNetwork(Predictor(path, score=score)) for name, path in graphs.items()}}
    reference = _scores(model, clean, score)
    threshold = float(np.quantile(np.concatenate([s.ravel() for s in reference]), coverage))
    result = {"checkpoint": str(checkpoint), "score": score, "coverage": coverage, "threshold": threshold,
              "images": str(images), "ood_images": str(ood_images) if ood_images else None,
              "resize": list(resize) if resize else None, "paths": {}}
    base = None
    for name, network in networks.items():
        seg = evaluate(network, clean, names, scorers=(score,)).segmentation()
        row = {"miou": seg["seg"]["miou"], "miou_at_coverage": seg["coverage"][score]["miou_at"].get(str(coverage))}
        if pasted is not None:
            ood = evaluate(network, pasted, names, scorers=(score,)).ood()[score]
            row.update(auroc=ood["auroc"], ap=ood["ap"])
        scores = reference if name == "pytorch" else _scores(network, clean, score)
        same = sum(int(((s >= threshold) == (r >= threshold)).sum()) for s, r in zip(scores, reference))
        row["rejected_agreement"] = same / sum(r.size for r in reference)
        if base is None:
            base = row
        else:
            row.update({f"delta_{key}": row[key] - base[key] for key in ("miou", "auroc", "ap") if key in row})
        result["paths"][name] = row
    if out is not None:
        atomic_write_text(Path(out), json.dumps(result, indent=2))
    return result
