import math

import numpy as np
import pytest
import torch
from sklearn.metrics import average_precision_score, confusion_matrix, roc_auc_score, roc_curve

from selseg.evaluation.evaluate import Evaluator
from selseg.evaluation.ood_metrics import ood_metrics
from selseg.evaluation.scores import SCORERS
from selseg.evaluation.selective import coverage_curve
from selseg.conventions import IGNORE_INDEX
from selseg.evaluation.streaming import CoverageHistogram, OoDHistogram, coverage_aurc


def random_scores(n, seed):
    rng = np.random.default_rng(seed)
    y = rng.random(n) < 0.15
    s = 1 / (1 + np.exp(-(rng.normal(size=n) + 1.5 * y)))
    return s, y


@pytest.mark.parametrize("seed", range(3))
def test_ood_histogram_matches_sklearn_within_tolerance(seed):
    s, y = random_scores(20000, seed)
    hist = OoDHistogram()
    for chunk in np.array_split(np.arange(s.size), 7):  # streamed in pieces
        hist.update(torch.from_numpy(s[chunk]), torch.from_numpy(y[chunk]))
    m = hist.metrics()
    assert m["auroc"] == pytest.approx(roc_auc_score(y, s), abs=1e-4)
    assert m["ap"] == pytest.approx(average_precision_score(y, s), abs=1e-4)
    fpr, tpr, _ = roc_curve(y, s, drop_intermediate=False)
    assert m["fpr95"] == pytest.approx(fpr[np.argmax(tpr >= 0.95)], abs=1e-3)
    best = max(((s >= t) & y).sum() / ((s >= t) | y).sum() for t in np.quantile(s, np.linspace(0, 1, 2001)))
    assert m["best_iou"] == pytest.approx(best, abs=2e-3)


def test_ood_histogram_is_exact_on_bin_aligned_scores():
    rng = np.random.default_rng(1)
    bins = 1024
    s = (rng.integers(0, bins, 5000) + 0.5) / bins  # many ties, each value in its own bin
    y = rng.random(5000) < 0.3 + 0.4 * (s > 0.5)
    hist = OoDHistogram(bins)
    hist.update(torch.from_numpy(s), torch.from_numpy(y))
    exact = ood_metrics(torch.from_numpy(s), torch.from_numpy(y))
    got = hist.metrics()
    for key in ("auroc", "ap", "fpr95", "best_iou"):
        assert got[key] == pytest.approx(exact[key], abs=1e-12)


def labels_with_errors(rng, n, k, error_rate):
    """True classes, predictions wrong on a random ``error_rate`` of pixels, and the error mask."""
    t = rng.integers(0, k, n)
    wrong = rng.random(n) < error_rate
    return t, np.where(wrong, (t + 1) % k, t), wrong


def test_coverage_histogram_equals_the_exact_prefix():
    rng = np.random.default_rng(2)
    n, k = 30000, 4
    t, p, wrong = labels_with_errors(rng, n, k, 0.25)
    s = np.clip(rng.random(n) * 0.7 + 0.3 * wrong, 0, 1)
    hist = CoverageHistogram(k)
    hist.update(torch.from_numpy(s), torch.from_numpy(p), torch.from_numpy(t))
    order = np.argsort(s, kind="stable")
    for point in hist.curve((1.0, 0.8, 0.6, 0.4, 0.05)):
        assert point["achieved_coverage"] >= point["coverage"] - 1e-12
        assert point["achieved_coverage"] - point["coverage"] < 3 / hist.bins + 1e-3  # about one bin's share
        m = round(point["achieved_coverage"] * n)
        ref = confusion_matrix(t[order[:m]], p[order[:m]], labels=range(k))
        iou = np.diag(ref) / (ref.sum(0) + ref.sum(1) - np.diag(ref))
        assert point["miou"] == pytest.approx(iou.mean(), abs=1e-12)
        assert point["classes_scored"] == k
        assert point["accepted_share"] == pytest.approx(ref.sum(1) / np.bincount(t, minlength=k), abs=1e-12)
    exact = coverage_curve(torch.from_numpy(s), torch.from_numpy(p), torch.from_numpy(t), k)
    assert coverage_aurc(hist) == pytest.approx(exact["aurc"], abs=2e-3)


