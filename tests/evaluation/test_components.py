"""SegmentMeIfYouCan component metrics against a loop written from the benchmark's
evaluator description (np.isin over component ids), and on constructed frames."""

import numpy as np
import pytest
from scipy import ndimage

from selseg.evaluation.components import TAUS, ComponentMetrics, frame_components


def reference(score, is_ood, void, threshold, min_pred, min_gt):
    """Per-frame sIoU / PPV the benchmark's way: label, filter, restrict to the ROI, then
    loop over components with set membership."""
    s = np.ones((3, 3), int)
    gt, n_gt = ndimage.label(is_ood, s)
    pred_mask = (score >= threshold) & ~void
    pred, n_pred = ndimage.label(pred_mask, s)
    for c in range(1, n_pred + 1):
        if (pred == c).sum() < min_pred:
            pred[pred == c] = 0
    void = void.copy()
    for c in range(1, n_gt + 1):
        if (gt == c).sum() < min_gt:
            void[gt == c] = True
    g, p = gt[~void], pred[~void]
    siou, ppv = [], []
    for i in np.unique(g[g > 0]):
        touching = np.unique(p[(g == i) & (p > 0)])
        in_k = np.isin(p, touching)
        inter = np.sum((g == i) & in_k)
        adjust = np.sum(in_k & (g > 0) & (g != i))
        siou.append(inter / (in_k.sum() + (g == i).sum() - inter - adjust))
    for j in np.unique(p[p > 0]):
        ppv.append(np.sum((p == j) & (g > 0)) / np.sum(p == j))
    return np.array(siou), np.array(ppv)


@pytest.mark.parametrize("seed", range(12))
def test_frame_components_match_the_reference_loop(seed):
    rng = np.random.default_rng(seed)
    h, w = 40, 50
    # blobby OoD ground truth and a noisy score correlated with it
    is_ood = ndimage.gaussian_filter(rng.random((h, w)), 2.5) > 0.53
    score = np.clip(0.6 * is_ood + ndimage.gaussian_filter(rng.random((h, w)), 1.5) * 0.8 - 0.1, 0, 1)
    void = ndimage.gaussian_filter(rng.random((h, w)), 3) > 0.56
    is_ood &= ~void
    for min_pred, min_gt in ((0, 0), (5, 3), (30, 20)):
        siou, ppv = frame_components(score, is_ood, void, 0.5, min_pred, min_gt)
        ref_siou, ref_ppv = reference(score, is_ood, void, 0.5, min_pred, min_gt)
        np.testing.assert_allclose(np.sort(siou), np.sort(ref_siou), rtol=1e-12)
        np.testing.assert_allclose(np.sort(ppv), np.sort(ref_ppv), rtol=1e-12)


def test_constructed_frame():
    is_ood = np.zeros((20, 30), bool)
    is_ood[2:6, 2:6] = True  # A: 16 px, found exactly
    is_ood[10:14, 2:6] = True  # B: 16 px, one prediction covers B and C
    is_ood[10:14, 10:14] = True  # C: 16 px
    score = np.zeros((20, 30))
    score[2:6, 2:6] = 1
    score[10:14, 2:14] = 1  # 48 px: B (16) + gap (16) + C (16)
    score[17:19, 25:29] = 1  # 8 px false positive
    void = np.zeros_like(is_ood)
    siou, ppv = frame_components(score, is_ood, void, 0.5, 0, 0)
    # A: 16/16. B: intersection 16, union 48 + 16 - 16, minus C's 16 inside the prediction -> 16/32
    assert sorted(siou.tolist()) == pytest.approx([0.5, 0.5, 1.0])
    assert sorted(ppv.tolist()) == pytest.approx([0.0, 32 / 48, 1.0])
    acc = ComponentMetrics(0.5, 0, 0)
    acc.update(score, is_ood, void)
    r = acc.result()
    assert r["siou_gt"] == pytest.approx(2 / 3) and r["ppv"] == pytest.approx((1 + 2 / 3) / 3)
    # tau = 0.25: TP 3, FN 0, FP 1 (ppv 0) -> F1 6/7; tau = 0.75: TP 1, FN 2, FP 2 (ppv 0 and 2/3) -> 2/6
    assert r["f1"]["0.25"] == pytest.approx(6 / 7) and r["f1"]["0.75"] == pytest.approx(1 / 3)
    # the 8 px false positive is dropped by a size filter of 10
    siou, ppv = frame_components(score, is_ood, void, 0.5, 10, 0)
    assert len(ppv) == 2 and 0.0 not in ppv.tolist()


def test_eight_connectivity_and_void():
    is_ood = np.zeros((10, 10), bool)
    is_ood[2, 2] = is_ood[3, 3] = True  # diagonal neighbours: one component
    score = is_ood.astype(float)
    siou, ppv = frame_components(score, is_ood, np.zeros_like(is_ood), 0.5, 0, 0)
    assert len(siou) == 1 and len(ppv) == 1 and siou[0] == 1.0
    void = np.zeros_like(is_ood)
    void[5:, :] = True
    score[7, 7] = 1.0  # a detection on void is no component
    _, ppv = frame_components(score, is_ood, void, 0.5, 0, 0)
    assert len(ppv) == 1
    # a ground-truth component under the size filter becomes void: neither TP, FN nor FP
    # (the detection at (7, 7) is now outside void: a false positive)
    siou, ppv = frame_components(score, is_ood, np.zeros_like(is_ood), 0.5, 0, 3)
    assert len(siou) == 0 and ppv.tolist() == [0.0]


def test_pooling_over_frames_and_taus():
    rng = np.random.default_rng(0)
    acc = ComponentMetrics(0.4, 2, 2)
    all_siou, all_ppv = [], []
    for _ in range(5):
        is_ood = ndimage.gaussian_filter(rng.random((30, 30)), 2) > 0.53
        score = ndimage.gaussian_filter(rng.random((30, 30)), 2) + 0.2 * is_ood
        void = np.zeros_like(is_ood)
        acc.update(score, is_ood, void)
        s, p = frame_components(score, is_ood, void, 0.4, 2, 2)
        all_siou += s.tolist()
        all_ppv += p.tolist()
    r = acc.result()
    s, p = np.array(all_siou), np.array(all_ppv)
    f1 = [2 * (s >= t).sum() / (2 * (s >= t).sum() + (s < t).sum() + (p < t).sum()) for t in TAUS]
    assert r["mean_f1"] == pytest.approx(np.mean(f1)) and r["siou_gt"] == pytest.approx(s.mean())
    assert r["ppv"] == pytest.approx(p.mean()) and len(TAUS) == 11 and TAUS[0] == 0.25 and TAUS[-1] == 0.75 and TAUS[7] == 0.25 + 7 * 0.05
