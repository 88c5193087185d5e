"""Metrics over thousands of full-resolution images in memory independent of their number.

Scores in [0, 1] (every scorer of ``scores.py``) are counted into fixed bins: OoD metrics use
``OoDHistogram`` (2^20 bins, width about 1e-6: scores closer than that are ties), the
coverage curve uses ``CoverageHistogram`` (a K x K confusion matrix per bin, 2^12 bins: the
accepted set grows one bin at a time, so a coverage level is met to within one bin's share of
the pixels, reported as ``achieved_coverage``). Both are exact on the counts they keep and can
be summed across processes.
"""

from __future__ import annotations

import math

import torch

from selseg.conventions import DEFAULT_TPR, IGNORE_INDEX, REPORTED_COVERAGES
from selseg.evaluation.confusion import ConfusionMatrix
from selseg.evaluation.ood_metrics import OoDCurve, auroc, average_precision, curve_metrics


def _bin(scores: torch.Tensor, bins: int) -> torch.Tensor:
    return (scores.reshape(-1).double().clamp(0, 1) * bins).long().clamp(max=bins - 1)


class OoDHistogram:
    """Counts of in-distribution and OoD pixels per score bin."""

    def __init__(self, bins: int = 2**20) -> None:
        self.bins = bins
        self.counts = torch.zeros(2, bins, dtype=torch.int64)  # row 0: in-dist, row 1: OoD

    def update(self, scores: torch.Tensor, is_ood: torch.Tensor) -> None:
        idx = _bin(scores, self.bins) + self.bins * is_ood.reshape(-1).long().cpu()
        self.counts += torch.bincount(idx.cpu(), minlength=2 * self.bins).view(2, self.bins)

    def curve(self) -> OoDCurve:
        """The ROC/PR counts at every non-empty bin's lower edge, thresholds descending."""
        present = (self.counts.sum(0) > 0).flip(0)
        neg, pos = self.counts[0].flip(0).double(), self.counts[1].flip(0).double()
        tp, fp = torch.cumsum(pos, 0)[present], torch.cumsum(neg, 0)[present]
        edges = (torch.arange(self.bins - 1, -1, -1, dtype=torch.float64) / self.bins)[present]
        return OoDCurve(edges, tp, fp, int(self.counts[1].sum()), int(self.counts[0].sum()))

    def metrics(self, curve_points: int = 200) -> dict:
        """The headline numbers, plus ROC and PR curves thinned to ``curve_points`` points."""
        curve = self.curve()
        out: dict = curve_metrics(curve)
        if curve.positives and curve.negatives and curve_points:
            keep = torch.unique(torch.linspace(0, curve.tp.numel() - 1, curve_points).round().long())
            tp, fp = curve.tp[keep], curve.fp[keep]
            out["roc"] = {"fpr": (fp / curve.negatives).tolist(), "tpr": (tp / curve.positives).tolist()}
            out["pr"] = {"recall": (tp / curve.positives).tolist(), "precision": (tp / (tp + fp)).tolist()}
        return out


class CoverageHistogram:
    """A confusion matrix of (true, predicted) class per score bin, for the coverage curve."""

    def __init__(self, num_classes: int, bins: int = 2**12) -> None:
        self.k, self.bins = num_classes, bins
        self.counts = torch.zeros(bins, num_classes * num_classes, dtype=torch.int64)

    def update(self, scores: torch.Tensor, prediction: torch.Tensor, target: torch.Tensor) -> None:
        """1-D over labelled pixels (ignore pixels already removed)."""
        cell = target.reshape(-1).long().cpu() * self.k + prediction.reshape(-1).long().cpu()
        idx = _bin(scores, self.bins).cpu() * self.k * self.k + cell
        self.counts += torch.bincount(idx, minlength=self.bins * self.k * self.k).view(self.bins, -1)

    def curve(self, coverages: tuple[float, ...]) -> list[dict]:
        """For each coverage c: accept the lowest-score bins until at least c of the pixels.

        Besides mIoU and risk each point gives ``classes_scored`` (the classes in that mIoU: a
        class whose every pixel is rejected, and which no accepted pixel is predicted as, drops
        out of the mean) and ``accepted_share`` (per true class, the fraction of its labelled
        pixels accepted; NaN for a class without pixels)."""
        cumulative = torch.cumsum(self.counts, 0)
        per_bin_total = cumulative.sum(1)
        total = int(per_bin_total[-1])
        class_pixels = cumulative[-1].view(self.k, self.k).sum(1).double()
        out = []
        for c in coverages:
            need = max(1, math.ceil(c * total - 1e-9))
            b = int(torch.searchsorted(per_bin_total, torch.tensor(need, dtype=per_bin_total.dtype)))
            b = min(b, self.bins - 1)
            cm = ConfusionMatrix.from_matrix(cumulative[b].view(self.k, self.k))
            accepted = cm.matrix.sum(1).double()
            share = torch.where(class_pixels > 0, accepted / class_pixels.clamp(min=1), torch.nan)
            out.append({"coverage": c, "achieved_coverage": int(per_bin_total[b]) / total if total else float("nan"),
                        "miou": cm.miou(), "risk": 1.0 - cm.pixel_accuracy(),
                        "classes_scored": int((~torch.isnan(cm.iou())).sum()), "accepted_share": share.tolist()})
        return out