def test_a_class_rejected_whole_drops_out_of_the_coverage_miou():
    """Class 2's pixels all score highest and are all wrong: at 50% coverage none is accepted
    and nothing accepted is predicted as 2, so the mean runs over classes 0 and 1 only."""
    t = np.array([0, 0, 1, 1, 2, 2, 2, 2])
    p = np.array([0, 0, 1, 1, 0, 0, 1, 1])
    s = np.array([0.1, 0.1, 0.1, 0.1, 0.9, 0.9, 0.9, 0.9])
    hist = CoverageHistogram(3, bins=16)
    hist.update(torch.from_numpy(s), torch.from_numpy(p), torch.from_numpy(t))
    full, half = hist.curve((1.0, 0.5))
    assert half["miou"] == pytest.approx(1.0) and half["classes_scored"] == 2
    assert half["accepted_share"] == pytest.approx([1.0, 1.0, 0.0])
    assert full["classes_scored"] == 3 and full["miou"] == pytest.approx((2 / 4 + 2 / 4 + 0) / 3)


def test_aurc_is_exact_with_one_pixel_per_bin():
    rng = np.random.default_rng(3)
    bins = 4096
    s = (rng.permutation(bins)[:3000] + 0.5) / bins
    t = rng.integers(0, 3, 3000)
    p = np.where(rng.random(3000) < 0.3, (t + 1) % 3, t)
    hist = CoverageHistogram(3, bins)
    hist.update(torch.from_numpy(s), torch.from_numpy(p), torch.from_numpy(t))
    exact = coverage_curve(torch.from_numpy(s), torch.from_numpy(p), torch.from_numpy(t), 3)
    assert coverage_aurc(hist) == pytest.approx(exact["aurc"], abs=1e-12)


def test_scorers_are_in_unit_range_and_monotone():
    logits = torch.randn(2, 5, 6, 7) * 5
    out = {"seg_logits": logits, "ood_logits": torch.randn(2, 1, 6, 7)}
    for name, fn in SCORERS.items():
        v = fn(out)
        assert v.shape == (2, 6, 7) and float(v.min()) >= 0 and float(v.max()) <= 1, name
    flat = {"seg_logits": torch.zeros(1, 5, 1, 1), "ood_logits": torch.zeros(1, 1, 1, 1)}
    assert SCORERS["entropy"](flat).item() == pytest.approx(1.0)
    assert SCORERS["max_softmax"](flat).item() == pytest.approx(0.8)
    lo = {"seg_logits": torch.tensor([1.0, 0.0]).view(1, 2, 1, 1)}
    hi = {"seg_logits": torch.tensor([5.0, 0.0]).view(1, 2, 1, 1)}
    for name in ("max_logit", "energy", "max_softmax", "entropy"):
        assert SCORERS[name](hi).item() < SCORERS[name](lo).item(), name  # more confident = less OoD
    assert math.isclose(SCORERS["max_logit"](lo).item(), 1 / (1 + math.exp(0.25)), rel_tol=1e-6)
    # combined = 1 - (1 - sigmoid(ood logit)) x max softmax: OoD logit 0 and softmax (e/(1+e), ...)
    two = {"seg_logits": torch.tensor([1.0, 0.0]).view(1, 2, 1, 1), "ood_logits": torch.zeros(1, 1, 1, 1)}
    assert SCORERS["combined"](two).item() == pytest.approx(1 - 0.5 * math.e / (1 + math.e))
    more_ood = {**two, "ood_logits": torch.full((1, 1, 1, 1), 2.0)}
    assert SCORERS["combined"](more_ood).item() > SCORERS["combined"](two).item()
    assert SCORERS["combined"]({**hi, "ood_logits": two["ood_logits"]}).item() < SCORERS["combined"](two).item()


