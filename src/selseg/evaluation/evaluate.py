"""Runs a trained model over a dataset and computes the selective-segmentation metrics."""

from __future__ import annotations

import torch
from torch.utils.data import DataLoader, Dataset

from selseg.conventions import IGNORE_INDEX, OOD
from selseg.evaluation.confusion import ConfusionMatrix
from selseg.evaluation.ood_metrics import ood_metrics
from selseg.evaluation.scores import SCORERS
from selseg.evaluation.selective import coverage_curve, miou_at
from selseg.training.module import Normalize

MIOU_COVERAGES = (0.9, 0.8, 0.6, 0.4)


@torch.no_grad()
def collect(model: torch.nn.Module, dataset: Dataset, batch_size: int = 4, device: str = "cpu",
            scorers: tuple[str, ...] = tuple(SCORERS)) -> dict[str, torch.Tensor]:
    """Pooled per-pixel arrays over the dataset: ``prediction``, ``seg``, ``ood_target`` (if
    the items have it) and ``score/NAME`` for each scorer, each 1-D (flattened)."""
    model = model.to(device).eval()
    normalize = Normalize().to(device)
    pooled: dict[str, list[torch.Tensor]] = {}
    for batch in DataLoader(dataset, batch_size=batch_size, shuffle=False):
        outputs = model(normalize(batch["image"].to(device)))
        arrays = {"prediction": outputs["seg_logits"].argmax(1).to(torch.uint8), "seg": batch["seg"]}
        if "ood_target" in batch:
            arrays["ood_target"] = batch["ood_target"]
        for name in scorers:
            arrays[f"score/{name}"] = SCORERS[name](outputs)
        for key, value in arrays.items():
            pooled.setdefault(key, []).append(value.reshape(-1).cpu())
    return {k: torch.cat(v) for k, v in pooled.items()}


def segmentation_metrics(pooled: dict[str, torch.Tensor], class_names: tuple[str, ...]) -> dict:
    """mIoU, per-class IoU, and per scorer the coverage curve, mIoU at 90/80/60/40% and AURC."""
    k = len(class_names)
    cm = ConfusionMatrix(k)
    cm.update(pooled["prediction"], pooled["seg"])
    valid = pooled["seg"] != IGNORE_INDEX
    result = {"seg": {"miou": cm.miou(), "pixel_accuracy": cm.pixel_accuracy(),
                      "per_class_iou": dict(zip(class_names, cm.iou().tolist()))}, "coverage": {}}
    for key in [k_ for k_ in pooled if k_.startswith("score/")]:
        cov = coverage_curve(pooled[key][valid].float(), pooled["prediction"][valid], pooled["seg"][valid], k)
        result["coverage"][key.split("/", 1)[1]] = {
            "curve": cov["curve"], "aurc": cov["aurc"],
            "miou_at": {str(c): miou_at(cov["curve"], c) for c in MIOU_COVERAGES}}
    return result


def ood_detection_metrics(pooled: dict[str, torch.Tensor]) -> dict:
    """Per scorer: best IoU and its threshold, AUROC, AP, FPR95 (void pixels excluded)."""
    valid = pooled["ood_target"] != IGNORE_INDEX
    labels = pooled["ood_target"][valid] == OOD
    return {key.split("/", 1)[1]: ood_metrics(pooled[key][valid].float(), labels)
            for key in pooled if key.startswith("score/")}
