"""Confusion matrix of a segmentation, pooled over pixels, ignore pixels excluded."""

from __future__ import annotations

import torch

from selseg.conventions import IGNORE_INDEX


class ConfusionMatrix:
    """``matrix[t, p]`` = number of pixels of true class t predicted as p (int64, [K, K])."""

    def __init__(self, num_classes: int) -> None:
        self.num_classes = num_classes
        self.matrix = torch.zeros(num_classes, num_classes, dtype=torch.int64)

    @classmethod
    def from_matrix(cls, matrix: torch.Tensor) -> "ConfusionMatrix":
        cm = cls(matrix.shape[0])
        cm.matrix = matrix.detach().to("cpu", torch.int64)
        return cm

    def update(self, prediction: torch.Tensor, target: torch.Tensor, mask: torch.Tensor | None = None) -> None:
        """Adds pixels where ``target != IGNORE_INDEX`` (and ``mask``, if given)."""
        valid = target != IGNORE_INDEX
        if mask is not None:
            valid &= mask
        k = self.num_classes
        t = target[valid].long().cpu()
        if t.numel() and int(t.max()) >= k:
            raise ValueError(f"target holds class {int(t.max())} but the confusion matrix has {k} classes")
        idx = t * k + prediction[valid].long().cpu()
        self.matrix += torch.bincount(idx, minlength=k * k).view(k, k)

    def iou(self) -> torch.Tensor:
        """[K] float64 IoU per class; NaN for a class absent from target and prediction."""
        m = self.matrix.double()
        tp = m.diag()
        union = m.sum(0) + m.sum(1) - tp
        return torch.where(union > 0, tp / union.clamp(min=1), torch.nan)

    def miou(self) -> float:
        """Mean IoU over the classes present (NaN IoUs skipped); NaN if there are none."""
        return float(torch.nanmean(self.iou()))

    def pixel_accuracy(self) -> float:
        total = int(self.matrix.sum())
        return float(self.matrix.diag().sum()) / total if total else float("nan")
