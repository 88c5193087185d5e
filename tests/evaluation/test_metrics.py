import numpy as np
import pytest
import torch
from sklearn.metrics import average_precision_score, confusion_matrix, roc_auc_score, roc_curve

from selseg.conventions import IGNORE_INDEX
from selseg.evaluation.confusion import ConfusionMatrix
from selseg.evaluation.ood_metrics import best_iou, iou_at, ood_curve, ood_metrics
from selseg.evaluation.selective import coverage_curve


@pytest.mark.parametrize("seed", range(3))
@pytest.mark.parametrize("ties", [False, True])
def test_ood_metrics_match_sklearn(seed, ties):
    rng = np.random.default_rng(seed)
    y = rng.random(3000) < 0.2
    s = rng.normal(size=3000) + 1.2 * y
    if ties:
        s = np.round(s, 1)
    m = ood_metrics(torch.from_numpy(s), torch.from_numpy(y))
    assert m["auroc"] == pytest.approx(roc_auc_score(y, s), abs=1e-12)
    assert m["ap"] == pytest.approx(average_precision_score(y, s), abs=1e-12)
    fpr, tpr, _ = roc_curve(y, s, drop_intermediate=False)
    assert m["fpr95"] == pytest.approx(fpr[np.argmax(tpr >= 0.95)], abs=1e-12)
    ious = [((s >= t) & y).sum() / ((s >= t) | y).sum() for t in np.unique(s)]
    assert m["best_iou"] == pytest.approx(max(ious), abs=1e-12)
    curve = ood_curve(torch.from_numpy(s), torch.from_numpy(y))
    t = float(np.quantile(s, 0.7))
    assert iou_at(curve, t) == pytest.approx(((s >= t) & y).sum() / ((s >= t) | y).sum(), abs=1e-12)
    assert best_iou(curve)[0] == m["best_iou"]


def test_confusion_and_iou_against_sklearn():
    rng = np.random.default_rng(0)
    t = rng.integers(0, 4, 1000)
    p = np.where(rng.random(1000) < 0.7, t, rng.integers(0, 4, 1000))
    t[:50] = IGNORE_INDEX
    cm = ConfusionMatrix(4)
    cm.update(torch.from_numpy(p), torch.from_numpy(t))
    ref = confusion_matrix(t[50:], p[50:], labels=range(4))
    assert np.array_equal(cm.matrix.numpy(), ref)
    iou = np.diag(ref) / (ref.sum(0) + ref.sum(1) - np.diag(ref))
    assert cm.miou() == pytest.approx(iou.mean())


def test_coverage_curve_against_brute_force():
    rng = np.random.default_rng(1)
    n = 2000
    t = rng.integers(0, 3, n)
    wrong = rng.random(n) < 0.3
    p = np.where(wrong, (t + 1) % 3, t)
    s = rng.random(n) + 0.5 * wrong  # errors score higher
    out = coverage_curve(torch.from_numpy(s), torch.from_numpy(p), torch.from_numpy(t), 3, (1.0, 0.5))
    order = np.argsort(s, kind="stable")
    for point in out["curve"]:
        k = int(np.ceil(point["coverage"] * n))
        ref = confusion_matrix(t[order[:k]], p[order[:k]], labels=range(3))
        iou = np.diag(ref) / (ref.sum(0) + ref.sum(1) - np.diag(ref))
        assert point["miou"] == pytest.approx(iou.mean())
    assert out["curve"][1]["miou"] > out["curve"][0]["miou"]
    errs = (p[order] != t[order]).astype(float)
    assert out["aurc"] == pytest.approx(np.mean(np.cumsum(errs) / np.arange(1, n + 1)))
