"""Selective segmentation: mIoU of the accepted pixels as a function of coverage."""

from __future__ import annotations

import math

import torch

from selseg.evaluation.confusion import ConfusionMatrix

COVERAGES = tuple(round(1.0 - 0.05 * i, 2) for i in range(20))  # 1.00, 0.95, ..., 0.05


def coverage_curve(scores: torch.Tensor, prediction: torch.Tensor, target: torch.Tensor, num_classes: int,
                   coverages: tuple[float, ...] = COVERAGES) -> dict:
    """Accept the ``ceil(c x N)`` labelled pixels with the lowest OoD score (ties broken by
    order), for each coverage c; report the mIoU and pixel risk of the accepted pixels.

    Args:
        scores, prediction, target: 1-D over the labelled pixels of a dataset (pooled).

    Returns:
        ``{"curve": [{"coverage", "miou", "risk"}], "aurc": float}`` with risk = 1 - pixel
        accuracy of the accepted pixels and AURC the mean selective risk over every prefix
        size 1..N (the exact area under the risk-coverage curve).
    """
    order = torch.argsort(scores.reshape(-1).double(), stable=True)
    pred, true = prediction.reshape(-1)[order], target.reshape(-1)[order]
    n = true.numel()
    curve = []
    for c in coverages:
        k = max(1, math.ceil(c * n - 1e-9))
        cm = ConfusionMatrix(num_classes)
        cm.update(pred[:k], true[:k])
        curve.append({"coverage": c, "miou": cm.miou(), "risk": 1.0 - cm.pixel_accuracy()})
    errors = torch.cumsum((pred != true).double(), 0)
    aurc = float((errors / torch.arange(1, n + 1, dtype=torch.float64)).mean()) if n else float("nan")
    return {"curve": curve, "aurc": aurc}


def miou_at(curve: list[dict], coverage: float) -> float:
    """The curve's mIoU at ``coverage`` (must be one of the curve's coverages)."""
    for point in curve:
        if abs(point["coverage"] - coverage) < 1e-9:
            return point["miou"]
    raise KeyError(f"coverage {coverage} not on the curve")
