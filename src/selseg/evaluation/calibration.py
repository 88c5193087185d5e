"""Operating points chosen on validation data: the calibration file (``CKPT.calibration.json``).

Per scorer it holds the threshold reaching the target TPR on the validation OoD pixels
(``tpr_threshold``), the threshold of the best OoD IoU on validation (``iou_threshold``), the
thresholds reaching target coverages on the validation labelled pixels
(``coverage_thresholds``), for the classwise scorers (``classwise.py``) the per-class counts
their score ranks come from (``class_counts``), and under ``validation`` the scorer's numbers on the validation set
itself (best IoU, AUROC, AP, FPR95; AURC; the segmentation's mIoU), the ones to choose
configurations by. The test metrics at those thresholds come from :func:`calibrated_metrics`.
"""

from __future__ import annotations

from selseg.errors import InputFileError
from selseg.files import read_json

import json
from dataclasses import asdict, dataclass, field
from pathlib import Path

import torch

from selseg.conventions import DEFAULT_TPR, REPORTED_COVERAGES
from selseg.evaluation.classwise import (CLASSWISE_BASES, cdf_from_counts, class_counts, classwise_histogram,
                                        classwise_name)
from selseg.evaluation.result import ResultFileError, finite
from selseg.files import atomic_write_text
from selseg.evaluation.streaming import (coverage_aurc, rates_at, selective_at, threshold_for_coverage,
                                        threshold_for_tpr)


def calibration_path(checkpoint: str | Path) -> Path:
    """Where a checkpoint's calibration file lives by default: ``CHECKPOINT.calibration.json``."""
    return Path(f"{checkpoint}.calibration.json")


def tta_record(tta: tuple[tuple[float, ...], bool] | None) -> dict | None:
    """Test-time augmentation's views (``(scales, flip)`` or None) as calibration and
    evaluation files record them."""
    return None if tta is None else {"scales": [float(s) for s in tta[0]], "flip": bool(tta[1])}


def tta_label(record: dict) -> str:
    """A :func:`tta_record`'s views in words: "flip", "3 scales", "flip x 3 scales"."""
    views = [*(["flip"] if record["flip"] else []),
             *([f"{len(record['scales'])} scales"] if len(record["scales"]) > 1 else [])]
    return " x ".join(views)


