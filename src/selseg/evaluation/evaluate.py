"""Runs a trained model over a dataset and accumulates the selective-segmentation metrics in
memory independent of the number of images (``streaming.py``)."""

from __future__ import annotations

import torch
from torch.utils.data import DataLoader, Dataset

from selseg.conventions import COMPONENT_SIZES, IGNORE_INDEX, OOD, REPORTED_COVERAGES
from selseg.evaluation.components import ComponentMetrics
from selseg.evaluation.classwise import SUFFIX, base_of, classwise_scores
from selseg.evaluation.confusion import ConfusionMatrix
from selseg.evaluation.scores import ALL_SCORERS, SCORERS
from selseg.evaluation.selective import COVERAGES, miou_at
from selseg.evaluation.streaming import (CoverageHistogram, OoDHistogram, PerImageSummaries, coverage_aurc,
                                        failure_metrics, frame_failure_metrics)
from selseg.progress import ProgressCallback, tracked



class Evaluator:
    """Accumulates, per scorer, the OoD histograms (where items carry ``ood_target``) and the
    coverage histograms, and the segmentation confusion matrix.

    ``update(outputs, batch)`` with the model's outputs and the batch's ``seg`` (and
    ``ood_target``); ``segmentation()`` and ``ood()`` give the metric dicts.
    """

    def __init__(self, class_names: tuple[str, ...], scorers: tuple[str, ...] = tuple(SCORERS),
                 per_image: bool = False, component_thresholds: dict[str, float] | None = None,
                 component_sizes: tuple[int, int] = COMPONENT_SIZES, ood: bool = True,
                 class_cdfs: dict[str, torch.Tensor] | None = None) -> None:
        self.class_cdfs = dict(class_cdfs or {})  # classwise scorer -> [K, bins] CDF (classwise.py)
        unknown = sorted(set(scorers) - set(ALL_SCORERS) - set(self.class_cdfs))
        if unknown:
            raise KeyError(f"unknown scorers {unknown}; known: {sorted(ALL_SCORERS)}, and a classwise scorer "
                           f"(NAME{SUFFIX}) with its class CDFs from a calibration")
        bad = sorted(n for n in self.class_cdfs if base_of(n) not in SCORERS)
        if bad:
            raise KeyError(f"class CDFs for {bad}, which are not classwise scorers of {sorted(SCORERS)}")
        self.class_names, self.scorers = tuple(class_names), tuple(scorers)
        self.confusion = ConfusionMatrix(len(class_names))
        self.coverage = {s: CoverageHistogram(len(class_names)) for s in scorers}
        # per scorer, per frame with labelled pixels: (mean score, labelled pixels, errors)
        self.frames: dict[str, list[torch.Tensor]] = {s: [] for s in scorers}
        self.ood_hist = {s: OoDHistogram() for s in scorers} if ood else {}  # 16 MiB a scorer
        self.images = 0
        self.groups: dict[str, Evaluator] = {}  # filled by evaluate(groups=...)
        # per-image summaries for the bootstrap: memory grows with the images, so opt-in
        self.per_image = PerImageSummaries(len(class_names), tuple(scorers)) if per_image else None
        # SegmentMeIfYouCan component metrics need their threshold before the pass
        self.components = {name: ComponentMetrics(t, *component_sizes)
                           for name, t in (component_thresholds or {}).items() if name in scorers}

    def update(self, outputs: dict[str, torch.Tensor], batch: dict) -> dict[str, torch.Tensor]:
        """Counts one batch; returns the per-pixel score of every scorer ([B, H, W], on the CPU)
        for callers that also need the maps (a benchmark's per-frame metrics and export)."""
        prediction = outputs["seg_logits"].argmax(1).cpu()
        seg = batch["seg"].cpu()
        k = len(self.class_names)
        labelled = seg != IGNORE_INDEX
        if labelled.any() and int(seg[labelled].max()) >= k:
            raise ValueError(f"labels hold class {int(seg[labelled].max())} but the model has {k} classes")
        self.confusion.update(prediction, seg)
        self.images += seg.shape[0]
        ood = batch.get("ood_target")
        ood = None if ood is None else ood.cpu()
        scores = {}
        for name in self.scorers:
            base = base_of(name) if name in self.class_cdfs else None
            if base is None:
                scores[name] = ALL_SCORERS[name](outputs).cpu()
            else:
                raw = scores[base] if base in scores else SCORERS[base](outputs).cpu()
                scores[name] = classwise_scores(raw, prediction, self.class_cdfs[name])
        pixels = labelled.sum(dim=(1, 2))
        errors = ((prediction != seg) & labelled).sum(dim=(1, 2))
        framed = pixels > 0
        for name, score in scores.items():
            self.coverage[name].update(score[labelled], prediction[labelled], seg[labelled])
            mean = (score.double() * labelled).sum(dim=(1, 2)) / pixels.clamp(min=1)
            self.frames[name].append(torch.stack([mean, pixels.double(), errors.double()], 1)[framed])
            if ood is not None and name in self.ood_hist:
                valid = ood != IGNORE_INDEX
                self.ood_hist[name].update(score[valid], ood[valid] == OOD)
        if ood is not None:
            for name, acc in self.components.items():
                for i in range(seg.shape[0]):
                    acc.update(scores[name][i].numpy(), (ood[i] == OOD).numpy(), (ood[i] == IGNORE_INDEX).numpy())
        if self.per_image is not None:
            for i in range(seg.shape[0]):
                self.per_image.update_image({n: s[i] for n, s in scores.items()},
                                            None if ood is None else ood[i] == OOD,
                                            None if ood is None else ood[i] != IGNORE_INDEX, prediction[i], seg[i])
        return scores

    def segmentation(self) -> dict:
        """mIoU, per-class IoU, and per scorer the coverage curve, mIoU at 90/80/60/40% and AURC,
        and failure detection (misclassified pixels as positives: AUROC, AUPR-error and -success,
        AURC, E-AURC, AUGRC, ECE; and per frame, ``frames``: its mean score against its risk)."""
        result = {"seg": {"miou": self.confusion.miou(), "pixel_accuracy": self.confusion.pixel_accuracy(),
                          "per_class_iou": dict(zip(self.class_names, self.confusion.iou().tolist()))},
                  "coverage": {}}
        for name, hist in self.coverage.items():
            curve = hist.curve(COVERAGES)
            result["coverage"][name] = {"curve": curve, "aurc": coverage_aurc(hist),
                                        "miou_at": {str(c): miou_at(curve, c) for c in REPORTED_COVERAGES}}
            frames = torch.cat(self.frames[name]) if self.frames[name] else torch.zeros(0, 3, dtype=torch.float64)
            result.setdefault("failure", {})[name] = {
                **failure_metrics(hist), "frames": frame_failure_metrics(frames[:, 0], frames[:, 2] / frames[:, 1])}
        return result

    def ood(self) -> dict:
        """Per scorer: best IoU and its threshold, AUROC, AP, FPR95 (void pixels excluded), and
        the component metrics where a threshold was given."""
        out = {name: hist.metrics() for name, hist in self.ood_hist.items()}
        for name, acc in self.components.items():
            out[name]["components"] = acc.result()
        return out


    def group_results(self) -> dict:
        """Per group of images (``evaluate(groups=...)``): its image count, segmentation and
        coverage metrics (no OoD metrics: groups are for the coverage task's breakdown)."""
        out = {}
        for name, ev in sorted(self.groups.items()):
            seg = ev.segmentation()
            out[name] = {"images": ev.images, "seg": seg["seg"], "coverage": seg["coverage"], "failure": seg["failure"]}
        return out