def _harmonic_difference(lo: torch.Tensor, hi: torch.Tensor) -> torch.Tensor:
    """H(hi) - H(lo) for integer tensors, H(m) = sum_{j <= m} 1/j, via digamma."""
    return torch.special.digamma(hi.double() + 1) - torch.special.digamma(lo.double() + 1)


def aurc_from_bins(counts: torch.Tensor, errors: torch.Tensor) -> float:
    """Area under the risk-coverage curve, ``mean_{n=1..N} errors(first n) / n``, from per-bin
    pixel and error counts in acceptance order, with the errors of a bin spread evenly over
    its pixels (exact when each bin holds one score, as for the exact curve with ties broken
    evenly)."""
    n_b, e_b = counts.double(), errors.double()
    before = torch.cumsum(n_b, 0) - n_b  # N: pixels accepted before the bin
    err_before = torch.cumsum(e_b, 0) - e_b  # E
    h = _harmonic_difference(before, before + n_b)
    # sum_{j=1..n} (E + e j / n) / (N + j) = E h + (e / n) (n - N h)
    per_bin = err_before * h + torch.where(n_b > 0, e_b / n_b.clamp(min=1) * (n_b - before * h), 0.0)
    total = float(n_b.sum())
    return float(per_bin.sum()) / total if total else float("nan")


def pixels_and_errors(hist: CoverageHistogram) -> tuple[torch.Tensor, torch.Tensor]:
    """Per bin: labelled pixels and misclassified pixels."""
    cells = hist.counts.view(hist.bins, hist.k, hist.k)
    counts = cells.sum(dim=(1, 2))
    return counts, counts - cells.diagonal(dim1=1, dim2=2).sum(1)


def coverage_aurc(hist: CoverageHistogram) -> float:
    """AURC of a CoverageHistogram (risk = 1 - pixel accuracy of the accepted pixels)."""
    return aurc_from_bins(*pixels_and_errors(hist))


def threshold_for_tpr(hist: OoDHistogram, tpr: float = DEFAULT_TPR) -> float:
    """The highest bin edge t with TPR(score >= t) >= ``tpr``: calibrate on validation data."""
    curve = hist.curve()
    if curve.positives == 0:
        raise ValueError("no OoD pixels to calibrate a TPR threshold on")
    first = int(torch.nonzero(curve.tp / curve.positives >= tpr - 1e-12)[0])
    return float(curve.thresholds[first])


def rates_at(hist: OoDHistogram, threshold: float) -> dict[str, float]:
    """IoU, TPR and FPR of the region ``score >= threshold``."""
    edges = torch.arange(hist.bins, dtype=torch.float64) / hist.bins
    flagged = edges >= threshold - 1e-12
    tp, fp = float(hist.counts[1][flagged].sum()), float(hist.counts[0][flagged].sum())
    pos, neg = float(hist.counts[1].sum()), float(hist.counts[0].sum())
    return {"threshold": threshold, "iou": tp / (pos + fp) if pos + fp else float("nan"),
            "tpr": tp / pos if pos else float("nan"), "fpr": fp / neg if neg else float("nan")}


def threshold_for_coverage(hist: CoverageHistogram, coverage: float) -> float:
    """The score threshold (accept ``score < t``) that reaches ``coverage`` on this data."""
    totals = torch.cumsum(hist.counts.sum(1), 0)
    need = max(1, math.ceil(coverage * int(totals[-1]) - 1e-9))
    b = min(int(torch.searchsorted(totals, torch.tensor(need, dtype=totals.dtype))), hist.bins - 1)
    return (b + 1) / hist.bins