@dataclass
class Calibration:
    checkpoint: str
    class_table: str
    validation_images: str
    validation_labels: str
    image_count: int
    tpr: float
    resize: list[int] | None
    scorers: dict[str, dict] = field(default_factory=dict)
    # the test-time augmentation the network ran with ({"scales": [...], "flip": bool}), or None
    tta: dict | None = None
    # scorer -> certified error rates of accepted pixels (selseg.evaluation.risk_control): each a
    # RiskCertificate's dict, or {"alpha", "method", "per_class", "certified": false, "smallest_alpha"}
    certified: dict[str, list[dict]] = field(default_factory=dict)
    # scorer -> the calibration frames' mean scores (sorted), for the shift alarm (selseg.evaluation.shift_alarm)
    frame_statistics: dict[str, list[float]] = field(default_factory=dict)
    # the sha256 of the calibrated network's weights (selseg.model.digest): thresholds hold for it
    # alone; None in calibrations written before it was recorded
    network_sha256: str | None = None
    path: Path | None = field(default=None, compare=False)  # where it was read from or written to

    def to_dict(self) -> dict:
        d = asdict(self)
        d.pop("path")
        return finite(d)

    def write(self, path: str | Path) -> Path:
        self.path = atomic_write_text(path, json.dumps(self.to_dict(), indent=2))
        return self.path

    @classmethod
    def read(cls, path: str | Path) -> "Calibration":
        path = Path(path)
        if not path.is_file():
            raise FileNotFoundError(f"{path}: calibration file not found (run selseg calibrate first)")
        try:
            d = read_json(path, "calibration file")
        except InputFileError as err:
            raise ResultFileError(str(err)) from None
        try:
            return cls(**{k: d[k] for k in ("checkpoint", "class_table", "validation_images", "validation_labels",
                                             "image_count", "tpr", "resize", "scorers")},
                       tta=d.get("tta"), certified=d.get("certified") or {},
                       frame_statistics=d.get("frame_statistics") or {}, network_sha256=d.get("network_sha256"),
                       path=path)
        except (json.JSONDecodeError, KeyError, TypeError) as err:
            raise ResultFileError(f"{path}: not a selseg calibration file ({type(err).__name__}: {err})") from None

    def thresholds(self) -> dict[str, dict]:
        """The operating points per scorer (what test evaluations at them depend on)."""
        return {name: {k: v for k, v in entry.items() if k != "validation"} for name, entry in self.scorers.items()}

    def has_validation_numbers(self) -> bool:
        return all("validation" in e for e in self.scorers.values())

    def coverage_threshold(self, scorer: str, coverage: float) -> float:
        """The threshold of ``scorer`` (accept ``score < t``) that reached ``coverage`` on validation."""
        table = self.scorers.get(scorer, {}).get("coverage_thresholds", {})
        key = next((k for k in table if abs(float(k) - coverage) < 1e-9), None)
        if key is None:
            raise KeyError(f"{self.path or 'the calibration'} has no {scorer} threshold for coverage {coverage}; "
                           f"it has {sorted(table)}")
        return float(table[key])

    def risk_threshold(self, scorer: str, alpha: float, per_class: bool = False) -> dict:
        """The certificate of ``scorer`` for error rate ``alpha`` of accepted pixels (its
        ``threshold``, ``coverage``, ``method``, ``delta``); a KeyError saying what there is, or
        why that risk could not be certified (with the smallest certifiable one)."""
        entries = [e for e in self.certified.get(scorer, []) if abs(float(e["alpha"]) - alpha) < 1e-9
                   and bool(e.get("per_class")) == per_class]
        where = self.path or "the calibration"
        if not entries:
            have = sorted({(float(e["alpha"]), bool(e.get("per_class"))) for e in self.certified.get(scorer, [])})
            raise KeyError(f"{where} certifies no risk {alpha}{' per class' if per_class else ''} for {scorer} (it "
                           f"has {have or 'none'}: run selseg calibrate --risk {alpha})")
        entry = entries[0]
        if not entry.get("certified", True):
            smallest = entry.get("smallest_alpha")
            raise KeyError(f"{where}: no threshold of {scorer} certifies risk {alpha} on its {self.image_count} frames; "
                           f"the smallest certifiable risk is {'none below 1' if smallest is None else smallest}")
        return entry

    def class_cdfs(self) -> dict[str, torch.Tensor]:
        """The classwise scorers this calibration holds, with their per-class CDFs."""
        out = {}
        for name, entry in self.scorers.items():
            if "class_counts" in entry:
                try:
                    counts = torch.tensor([[int(v) for v in row.split()] for row in entry["class_counts"]])
                except (AttributeError, ValueError, TypeError) as err:
                    raise ResultFileError(f"{self.path or 'the calibration'}: {name}'s class_counts are not lines of "
                                          f"integers ({err})") from None
                out[name] = cdf_from_counts(counts)
        return out

    def has_classwise(self) -> bool:
        """Whether every scorer with a classwise form has its classwise entry with its counts
        (calibrations written before the classwise scorers existed have none, published ones
        no counts)."""
        return all("class_counts" in self.scorers.get(classwise_name(b), {}) for b in CLASSWISE_BASES
                   if b in self.scorers)

    def mismatch(self, class_table: str, resize, doing: str, tta: dict | None = None) -> str | None:
        """Why the thresholds and class CDFs do not hold for a network of ``class_table`` run
        at ``resize`` ((H, W) or None) with test-time augmentation ``tta`` (:func:`tta_record`)
        for ``doing`` (e.g. "predicting"), or None when they do: they were measured for one
        class table at one resolution with one set of views (averaged views score lower)."""
        size = list(resize) if resize else None
        if self.class_table != class_table:
            return f"calibrated for class table {self.class_table!r}, the checkpoint has {class_table!r}"
        if self.tta != tta:
            return (f"calibrated with test-time augmentation {self.tta}, {doing} with {tta}: the views change the "
                    "scores' scale; calibrate with the same views")
        if self.resize != size:
            fix = (f"give --resize {self.resize[0]} {self.resize[1]} (resize={self.resize})" if self.resize
                   else "leave --resize out (resize=None)")
            return (f"calibrated at resize {self.resize}, {doing} at {size}: thresholds do not transfer across "
                    f"resolutions; {fix}, or calibrate at {size}")
        return None

    def settings(self) -> dict:
        """What the thresholds depend on besides the checkpoint."""
        return {"resize": self.resize, "validation_images": self.validation_images, "tta": self.tta}


def calibrate_evaluator(ev, *, tpr: float = DEFAULT_TPR,
                        coverages: tuple[float, ...] = REPORTED_COVERAGES) -> dict[str, dict]:
    """Per scorer of a filled :class:`~selseg.evaluation.evaluate.Evaluator`: the operating
    points and the validation numbers (the ``scorers`` of a :class:`Calibration`)."""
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
    # the classwise scorers (classwise.py): their CDFs and thresholds from the base scorers' histograms
    for base in CLASSWISE_BASES:
        if base not in ev.scorers or not int(ev.coverage[base].counts.sum()):
            continue
        counts = class_counts(ev.coverage[base])
        hist = classwise_histogram(ev.coverage[base], cdf_from_counts(counts))
        scorers[classwise_name(base)] = {
            "coverage_thresholds": {str(c): threshold_for_coverage(hist, c) for c in coverages},
            "validation": {"miou": miou, "aurc": coverage_aurc(hist)},
            "class_counts": [" ".join(map(str, row)) for row in counts.tolist()]}  # a line per class
    return scorers


def calibrated_metrics(ev, calibration: Calibration) -> dict:
    """Test metrics of a filled Evaluator at the calibrated thresholds, per scorer."""
    out = {}
    for name, entry in calibration.scorers.items():
        if name not in ev.scorers:
            continue
        res = {"coverage": {c: selective_at(ev.coverage[name], t) for c, t in entry["coverage_thresholds"].items()}}
        if "tpr_threshold" in entry:
            res["ood_at_tpr"] = rates_at(ev.ood_hist[name], entry["tpr_threshold"])
        if "iou_threshold" in entry:
            res["ood_at_val_best_iou"] = rates_at(ev.ood_hist[name], entry["iou_threshold"])
        out[name] = res
    return out
