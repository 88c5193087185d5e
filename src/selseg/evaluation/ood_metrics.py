"""OoD detection metrics over pixels pooled across a dataset; OoD is the positive class and
higher scores mean more OoD. Conventions follow scikit-learn: AUROC by the trapezoid rule
over the ROC at every distinct threshold, AP as the step-wise sum of precision x recall
increments (``average_precision_score``); FPR95 is the FPR at the first threshold (from
high to low) where TPR >= 0.95. These are exact (sort-based) on the pixels given."""

from __future__ import annotations

from dataclasses import dataclass

import torch


@dataclass
class OoDCurve:
    thresholds: torch.Tensor  # [T] distinct scores, descending: "score >= t is OoD"
    tp: torch.Tensor  # [T] true positives at each threshold (float64)
    fp: torch.Tensor  # [T]
    positives: int
    negatives: int


def ood_curve(scores: torch.Tensor, is_ood: torch.Tensor) -> OoDCurve:
    """Cumulative counts at every distinct threshold, from 1-D scores and bool labels."""
    scores = scores.reshape(-1).double()
    labels = is_ood.reshape(-1).bool()
    order = torch.argsort(scores, descending=True, stable=True)
    s, y = scores[order], labels[order].double()
    tp = torch.cumsum(y, 0)
    fp = torch.cumsum(1 - y, 0)
    last = torch.ones_like(s, dtype=torch.bool)
    last[:-1] = s[1:] != s[:-1]  # the last index of each run of equal scores
    return OoDCurve(s[last], tp[last], fp[last], int(labels.sum()), int((~labels).sum()))


def auroc(curve: OoDCurve) -> float:
    if curve.positives == 0 or curve.negatives == 0:
        return float("nan")
    tpr = torch.cat([torch.zeros(1, dtype=torch.float64), curve.tp / curve.positives])
    fpr = torch.cat([torch.zeros(1, dtype=torch.float64), curve.fp / curve.negatives])
    return float(torch.trapezoid(tpr, fpr))


def average_precision(curve: OoDCurve) -> float:
    if curve.positives == 0:
        return float("nan")
    recall = curve.tp / curve.positives
    precision = curve.tp / (curve.tp + curve.fp)
    previous = torch.cat([torch.zeros(1, dtype=torch.float64), recall[:-1]])
    return float(((recall - previous) * precision).sum())


def fpr_at_tpr(curve: OoDCurve, tpr_level: float = 0.95) -> float:
    if curve.positives == 0 or curve.negatives == 0:
        return float("nan")
    tpr = curve.tp / curve.positives
    first = int(torch.nonzero(tpr >= tpr_level - 1e-12)[0])
    return float(curve.fp[first] / curve.negatives)


def iou_curve(curve: OoDCurve) -> torch.Tensor:
    """IoU of the predicted OoD region (score >= t) with the true one, at each threshold."""
    return curve.tp / (curve.positives + curve.fp)


def best_iou(curve: OoDCurve) -> tuple[float, float]:
    """(best IoU over thresholds, its threshold): the paper's Table I metric (optimistic)."""
    ious = iou_curve(curve)
    if ious.numel() == 0:  # no scored pixel at all: nothing to threshold
        return float("nan"), float("nan")
    i = int(torch.argmax(ious))
    return float(ious[i]), float(curve.thresholds[i])


def iou_at(curve: OoDCurve, threshold: float) -> float:
    """IoU of the region ``score >= threshold``."""
    i = torch.nonzero(curve.thresholds >= threshold)
    tp = float(curve.tp[int(i[-1])]) if i.numel() else 0.0
    fp = float(curve.fp[int(i[-1])]) if i.numel() else 0.0
    return tp / (curve.positives + fp) if curve.positives + fp else float("nan")


def ood_metrics(scores: torch.Tensor, is_ood: torch.Tensor) -> dict[str, float]:
    return curve_metrics(ood_curve(scores, is_ood))


def curve_metrics(curve: OoDCurve) -> dict[str, float]:
    """Best IoU and its threshold, AUROC, AP and FPR95 of one curve."""
    iou, threshold = best_iou(curve)
    return {"best_iou": iou, "best_threshold": threshold, "auroc": auroc(curve),
            "ap": average_precision(curve), "fpr95": fpr_at_tpr(curve, 0.95)}