def test_the_frame_score_weights_max_softmax_by_the_frames_mean_confidence():
    logits = torch.randn(2, 4, 5, 6, generator=torch.Generator().manual_seed(0)) * 3
    logits[1] /= 10  # a frame segmented with low confidence throughout
    p_max = torch.softmax(logits, dim=1).amax(dim=1).double()
    score = SCORERS["frame_max_softmax"]({"seg_logits": logits})
    for i in range(2):  # by hand, one frame at a time
        mean = sum(float(p_max[i, y, x]) for y in range(5) for x in range(6)) / 30
        torch.testing.assert_close(score[i].double(), 1 - p_max[i] * mean, rtol=0, atol=1e-6)
    # within a frame the ranking is max-softmax's
    msp = SCORERS["max_softmax"]({"seg_logits": logits})
    order = msp[0].flatten().argsort()
    assert bool((score[0].flatten()[order].diff() >= 0).all())
    # a pixel as confident as one of the familiar frame scores higher in the unfamiliar frame
    same = logits.clone()
    same[1, :, 0, 0] = same[0, :, 0, 0]
    s = SCORERS["frame_max_softmax"]({"seg_logits": same})
    assert s[1, 0, 0] > s[0, 0, 0]


def test_evaluator_refuses_labels_outside_the_class_table():
    ev = Evaluator(("a", "b"))
    out = {"seg_logits": torch.randn(1, 2, 4, 4), "ood_logits": torch.randn(1, 1, 4, 4)}
    with pytest.raises(ValueError, match="class 3 but the model has 2"):
        ev.update(out, {"seg": torch.full((1, 4, 4), 3, dtype=torch.uint8)})


def test_evaluator_memory_does_not_grow_with_images():
    ev = Evaluator(("a", "b", "c"), ("ood_decoder",))
    sizes = (ev.ood_hist["ood_decoder"].counts.numel(), ev.coverage["ood_decoder"].counts.numel())
    for _ in range(5):
        out = {"seg_logits": torch.randn(2, 3, 16, 16), "ood_logits": torch.randn(2, 1, 16, 16)}
        ev.update(out, {"seg": torch.randint(0, 3, (2, 16, 16)), "ood_target": torch.randint(0, 2, (2, 16, 16))})
    assert (ev.ood_hist["ood_decoder"].counts.numel(), ev.coverage["ood_decoder"].counts.numel()) == sizes
    assert int(ev.ood_hist["ood_decoder"].counts.sum()) == 5 * 2 * 256


def test_calibrated_thresholds_reach_their_targets():
    from selseg.evaluation.streaming import rates_at, selective_at, threshold_for_coverage, threshold_for_tpr

    s, y = random_scores(20000, 7)
    hist = OoDHistogram(4096)
    hist.update(torch.from_numpy(s), torch.from_numpy(y))
    t = threshold_for_tpr(hist, 0.95)
    r = rates_at(hist, t)
    assert r["tpr"] >= 0.95 and rates_at(hist, t + 1 / 4096)["tpr"] < 0.95
    brute_tp = ((s >= t) & y).sum()
    assert r["tpr"] == pytest.approx(brute_tp / y.sum()) and r["fpr"] == pytest.approx(((s >= t) & ~y).sum() / (~y).sum())
    assert r["iou"] == pytest.approx(brute_tp / ((s >= t) | y).sum())
    rng = np.random.default_rng(0)
    cov = CoverageHistogram(3)
    tt, pp = rng.integers(0, 3, 20000), rng.integers(0, 3, 20000)
    cov.update(torch.from_numpy(s), torch.from_numpy(pp), torch.from_numpy(tt))
    for c in (0.9, 0.6, 0.4):
        thr = threshold_for_coverage(cov, c)
        got = selective_at(cov, thr)
        assert got["coverage"] >= c and got["coverage"] == pytest.approx(cov.curve((c,))[0]["achieved_coverage"])
        accepted = s < thr
        assert got["coverage"] == pytest.approx(accepted.mean())