def selective_at(hist: CoverageHistogram, threshold: float) -> dict[str, float]:
    """Coverage and mIoU of the pixels with ``score < threshold``."""
    upto = max(0, min(hist.bins, round(threshold * hist.bins)))
    cells = hist.counts[:upto].sum(0).view(hist.k, hist.k)
    total = int(hist.counts.sum())
    cm = ConfusionMatrix.from_matrix(cells)
    return {"threshold": threshold, "coverage": int(cells.sum()) / total if total else float("nan"),
            "miou": cm.miou(), "risk": 1.0 - cm.pixel_accuracy()}


class PerImageSummaries:
    """Per-image coarse OoD histograms and confusion matrices, for a bootstrap over images.

    Unlike the other accumulators its memory grows with the number of images (per image and
    scorer 2 x ``bins`` + 3 K x ``coverage_bins`` int32, plus K x K int64: about 65 KiB per
    scorer and image at the defaults, K = 19), so it is only kept when a bootstrap is asked for.
    """

    def __init__(self, num_classes: int, scorers: tuple[str, ...], bins: int = 1024, coverage_bins: int = 256) -> None:
        self.k, self.scorers, self.bins, self.coverage_bins = num_classes, scorers, bins, coverage_bins
        self.ood: dict[str, list[torch.Tensor]] = {s: [] for s in scorers}
        self.confusion: list[torch.Tensor] = []
        # per scorer and image: [coverage_bins, 3, K] int32 counts of (correct, predicted,
        # labelled) pixels of each class per bin of sqrt(score), for the coverage intervals
        self.coverage: dict[str, list[torch.Tensor]] = {s: [] for s in scorers}
        # per scorer and image: the mean score over all its pixels (the shift alarm's statistic)
        self.frame_means: dict[str, list[float]] = {s: [] for s in scorers}

    def update_image(self, scores: dict[str, torch.Tensor], is_ood: torch.Tensor | None, valid_ood: torch.Tensor | None,
                     prediction: torch.Tensor, target: torch.Tensor) -> None:
        cm = ConfusionMatrix(self.k)
        cm.update(prediction, target)
        self.confusion.append(cm.matrix)
        labelled = target != IGNORE_INDEX
        t, p = target[labelled].reshape(-1).long(), prediction[labelled].reshape(-1).long()
        size = self.coverage_bins * self.k
        for name in self.scorers:
            self.frame_means[name].append(float(scores[name].double().mean()))
            # sqrt-spaced bins: fine near 0, where confident pixels pile up (1 - max softmax)
            b = _bin(scores[name][labelled].double().clamp(0, 1).sqrt(), self.coverage_bins) * self.k
            correct = torch.bincount((b + t)[p == t], minlength=size)
            counts = torch.stack([correct, torch.bincount(b + p, minlength=size), torch.bincount(b + t, minlength=size)])
            self.coverage[name].append(counts.view(3, self.coverage_bins, self.k).transpose(0, 1).int())
        for name in self.scorers:
            h = torch.zeros(2, self.bins, dtype=torch.int32)
            if is_ood is not None and valid_ood.any():
                idx = _bin(scores[name][valid_ood], self.bins) + self.bins * is_ood[valid_ood].long()
                h = torch.bincount(idx, minlength=2 * self.bins).view(2, self.bins).int()
            self.ood[name].append(h)

    def bootstrap(self, resamples: int = 1000, seed: int = 0, level: float = 0.95) -> dict:
        """Percentile intervals of AUROC, AP, FPR95, best IoU (per scorer, ``ood``), mIoU, and
        per scorer mIoU at 90/80/60/40% coverage and AURC (``coverage``, from
        ``coverage_bins`` score bins per image, so coarser than the point estimates)."""
        n = len(self.confusion)
        if n == 0:
            return {}
        g = torch.Generator().manual_seed(seed)
        weights = torch.stack([torch.bincount(torch.randint(n, (n,), generator=g), minlength=n)
                               for _ in range(resamples)]).double()  # [R, n] image multiplicities
        lo_q, hi_q = (1 - level) / 2, 1 - (1 - level) / 2

        def interval(values: list[float]) -> list[float]:
            v = torch.tensor([x for x in values if x == x], dtype=torch.float64)
            return [float(torch.quantile(v, lo_q)), float(torch.quantile(v, hi_q))] if v.numel() else [float("nan")] * 2

        conf = torch.stack(self.confusion).double()  # [n, K, K]
        # one matrix product per accumulator: resampled[r] = sum_i weights[r, i] x summary_i
        conf_r = (weights @ conf.view(n, -1)).view(resamples, self.k, self.k).round().long()
        mious = [ConfusionMatrix.from_matrix(c).miou() for c in conf_r]
        out: dict = {"level": level, "resamples": resamples, "images": n, "seg.miou": interval(mious), "ood": {}}
        for name in self.scorers:
            hists = torch.stack(self.ood[name]).double()  # [n, 2, bins]
            if not hists[:, 1].sum():
                continue
            rows = {"auroc": [], "ap": [], "fpr95": [], "best_iou": []}
            resampled = (weights @ hists.view(n, -1)).view(resamples, 2, self.bins).round().long()
            for counts in resampled:
                h = OoDHistogram(self.bins)
                h.counts = counts
                m = h.metrics()
                for key in rows:
                    rows[key].append(m[key])
            out["ood"][name] = {key: interval(v) for key, v in rows.items()}
        out["coverage"] = {}
        for name in self.scorers:
            cells = torch.stack(self.coverage[name]).double()  # [n, B, 3, K]
            resampled = (weights @ cells.view(n, -1)).view(resamples, *cells.shape[1:])
            values = {f"miou@{c}": coarse_miou_at(resampled, c) for c in REPORTED_COVERAGES}
            counts = resampled[:, :, 2].sum(-1)
            errors = counts - resampled[:, :, 0].sum(-1)
            values["aurc"] = [aurc_from_bins(counts[r], errors[r]) for r in range(resamples)]
            out["coverage"][name] = {key: interval(v) for key, v in values.items()}
            # the same coarse estimator on all the images: the intervals' own centre
            whole = cells.sum(0, keepdim=True)
            total, err = whole[0, :, 2].sum(-1), whole[0, :, 2].sum(-1) - whole[0, :, 0].sum(-1)
            out.setdefault("coverage_coarse_point", {})[name] = {
                **{f"miou@{c}": coarse_miou_at(whole, c)[0] for c in REPORTED_COVERAGES},
                "aurc": aurc_from_bins(total, err)}
        return out


