"""Classwise scores: a pixel's score ranked among the validation pixels predicted as its class."""

from pathlib import Path

import numpy as np
import pytest
import torch

import selseg
from selseg.api import ArgumentError
from selseg.data.object_sources import ShapeSource
from selseg.evaluation.classwise import (cdf_from_counts, class_counts, classwise_histogram, classwise_name,
                                        classwise_scores)
from selseg.evaluation.streaming import CoverageHistogram, selective_at, threshold_for_coverage
from tests.fakedata import write_ood_folder, write_segnet_tree

CHECKPOINT = Path(__file__).parents[1] / "fixtures" / "legacy_v1" / "stage2.ckpt"


def _pixels(n: int, k: int, seed: int):
    g = torch.Generator().manual_seed(seed)
    pred = torch.randint(k, (n,), generator=g)
    true = torch.where(torch.rand(n, generator=g) < 0.7, pred, torch.randint(k, (n,), generator=g))
    # class c's scores live around c / k: a global ranking rejects the high classes first
    scores = ((pred.double() + torch.rand(n, generator=g, dtype=torch.float64)) / k).clamp(0, 1 - 1e-9).float()
    return scores, pred, true


def _fitted(n: int, k: int, seed: int):
    """Pixels, their coverage histogram and its class CDFs."""
    s, p, t = _pixels(n, k, seed)
    hist = CoverageHistogram(k)
    hist.update(s, p, t)
    return s, p, t, hist, cdf_from_counts(class_counts(hist))


def test_the_classwise_score_is_the_empirical_cdf_of_the_class_on_validation():
    k = 4
    val_s, val_p, _, hist, cdf = _fitted(20000, k, 0)
    test_s, test_p, _ = _pixels(500, k, 1)
    got = classwise_scores(test_s, test_p, cdf)
    # independently: the mid-rank of the bin among the class's validation pixels
    bins = hist.bins
    vb, tb = np.floor(val_s.double().numpy() * bins), np.floor(test_s.double().numpy() * bins)
    want = [np.mean(vb[val_p.numpy() == c] < b) + np.mean(vb[val_p.numpy() == c] == b) / 2
            for b, c in zip(tb, test_p.numpy())]
    np.testing.assert_allclose(got.numpy(), want, atol=1e-6)
    # a class the validation set never predicts takes the pooled CDF
    counts = class_counts(hist)
    counts[2] = 0
    cdf2 = cdf_from_counts(counts)
    rest = vb[val_p.numpy() != 2][:, None]
    pooled = np.mean(rest < np.arange(bins)[None, :], axis=0) + np.mean(rest == np.arange(bins)[None, :], axis=0) / 2
    np.testing.assert_allclose(cdf2[2].numpy(), pooled, atol=1e-6)


def test_the_derived_histogram_is_the_one_the_classwise_scores_fill():
    k = 5
    s, p, t, hist, cdf = _fitted(30000, k, 2)
    direct = CoverageHistogram(k)
    direct.update(classwise_scores(s, p, cdf), p, t)
    assert torch.equal(classwise_histogram(hist, cdf).counts, direct.counts)


def test_one_threshold_keeps_about_the_same_share_of_every_predicted_class():
    k = 4
    s, p, _, hist, cdf = _fitted(40000, k, 3)
    ranked = classwise_histogram(hist, cdf)
    for coverage in (0.8, 0.6, 0.4):
        plain, classwise = threshold_for_coverage(hist, coverage), threshold_for_coverage(ranked, coverage)
        kept_plain = [(s[p == c] < plain).float().mean().item() for c in range(k)]
        kept = [(classwise_scores(s, p, cdf)[p == c] < classwise).float().mean().item() for c in range(k)]
        # the global threshold keeps the low-score classes whole and rejects the high ones first;
        # the classwise one keeps each class near the coverage
        assert max(kept_plain) == 1.0 and min(kept_plain) < coverage - 0.15
        assert max(abs(x - coverage) for x in kept) < 0.02
        assert selective_at(ranked, classwise)["coverage"] == pytest.approx(coverage, abs=0.01)


