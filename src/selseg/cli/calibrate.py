"""``selseg calibrate``: operating points chosen on validation data, stored beside the checkpoint.

The calibration file (``CKPT.calibration.json``) holds, per scorer, the threshold reaching
95% TPR on the validation OoD pixels, the threshold of the best OoD IoU on validation, and the
thresholds reaching target coverages on the validation labelled pixels; and, under
``validation``, the scorer's numbers on the validation set itself (best IoU, AUROC, AP, FPR95;
AURC; the segmentation's mIoU), the ones to choose configurations by. ``selseg evaluate --calibration FILE`` reports the test metrics
at those thresholds, next to the (optimistic) best-over-thresholds numbers.
"""

from __future__ import annotations

import json
from pathlib import Path

from selseg.cli.evaluate import finite
from selseg.cli.export import model_from_checkpoint
from selseg.data.labelled_ood_folder import LabelledOoDFolder
from selseg.evaluation.evaluate import evaluate
from selseg.evaluation.streaming import (coverage_aurc, rates_at, selective_at, threshold_for_coverage,
                                        threshold_for_tpr)


def calibration_path(checkpoint: str | Path) -> Path:
    return Path(f"{checkpoint}.calibration.json")


def run_calibrate(checkpoint: str, images: str, labels: str, ood_id: int = 254, ignore_id: int = 255,
                  ood_only: bool = False, resize=None, tpr: float = 0.95,
                  coverages: tuple[float, ...] = (0.9, 0.8, 0.6, 0.4), batch_size: int = 4,
                  out: str | None = None) -> Path:
    from selseg.cli.evaluate import check_class_table

    model, meta = model_from_checkpoint(checkpoint)
    check_class_table(checkpoint, meta["class_table"], None, images)
    names = tuple(meta["class_table"]["class_names"])
    ev = evaluate(model, LabelledOoDFolder(images, labels, len(names), ood_id, ignore_id, ood_only, resize),
                  names, batch_size)
    scorers = {}
    miou = ev.confusion.miou()
    for name in ev.scorers:
        entry = {"coverage_thresholds": {str(c): threshold_for_coverage(ev.coverage[name], c) for c in coverages}}
        entry["validation"] = {"miou": miou, "aurc": coverage_aurc(ev.coverage[name])}
        if int(ev.ood_hist[name].counts[1].sum()):
            ood = ev.ood_hist[name].metrics(curve_points=0)
            entry["tpr_threshold"] = threshold_for_tpr(ev.ood_hist[name], tpr)
            entry["iou_threshold"] = ood["best_threshold"]  # best IoU on validation
            entry["validation"].update({k: ood[k] for k in ("best_iou", "auroc", "ap", "fpr95")})
        scorers[name] = entry
    path = Path(out) if out else calibration_path(checkpoint)
    path.write_text(json.dumps(finite({"checkpoint": str(checkpoint), "class_table": meta["class_table"]["name"],
                                       "validation_images": str(images), "validation_labels": str(labels),
                                       "image_count": ev.images, "tpr": tpr, "resize": list(resize) if resize else None,
                                       "scorers": scorers}), indent=2))
    return path


def calibrated_metrics(ev, calibration: dict) -> dict:
    """Test metrics of an Evaluator at the calibrated thresholds, per scorer."""
    out = {}
    for name, entry in calibration["scorers"].items():
        if name not in ev.scorers:
            continue
        res = {"coverage": {c: selective_at(ev.coverage[name], t) for c, t in entry["coverage_thresholds"].items()}}
        if "tpr_threshold" in entry:
            res["ood_at_tpr"] = rates_at(ev.ood_hist[name], entry["tpr_threshold"])
        if "iou_threshold" in entry:
            res["ood_at_val_best_iou"] = rates_at(ev.ood_hist[name], entry["iou_threshold"])
        out[name] = res
    return out
