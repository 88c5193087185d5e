"""Scores ranked within each predicted class: the ``*_classwise`` scorers.

A selective segmenter that rejects the pixels with the highest score over the whole frame
rejects the rare and hard classes nearly whole (pedestrians, cyclists: their pixels are the
least confident), and mIoU, a mean over classes, counts a class the coverage empties as a
loss. The classwise score of a pixel is instead the *quantile* of its score among the
validation pixels predicted as the same class: ``F_c(s)``, with ``F_c`` the validation CDF of
the base score over the pixels the segmenter labels ``c``. One threshold on it rejects about
the same share of every predicted class, each class's least certain pixels first (the
per-class calibration of the conformal and selective-classification literature, here on
pixels). It needs the validation set: the CDFs are part of the calibration file, and a
classwise scorer without them is refused.

``F_c`` is a step function over the bins of the coverage histogram (:class:`CoverageHistogram`,
4096 equal bins of the base score: the mid-rank of the bin a score falls in), so a classwise
score is constant within each (bin, predicted class), and the classwise coverage histogram of
the validation set follows exactly from the base scorer's (:func:`classwise_histogram`):
calibrating it costs no second pass. The calibration keeps the per-class counts (``class_counts``, K x 4096 integers);
a class the validation set never predicts takes the CDF of all pixels.
"""

from __future__ import annotations

import torch

from selseg.evaluation.streaming import CoverageHistogram, _bin

SUFFIX = "_classwise"
CLASSWISE_BASES = ("max_softmax", "ood_decoder", "combined")  # the classwise scorers a calibration holds


def classwise_name(base: str) -> str:
    return base + SUFFIX


def base_of(name: str) -> str | None:
    """The base scorer of a classwise scorer's name, None for any other name."""
    return name[: -len(SUFFIX)] if name.endswith(SUFFIX) else None


def is_classwise(name: str) -> bool:
    """Whether ``name`` is the classwise form of a scorer that has one (``max_softmax_classwise``...)."""
    return base_of(name) in CLASSWISE_BASES


def class_counts(hist: CoverageHistogram) -> torch.Tensor:
    """[K, bins] int64: per predicted class, its labelled pixels in each score bin."""
    return hist.counts.view(hist.bins, hist.k, hist.k).sum(1).T.contiguous()


def cdf_from_counts(counts: torch.Tensor) -> torch.Tensor:
    """[K, bins] float32: per predicted class, the mid-rank of each bin among its pixels (the
    share in bins below b plus half the share in b, so a class's most certain bin is not
    tied with the threshold at its own share); a class without pixels takes the pooled CDF."""
    counts = torch.as_tensor(counts, dtype=torch.float64)
    pooled = counts.sum(0, keepdim=True)
    if not float(pooled.sum()) > 0:
        raise ValueError("no labelled pixels to rank the scores by")
    counts = torch.where(counts.sum(1, keepdim=True) > 0, counts, pooled)
    return ((torch.cumsum(counts, 1) - counts / 2) / counts.sum(1, keepdim=True)).clamp(0, 1).float()


def classwise_scores(scores: torch.Tensor, prediction: torch.Tensor, cdf: torch.Tensor) -> torch.Tensor:
    """``F_c(s)`` for every pixel: ``scores`` in [0, 1] and ``prediction`` (class ids) of one
    shape, ``cdf`` from :func:`cdf_from_counts`; float32 in [0, 1], the shape of ``scores``."""
    idx = _bin(scores, cdf.shape[1]).to(cdf.device)
    return cdf[prediction.reshape(-1).long().to(cdf.device), idx].reshape(scores.shape)


def classwise_histogram(hist: CoverageHistogram, cdf: torch.Tensor) -> CoverageHistogram:
    """The coverage histogram the classwise scores of the same pixels would have filled: each
    (base bin b, true, predicted c) cell moves to the bin of its value ``F_c(b)``."""
    if tuple(cdf.shape) != (hist.k, hist.bins):
        raise ValueError(f"a CDF of shape {tuple(cdf.shape)} for a histogram of {hist.k} classes x {hist.bins} bins")
    target_bin = _bin(cdf.reshape(-1), hist.bins).view(hist.k, hist.bins)  # [pred, bin]: where its pixels go
    cells = hist.counts.view(hist.bins, hist.k, hist.k)  # [bin, true, pred]
    dest = target_bin.T[:, None, :].expand(hist.bins, hist.k, hist.k)  # the new bin of every cell
    flat = (dest * hist.k * hist.k + torch.arange(hist.k * hist.k).view(1, hist.k, hist.k)).reshape(-1)
    out = CoverageHistogram(hist.k, hist.bins)
    out.counts = torch.bincount(flat, weights=cells.reshape(-1).double(),
                                minlength=hist.bins * hist.k * hist.k).round().long().view(hist.bins, -1)
    return out