def test_bootstrap_over_images():
    from selseg.evaluation.streaming import PerImageSummaries

    rng = np.random.default_rng(5)
    per = PerImageSummaries(3, ("s",), bins=256)
    full = OoDHistogram(256)
    for _ in range(40):
        y = torch.from_numpy(rng.random(500) < 0.2)
        s = torch.from_numpy(np.clip(rng.normal(0.4, 0.15, 500) + 0.25 * y.numpy(), 0, 1))
        t = torch.from_numpy(rng.integers(0, 3, 500))
        per.update_image({"s": s}, y, torch.ones(500, dtype=torch.bool), t, t)
        full.update(s, y)
    out = per.bootstrap(200, seed=0)
    lo, hi = out["ood"]["s"]["auroc"]
    point = full.metrics()["auroc"]
    assert lo < point < hi and hi - lo < 0.1
    assert out["seg.miou"] == [1.0, 1.0]  # perfect predictions: no spread
    assert per.bootstrap(200, seed=0) == out  # reproducible by seed


def test_failure_metrics_match_sklearn_and_brute_force():
    from selseg.evaluation.streaming import failure_metrics

    rng = np.random.default_rng(9)
    n, k = 20000, 3
    t, p, wrong = labels_with_errors(rng, n, k, 0.2)
    bins = 4096
    s = (rng.permutation(bins * 8)[:n] % bins + 0.5) / bins  # bin-aligned scores with ties
    s = np.where(wrong, np.minimum(s + 819 / bins, (bins - 0.5) / bins), s)  # still bin centres
    hist = CoverageHistogram(k, bins)
    hist.update(torch.from_numpy(s), torch.from_numpy(p), torch.from_numpy(t))
    m = failure_metrics(hist)
    assert m["auroc"] == pytest.approx(roc_auc_score(wrong, s), abs=1e-9)
    assert m["aupr_error"] == pytest.approx(average_precision_score(wrong, s), abs=1e-9)
    # generalized risk with ties spread evenly: the mean over random tie orders converges to it
    order_keys = s + rng.random((20, n)) * 1e-9
    augrc = np.mean([np.mean(np.cumsum(wrong[np.argsort(o)]) / n) for o in order_keys])
    assert m["augrc"] == pytest.approx(augrc, rel=2e-3)
    assert m["aurc"] == pytest.approx(coverage_aurc(hist))
    # AUPR-success: correct pixels positive, ranked by a low score
    assert m["aupr_success"] == pytest.approx(average_precision_score(~wrong, -s), abs=1e-9)
    # E-AURC: minus the AURC of every correct pixel accepted before any error, counted by hand
    errors_first_n = np.maximum(0, np.arange(1, n + 1) - (n - wrong.sum()))
    assert m["eaurc"] == pytest.approx(m["aurc"] - np.mean(errors_first_n / np.arange(1, n + 1)), abs=1e-9)
    assert 0 < m["eaurc"] < m["aurc"]
    # ECE of the confidence 1 - score, 15 equal-width bins, by hand on the pixels themselves
    conf = 1 - s
    group = np.minimum((conf * 15).astype(int), 14)
    ece = sum(abs(np.sum(~wrong[group == g]) - np.sum(conf[group == g])) for g in range(15)) / n
    assert m["ece"] == pytest.approx(ece, abs=1e-9)


