"""Component-level OoD metrics of the SegmentMeIfYouCan benchmark (Chan et al., 2021):
sIoU of ground-truth components, PPV of predicted components, and F1 averaged over the
sIoU / PPV thresholds tau = 0.25, 0.30, ..., 0.75.

Conventions, as in the benchmark's evaluator:
- the prediction is ``score >= threshold`` outside void (the benchmark writes ``>``; selseg's
  thresholds are the lower edges of score regions ``>= t``, as for the pixel IoU), components are 8-connected
  (3 x 3 structuring element) and labelled on the whole frame;
- predicted components smaller than ``min_pred_size`` pixels are dropped; ground-truth
  components smaller than ``min_gt_size`` pixels become void;
- counts are then taken over the non-void pixels only;
- sIoU(k) of a ground-truth component k: with K the predicted components meeting k,
  |k ∩ K| / (|k ∪ K| - |K ∩ other ground-truth components|);
- PPV(j) of a predicted component j: the share of its pixels on any ground-truth component;
- a ground-truth component is a TP at tau when sIoU >= tau, else a FN; a predicted component
  is a FP when PPV < tau; F1(tau) = 2 TP / (2 TP + FN + FP), all pooled over the dataset;
- sIoU gt and PPV are means over every component of the dataset.

The benchmark's own size filters are 500 / 100 pixels (AnomalyTrack) and 50 / 10
(ObstacleTrack) at its full resolution; scale them with the evaluation resolution.
"""

from __future__ import annotations

import numpy as np
from scipy import ndimage

# the benchmark's own values (0.6000000000000001 included: exact ties count as it counts them)
TAUS = tuple(np.linspace(0.25, 0.75, 11).tolist())
EIGHT_CONNECTED = np.ones((3, 3), dtype=np.int64)


def frame_components(score: np.ndarray, is_ood: np.ndarray, void: np.ndarray, threshold: float,
                     min_pred_size: int, min_gt_size: int) -> tuple[np.ndarray, np.ndarray]:
    """(sIoU of each ground-truth component, PPV of each predicted component) of one frame."""
    gt, n_gt = ndimage.label(is_ood & ~void, EIGHT_CONNECTED)
    pred, n_pred = ndimage.label((score >= threshold) & ~void, EIGHT_CONNECTED)
    if n_pred:
        small = np.bincount(pred.ravel(), minlength=n_pred + 1) < min_pred_size
        small[0] = False
        pred[small[pred]] = 0
    roi = ~void
    if n_gt:
        small = np.bincount(gt.ravel(), minlength=n_gt + 1) < min_gt_size
        small[0] = False
        roi &= ~small[gt]
    g, p = gt[roi].astype(np.int64), pred[roi].astype(np.int64)
    # joint[i, j] = pixels of ground-truth component i and predicted component j (0 = none)
    joint = np.bincount(g * (n_pred + 1) + p, minlength=(n_gt + 1) * (n_pred + 1)).reshape(n_gt + 1, n_pred + 1)
    gt_size, pred_size = joint.sum(axis=1), joint.sum(axis=0)
    gt_ids = np.flatnonzero(gt_size[1:]) + 1
    pred_ids = np.flatnonzero(pred_size[1:]) + 1
    on_gt = joint[1:, :].sum(axis=0)  # per predicted component: pixels on any ground-truth component
    siou = np.empty(len(gt_ids))
    for n, i in enumerate(gt_ids):
        meets = joint[i, 1:] > 0  # predicted components touching k
        intersection = joint[i, 1:][meets].sum()
        union_pred = pred_size[1:][meets].sum()
        adjustment = (on_gt[1:][meets] - joint[i, 1:][meets]).sum()  # their pixels on other gt components
        siou[n] = intersection / (union_pred + gt_size[i] - intersection - adjustment)
    ppv = on_gt[pred_ids] / pred_size[pred_ids]
    return siou, ppv


class ComponentMetrics:
    """Accumulates the component metrics over frames at one fixed score threshold, in memory
    independent of the number of frames (sums and counts only)."""

    def __init__(self, threshold: float, min_pred_size: int = 500, min_gt_size: int = 100) -> None:
        self.threshold, self.min_pred_size, self.min_gt_size = threshold, min_pred_size, min_gt_size
        self.siou_sum = self.ppv_sum = 0.0
        self.gt_count = self.pred_count = 0
        self.tp = np.zeros(len(TAUS), np.int64)
        self.fp = np.zeros(len(TAUS), np.int64)

    def update(self, score: np.ndarray, is_ood: np.ndarray, void: np.ndarray) -> None:
        siou, ppv = frame_components(score, is_ood, void, self.threshold, self.min_pred_size, self.min_gt_size)
        self.siou_sum += float(siou.sum())
        self.ppv_sum += float(ppv.sum())
        self.gt_count += len(siou)
        self.pred_count += len(ppv)
        taus = np.asarray(TAUS)
        self.tp += (siou[:, None] >= taus).sum(axis=0)
        self.fp += (ppv[:, None] < taus).sum(axis=0)

    def result(self) -> dict:
        fn = self.gt_count - self.tp
        denom = 2 * self.tp + fn + self.fp
        f1 = np.where(denom > 0, 2 * self.tp / np.maximum(denom, 1), np.nan)
        nan = float("nan")
        return {"threshold": self.threshold, "min_pred_size": self.min_pred_size, "min_gt_size": self.min_gt_size,
                "siou_gt": self.siou_sum / self.gt_count if self.gt_count else nan,
                "ppv": self.ppv_sum / self.pred_count if self.pred_count else nan,
                "mean_f1": float(np.mean(f1)) if self.gt_count + self.pred_count else nan,
                "f1": {f"{t:.2f}": float(v) for t, v in zip(TAUS, f1)},
                "gt_components": self.gt_count, "pred_components": self.pred_count}