def coarse_miou_at(cells: torch.Tensor, coverage: float) -> list[float]:
    """mIoU of the accepted pixels at ``coverage`` from [R, B, 3, K] per-bin (correct,
    predicted, labelled) counts in acceptance order, one value per leading index; the bin
    where the coverage is reached is taken in part, pro rata (scores spread evenly within a
    bin)."""
    cumulative = torch.cumsum(cells, dim=1)
    totals = cumulative[:, :, 2].sum(-1)  # [R, B] labelled pixels accepted after each bin
    need = coverage * totals[:, -1:]
    b = torch.searchsorted(totals.contiguous(), need).clamp(max=cells.shape[1] - 1)[:, 0]  # [R]
    rows = torch.arange(cells.shape[0])
    before = torch.where((b > 0)[:, None, None], cumulative[rows, (b - 1).clamp(min=0)], 0.0)
    in_bin = cells[rows, b]
    got = before[:, 2].sum(-1)
    frac = ((need[:, 0] - got) / in_bin[:, 2].sum(-1).clamp(min=1e-12)).clamp(0, 1)
    accepted = before + frac[:, None, None] * in_bin  # [R, 3, K]
    tp, pred, gt = accepted[:, 0], accepted[:, 1], accepted[:, 2]
    union = gt + pred - tp
    iou = torch.where(union > 0, tp / union.clamp(min=1e-12), float("nan"))
    return torch.nanmean(iou, dim=1).tolist()


def augrc_from_bins(counts: torch.Tensor, errors: torch.Tensor) -> float:
    """Area under the generalized risk-coverage curve (Traub et al., 2024):
    ``mean_{n=1..N} errors(first n) / N``, errors of a bin spread evenly over its pixels."""
    n_b, e_b = counts.double(), errors.double()
    total = float(n_b.sum())
    if not total:
        return float("nan")
    err_before = torch.cumsum(e_b, 0) - e_b
    # sum_{j=1..n} (E + e j / n) = E n + e (n + 1) / 2
    per_bin = err_before * n_b + torch.where(n_b > 0, e_b * (n_b + 1) / 2, 0.0)
    return float(per_bin.sum()) / total / total


ECE_BINS = 15  # equal-width confidence bins of the expected calibration error (Guo et al., 2017)