def test_ece_of_a_calibrated_and_an_overconfident_score():
    from selseg.evaluation.streaming import failure_metrics

    rng = np.random.default_rng(3)
    n = 200000
    conf = rng.uniform(0.5, 1.0, n)
    right = rng.random(n) < conf  # correct with the probability the confidence says
    t = np.zeros(n, np.int64)
    p = np.where(right, 0, 1)
    for score, expected in ((1 - conf, 0.0), (1 - np.sqrt(conf), None)):
        hist = CoverageHistogram(2)
        hist.update(torch.from_numpy(score), torch.from_numpy(p), torch.from_numpy(t))
        ece = failure_metrics(hist)["ece"]
        if expected is not None:
            assert ece < 0.01
        else:  # sqrt raises every confidence: over-confident by E[sqrt(c) - c] = 0.1119 on U(0.5, 1)
            assert ece == pytest.approx(0.1119, abs=0.005)


def test_coarse_miou_at_on_bin_edges_and_pro_rata():
    from selseg.evaluation.confusion import ConfusionMatrix
    from selseg.evaluation.streaming import PerImageSummaries, coarse_miou_at

    rng = np.random.default_rng(2)
    n = 400
    s = torch.from_numpy(((rng.integers(0, 4, n) + 0.5) / 4) ** 2)  # 4 bins of sqrt(score), centred
    t = torch.from_numpy(rng.integers(0, 3, n))
    p = torch.where(torch.from_numpy(rng.random(n)) < s, torch.from_numpy(rng.integers(0, 3, n)), t)
    per = PerImageSummaries(3, ("s",), coverage_bins=4)
    per.update_image({"s": s}, None, None, p, t)
    cells = per.coverage["s"][0].double()[None]
    order = torch.argsort(s, stable=True)
    for bins_accepted in (1, 2, 3):
        keep = s < (bins_accepted / 4) ** 2
        cm = ConfusionMatrix(3)
        cm.update(p[keep], t[keep])
        assert coarse_miou_at(cells, float(keep.float().mean()))[0] == pytest.approx(cm.miou())
    # half way through the second bin: the first bin plus half of the second's counts
    first, second = s < 0.25 ** 2, (s >= 0.25 ** 2) & (s < 0.5 ** 2)
    cov = (first.sum() + 0.5 * second.sum()).item() / n
    acc = {k: np.zeros(3) for k in ("tp", "pred", "gt")}
    for mask, w in ((first, 1.0), (second, 0.5)):
        for c in range(3):
            acc["tp"][c] += w * ((p == c) & (t == c) & mask).sum().item()
            acc["pred"][c] += w * ((p == c) & mask).sum().item()
            acc["gt"][c] += w * ((t == c) & mask).sum().item()
    iou = acc["tp"] / (acc["gt"] + acc["pred"] - acc["tp"])
    assert coarse_miou_at(cells, cov)[0] == pytest.approx(iou.mean())
    assert order.numel() == n


def test_bootstrap_intervals_of_coverage_metrics_hold_the_point_estimate():
    from selseg.evaluation.streaming import CoverageHistogram, PerImageSummaries, coverage_aurc

    rng = np.random.default_rng(8)
    per = PerImageSummaries(3, ("s",), bins=64, coverage_bins=256)
    full = CoverageHistogram(3)
    for _ in range(60):
        t = torch.from_numpy(rng.integers(0, 3, 800))
        wrong = torch.from_numpy(rng.random(800) < 0.3)
        p = torch.where(wrong, (t + 1) % 3, t)
        s = torch.from_numpy(np.clip(rng.normal(0.4, 0.15, 800) + 0.3 * wrong.numpy(), 0, 1))
        per.update_image({"s": s}, None, None, p, t)
        full.update(s, p, t)
    out = per.bootstrap(300, seed=1)["coverage"]["s"]
    point = {c: full.curve((c,))[0]["miou"] for c in (0.9, 0.6)}
    for c in (0.9, 0.6):
        lo, hi = out[f"miou@{c}"]
        assert lo < point[c] < hi and hi - lo < 0.05
    lo, hi = out["aurc"]
    assert lo < coverage_aurc(full) < hi
    centre = per.bootstrap(300, seed=1)["coverage_coarse_point"]["s"]
    assert centre["miou@0.6"] == pytest.approx(point[0.6], abs=0.01) and centre["aurc"] == pytest.approx(coverage_aurc(full), abs=0.01)