@pytest.fixture(scope="module")
def val_set(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("classwise")
    frames, photos = write_segnet_tree(tmp / "id", {"train": 2, "val": 2, "test": 6}), write_ood_folder(tmp / "ood")
    return selseg.make_ood_testset(frames, out=tmp / "ood-test", class_table="synthetic_streets",
                                   shapes=ShapeSource(str(photos), part="all"))


def test_calibrate_and_evaluate_a_classwise_scorer(val_set, tmp_path):
    import shutil

    ckpt = tmp_path / "model.ckpt"
    shutil.copy2(CHECKPOINT, ckpt)
    folder = dict(images=val_set / "images", labels=val_set / "labels")
    with pytest.raises(ArgumentError, match="needs a calibration"):
        selseg.evaluate_checkpoint(ckpt, **folder, score="max_softmax_classwise")
    with pytest.raises(ArgumentError, match="NAME_classwise"):
        selseg.evaluate_checkpoint(ckpt, **folder, score="entropy_classwise")
    with pytest.raises(ArgumentError, match="run selseg calibrate"):
        selseg.predict(ckpt, [folder["images"]], out=tmp_path / "p", score="max_softmax_classwise", threshold=0.5)
    cal = selseg.calibrate(ckpt, **folder)
    for base in ("max_softmax", "ood_decoder", "combined"):
        assert classwise_name(base) in cal.scorers
    result = selseg.evaluate_checkpoint(ckpt, **folder, score="max_softmax_classwise", calibration=cal.path,
                                        bootstrap=20, out=tmp_path / "eval")
    block = result.block("max_softmax_classwise")
    # evaluated on its own validation set, each predicted class keeps about the calibrated share
    at = block["calibrated"]["coverage"]["0.6"]
    point = next(p for p in block["coverage"]["curve"] if p["coverage"] == 0.6)
    assert at["coverage"] == pytest.approx(point["achieved_coverage"]) and 0.6 <= at["coverage"] < 0.65
    assert block["coverage"]["miou_at"]["0.6"] is not None
    assert "max_softmax_classwise" in result.bootstrap["coverage"]
    # the base scorers' numbers are unchanged by the classwise ones beside them
    plain = selseg.evaluate_checkpoint(ckpt, **folder, score="max_softmax")
    assert plain.block("max_softmax")["coverage"] == result.block("max_softmax")["coverage"]
    # by hand: the classwise score of every validation pixel, with the calibration's CDFs
    model, _ = selseg.load_checkpoint(ckpt)
    cdf = cal.class_cdfs()["max_softmax_classwise"]
    from selseg.conventions import IGNORE_INDEX, OOD_LABEL
    from selseg.data.labelled_ood_folder import LabelledOoDFolder
    from selseg.evaluation.scores import max_softmax_score

    data = LabelledOoDFolder(folder["images"], folder["labels"], cdf.shape[0], OOD_LABEL, IGNORE_INDEX, False, None)
    kept, total = torch.zeros(cdf.shape[0]), torch.zeros(cdf.shape[0])
    threshold = cal.coverage_threshold("max_softmax_classwise", 0.6)
    predictor = selseg.Predictor(ckpt, score="max_softmax_classwise", threshold=threshold, class_cdf=cdf)
    agree = []
    with torch.no_grad():
        for i in range(len(data)):
            item = data[i]
            out = model.eval()(item["image"][None])
            pred = out["seg_logits"].argmax(1)[0]
            labelled = item["seg"] != IGNORE_INDEX
            full = classwise_scores(max_softmax_score(out)[0], pred, cdf)
            # the deployed path gives the same classwise scores (up to float noise at bin edges)
            frame = predictor(item["image"].permute(1, 2, 0).numpy().copy())
            agree.append(np.isclose(frame.score, full.numpy(), atol=1e-6).mean())
            score = full[labelled]
            c = pred[labelled]
            total += torch.bincount(c, minlength=cdf.shape[0]).float()
            kept += torch.bincount(c[score < threshold], minlength=cdf.shape[0]).float()
    share = kept[total > 200] / total[total > 200]
    assert share.numel() >= 2 and float((share - 0.6).abs().max()) < 0.1
    assert min(agree) > 0.99
    run = selseg.predict(ckpt, [folder["images"]], out=tmp_path / "p", score="max_softmax_classwise", coverage=0.6)
    assert run.threshold == threshold
    with pytest.raises(ValueError, match="give its class_cdf"):
        selseg.Predictor(ckpt, score="combined_classwise")