def failure_metrics(hist: CoverageHistogram) -> dict[str, float]:
    """Failure detection from a CoverageHistogram: the score should rank misclassified pixels
    (positive) above correct ones. AUROC, AUPR-error (AP with errors positive), AUPR-success
    (AP with correct pixels positive, ranked by a low score), AURC, E-AURC (AURC minus that of
    the ranking that accepts every correct pixel first), AUGRC, and ECE (1 - score read as the
    probability of being correct, in 15 equal-width bins: a calibration error for max_softmax,
    whose 1 - score is the predicted class's probability; for the other scores it says how far
    their ranks are from probabilities). Ties within a bin."""
    counts, errors = pixels_and_errors(hist)
    as_ood = OoDHistogram(hist.bins)
    as_ood.counts = torch.stack([counts - errors, errors])
    curve = as_ood.curve()
    as_success = OoDHistogram(hist.bins)
    as_success.counts = torch.stack([errors.flip(0), (counts - errors).flip(0)])
    aurc = aurc_from_bins(counts, errors)
    total, wrong = int(counts.sum()), int(errors.sum())
    optimal = aurc_from_bins(torch.tensor([total - wrong, wrong]), torch.tensor([0, wrong]))
    return {"auroc": auroc(curve), "aupr_error": average_precision(curve),
            "aupr_success": average_precision(as_success.curve()), "aurc": aurc, "eaurc": aurc - optimal,
            "augrc": augrc_from_bins(counts, errors), "ece": expected_calibration_error(counts, errors)}


def expected_calibration_error(counts: torch.Tensor, errors: torch.Tensor, bins: int = ECE_BINS) -> float:
    """ECE of the confidence ``1 - score`` from per-score-bin pixel and error counts (score bin
    b of B holds scores in [b / B, (b + 1) / B), taken at its centre): sum over equal-width
    confidence bins of |accuracy - mean confidence| x their share of the pixels."""
    n = counts.double()
    total = float(n.sum())
    if not total:
        return float("nan")
    b = torch.arange(len(n), dtype=torch.float64)
    confidence = 1.0 - (b + 0.5) / len(n)
    group = (confidence * bins).long().clamp(max=bins - 1)
    pixels = torch.zeros(bins, dtype=torch.float64).index_add_(0, group, n)
    correct = torch.zeros(bins, dtype=torch.float64).index_add_(0, group, n - errors.double())
    conf_sum = torch.zeros(bins, dtype=torch.float64).index_add_(0, group, n * confidence)
    used = pixels > 0
    return float(((correct[used] - conf_sum[used]).abs()).sum() / total)


def _average_ranks(values: torch.Tensor) -> torch.Tensor:
    """Ranks 1..n of ``values``, ties given the mean of their ranks."""
    order = torch.argsort(values, stable=True)
    ranks = torch.empty(len(values), dtype=torch.float64)
    ranks[order] = torch.arange(1, len(values) + 1, dtype=torch.float64)
    unique, inverse = torch.unique(values, return_inverse=True)
    sums = torch.zeros(len(unique), dtype=torch.float64).index_add_(0, inverse, ranks)
    counts = torch.zeros(len(unique), dtype=torch.float64).index_add_(0, inverse, torch.ones_like(ranks))
    return (sums / counts)[inverse]


def frame_failure_metrics(frame_scores: torch.Tensor, frame_risks: torch.Tensor) -> dict[str, float]:
    """Failure detection at the frame level (as ValUES aggregates): each frame's score (the
    mean of its labelled pixels' scores) against its own risk (1 - its pixel accuracy). AURC
    over frames (frames accepted lowest score first, the risk the mean of the accepted frames';
    ties in frame order, which is arbitrary), E-AURC (minus the AURC of accepting the frames by
    their true risk) and the Spearman correlation of score and risk."""
    n = len(frame_scores)
    if n == 0:
        return {"frames": 0, "aurc": float("nan"), "eaurc": float("nan"), "spearman": float("nan")}
    risks = frame_risks.double()

    def aurc(order: torch.Tensor) -> float:
        accepted = torch.cumsum(risks[order], 0) / torch.arange(1, n + 1, dtype=torch.float64)
        return float(accepted.mean())

    by_score = aurc(torch.argsort(frame_scores.double(), stable=True))
    rs, rr = _average_ranks(frame_scores.double()), _average_ranks(risks)
    rs, rr = rs - rs.mean(), rr - rr.mean()
    denominator = float(torch.sqrt((rs * rs).sum() * (rr * rr).sum()))
    return {"frames": n, "aurc": by_score, "eaurc": by_score - aurc(torch.argsort(risks, stable=True)),
            "spearman": float((rs * rr).sum()) / denominator if denominator else float("nan")}