def test_coverage_intervals_resolve_scores_piled_near_zero():
    """60% of the pixels with 1 - max softmax below 0.004 (one linear 1/256 bin): the
    intervals at 40% and 60% coverage must still differ."""
    from selseg.evaluation.streaming import PerImageSummaries

    rng = np.random.default_rng(3)
    per = PerImageSummaries(3, ("s",), bins=64)
    for _ in range(30):
        t = torch.from_numpy(rng.integers(0, 3, 1000))
        confident = torch.from_numpy(rng.random(1000) < 0.6)
        s = torch.where(confident, torch.from_numpy(rng.random(1000) * 0.004), torch.from_numpy(rng.random(1000)))
        # the errors concentrate on the least confident of the confident pixels
        wrong = (s > 0.002) & (torch.from_numpy(rng.random(1000)) < 0.5)
        per.update_image({"s": s}, None, None, torch.where(wrong, (t + 1) % 3, t), t)
    out = per.bootstrap(100, seed=0)
    assert out["coverage"]["s"]["miou@0.4"][0] > out["coverage"]["s"]["miou@0.6"][1]


def test_frame_failure_metrics_against_scipy_and_by_hand():
    from scipy.stats import spearmanr

    from selseg.evaluation.streaming import frame_failure_metrics

    rng = np.random.default_rng(4)
    risk = rng.random(300)
    score = np.round(risk + rng.normal(0, 0.3, 300), 1)  # ties
    m = frame_failure_metrics(torch.from_numpy(score), torch.from_numpy(risk))
    assert m["spearman"] == pytest.approx(spearmanr(score, risk).statistic, abs=1e-9)
    order = np.argsort(score, kind="stable")
    by_hand = np.mean(np.cumsum(risk[order]) / np.arange(1, 301))
    best = np.mean(np.cumsum(np.sort(risk)) / np.arange(1, 301))
    assert m["aurc"] == pytest.approx(by_hand) and m["eaurc"] == pytest.approx(by_hand - best)
    assert m["eaurc"] > 0 and m["frames"] == 300
    perfect = frame_failure_metrics(torch.from_numpy(risk), torch.from_numpy(risk))
    assert perfect["eaurc"] == pytest.approx(0, abs=1e-12) and perfect["spearman"] == pytest.approx(1)


def test_the_evaluator_keeps_each_frames_mean_score_and_risk():
    from selseg.evaluation.evaluate import Evaluator

    rng = torch.Generator().manual_seed(0)
    logits = torch.randn(3, 4, 6, 8, generator=rng)
    seg = torch.randint(0, 4, (3, 6, 8), generator=rng)
    seg[1] = IGNORE_INDEX  # a frame with no labelled pixel: not a frame of the aggregate
    seg[2, :3] = IGNORE_INDEX
    ev = Evaluator(("a", "b", "c", "d"), scorers=("max_softmax",), ood=False)
    ev.update({"seg_logits": logits, "ood_logits": torch.zeros(3, 1, 6, 8)}, {"seg": seg})
    frames = ev.segmentation()["failure"]["max_softmax"]["frames"]
    score = 1 - torch.softmax(logits, 1).amax(1)
    pred = logits.argmax(1)
    means, risks = [], []
    for i in (0, 2):
        lab = seg[i] != IGNORE_INDEX
        means.append(float(score[i][lab].mean()))
        risks.append(float((pred[i][lab] != seg[i][lab]).float().mean()))
    from selseg.evaluation.streaming import frame_failure_metrics

    expected = frame_failure_metrics(torch.tensor(means, dtype=torch.float64), torch.tensor(risks, dtype=torch.float64))
    assert frames == pytest.approx(expected)
    assert frames["frames"] == 2