def _rows(tree, index: torch.Tensor):
    """The items ``index`` of a batch (tensors indexed, lists picked), recursively."""
    if isinstance(tree, torch.Tensor):
        return tree[index]
    if isinstance(tree, dict):
        return {k: _rows(v, index) for k, v in tree.items()}
    if isinstance(tree, (list, tuple)):
        return [tree[i] for i in index.tolist()]
    return tree


@torch.no_grad()
def evaluate(model: torch.nn.Module, dataset: Dataset, class_names: tuple[str, ...], batch_size: int = 4,
             device: str = "cpu", scorers: tuple[str, ...] = tuple(SCORERS), per_image: bool = False,
             component_thresholds: dict[str, float] | None = None,
             component_sizes: tuple[int, int] = COMPONENT_SIZES, progress: ProgressCallback | None = None,
             what: str = "evaluating", groups: dict[str, str] | None = None,
             class_cdfs: dict[str, torch.Tensor] | None = None) -> Evaluator:
    """Runs ``model`` (eval mode; it takes uint8 RGB) over ``dataset`` (items with uint8
    ``image``, ``seg``, ``name`` and optionally ``ood_target``) and returns the filled
    :class:`Evaluator`; ``progress(what, images_done, images)`` after each batch. ``groups``
    (image name -> group): also one coverage-only evaluator per group, in ``evaluator.groups``
    (the same pass: a pooled set and its breakdown cost one evaluation). ``class_cdfs``: the
    CDFs of the classwise scorers among ``scorers`` (name -> [K, bins], ``classwise.py``)."""
    model = model.to(device).eval()
    evaluator = Evaluator(class_names, scorers, per_image, component_thresholds, component_sizes,
                          class_cdfs=class_cdfs)
    evaluator.groups = {g: Evaluator(class_names, scorers, ood=False, class_cdfs=class_cdfs)
                        for g in sorted(set((groups or {}).values()))}
    batches = DataLoader(dataset, batch_size=batch_size, shuffle=False)
    for batch in tracked(batches, what, len(dataset), progress, size=lambda b: b["image"].shape[0]):
        outputs = model(batch["image"].to(device))
        evaluator.update(outputs, batch)
        if groups:
            names = list(batch["name"])
            missing = [n for n in names if n not in groups]
            if missing:
                raise KeyError(f"images {missing[:3]} have no group (the manifest does not list them)")
            for group, ev in evaluator.groups.items():
                index = torch.tensor([i for i, n in enumerate(names) if groups[n] == group], dtype=torch.long)
                if len(index):
                    ev.update(_rows(outputs, index), _rows({k: v for k, v in batch.items() if k != "image"}, index))
    return evaluator
