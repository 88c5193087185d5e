"""Certified error rates of accepted pixels (selseg.evaluation.risk_control): the bounds
against independent computations, and their promise checked by simulation on populations
whose risk is known."""

import math

import numpy as np
import pytest
import torch
from scipy.special import xlogy
from scipy.stats import binom

from selseg.evaluation.risk_control import (FrameCounts, RiskNotCertifiable, _fixed_sequence, certify, certify_crc,
                                            certify_ltt, hoeffding_bentkus_p_value, ltt_p_values,
                                            smallest_certifiable_alpha)
from selseg.evaluation.streaming import PerImageSummaries


def test_hoeffding_bentkus_against_its_formula():
    for mean, n, alpha in [(0.05, 200, 0.1), (0.08, 50, 0.1), (0.0, 30, 0.05), (0.12, 100, 0.1), (0.19, 400, 0.2)]:
        a = min(mean, alpha)
        h = xlogy(a, a / alpha) + xlogy(1 - a, (1 - a) / (1 - alpha))
        expected = min(1.0, math.exp(-n * h), math.e * binom.cdf(math.ceil(n * mean), n, alpha))
        assert hoeffding_bentkus_p_value(mean, n, alpha) == pytest.approx(expected, rel=1e-9)
    # a mean at or above alpha is no evidence; more frames at the same mean, more evidence
    assert hoeffding_bentkus_p_value(0.1, 100, 0.1) > 0.5
    assert hoeffding_bentkus_p_value(0.05, 400, 0.1) < hoeffding_bentkus_p_value(0.05, 100, 0.1)


def test_frame_counts_from_per_image_cells_are_the_pixels_below_each_threshold():
    rng = np.random.default_rng(0)
    k, bins = 4, 16
    summaries = PerImageSummaries(k, ("s",), coverage_bins=bins)
    frames = []
    for _ in range(5):
        target = torch.from_numpy(rng.integers(0, k, (12, 10)))
        target[0, :3] = 255  # void: never counted
        prediction = torch.where(torch.from_numpy(rng.random((12, 10)) < 0.7), target, torch.from_numpy(
            rng.integers(0, k, (12, 10))))
        prediction[target == 255] = 0
        # scores away from the bins' edges (sqrt-spaced), so "below threshold j" is unambiguous
        edges = (rng.integers(0, bins, (12, 10)) + 0.5) / bins
        score = torch.from_numpy(edges ** 2)
        summaries.update_image({"s": score}, None, None, prediction, target)
        frames.append((score.numpy(), prediction.numpy(), target.numpy()))
    counts = FrameCounts.from_coverage_cells(torch.stack(summaries.coverage["s"]).numpy())
    for i, (score, prediction, target) in enumerate(frames):
        labelled = target != 255
        for j, t in enumerate(counts.thresholds):
            accepted = labelled & (score < t)
            assert counts.accepted[i, j] == accepted.sum()
            assert counts.wrong[i, j] == (accepted & (prediction != target)).sum()
            for c in range(k):
                assert counts.wrong_class[i, j, c] == (accepted & (target == c) & (prediction != c)).sum()


def synthetic_population(rng, n: int, base: np.ndarray, pixels: int = 1000) -> FrameCounts:
    """Frames whose error rate at threshold j is ``base[j] * (0.5 + u)``, u ~ U(0, 1): the risk
    R(t_j) is base[j] (no clipping for base <= 2/3); every frame accepts ``pixels`` labelled
    pixels at every threshold (the coverage is the thresholds' share, 1 here)."""
    u = rng.random(n)
    wrong = np.round(np.outer(0.5 + u, base) * pixels).astype(np.int64)
    accepted = np.full_like(wrong, pixels)
    m = len(base)
    return FrameCounts(np.linspace(0.01, 1, m), accepted, wrong, accepted[:, :, None], wrong[:, :, None])


@pytest.mark.parametrize("bound", ["hb", "wsr"])
@pytest.mark.parametrize("alpha,delta", [(0.1, 0.1), (0.2, 0.05)])
def test_learn_then_test_keeps_its_promise_on_a_population_of_known_risk(alpha, delta, bound):
    rng = np.random.default_rng(1)
    base = np.linspace(0.0, 0.4, 81)  # the true risk of each threshold, increasing
    violations, splits = 0, 400
    for _ in range(splits):
        cert = certify_ltt(synthetic_population(rng, 200, base), alpha, delta, bound=bound)
        j = int(np.argmin(np.abs(np.linspace(0.01, 1, 81) - cert.threshold)))
        violations += base[j] > alpha
        assert cert.coverage == 1.0 and cert.calibration_risk <= alpha
    # at most delta of the draws certify a threshold whose true risk exceeds alpha (binomial margin)
    assert violations <= binom.ppf(0.999, splits, delta)
    # and it is not vacuous: the certified risk is close below alpha on average
    cert = certify_ltt(synthetic_population(rng, 2000, base), alpha, delta, bound=bound)
    j = int(np.argmin(np.abs(np.linspace(0.01, 1, 81) - cert.threshold)))
    assert alpha - 0.03 <= base[j] <= alpha


@pytest.mark.parametrize("fraction", [None, 0.5, 0.75, 0.9])
def test_the_betting_p_value_against_its_capital_process_and_the_bentkus_one(fraction):
    from selseg.evaluation.risk_control import WSR_BET_FRACTION, wsr_p_value

    rng = np.random.default_rng(7)
    losses, alpha, delta = rng.beta(2, 30, size=150), 0.1, 0.1  # mean ~0.06, small variance
    c = WSR_BET_FRACTION if fraction is None else fraction
    capital, best, total, squares = 1.0, 1.0, 0.0, 0.0
    for i, x in enumerate(losses):  # the bets written out one frame at a time
        mean = total / i if i else 0.5
        var = (0.25 + squares) / (i + 1)
        lam = min(math.sqrt(2 * math.log(1 / delta) / (len(losses) * var)), c / (1 - alpha))
        assert 1 + lam * (alpha - 1.0) > 0  # the worst loss leaves the capital positive
        capital *= 1 + lam * (alpha - x)
        best = max(best, capital)
        total += x
        squares += (x - mean) ** 2
    assert wsr_p_value(losses, alpha, delta, fraction) == pytest.approx(min(1.0, 1 / best), rel=1e-9)
    # low-variance losses: far more evidence than Hoeffding-Bentkus finds in their mean
    assert wsr_p_value(losses, alpha, delta) < hoeffding_bentkus_p_value(float(losses.mean()), 150, alpha)
    assert wsr_p_value(np.full(50, 0.2), alpha, delta, fraction) == 1.0  # above alpha: no evidence


def test_a_bet_fraction_of_one_or_more_is_refused():
    from selseg.evaluation.risk_control import wsr_p_value

    with pytest.raises(ValueError, match="bet_fraction"):
        wsr_p_value(np.zeros(10), 0.1, 0.1, 1.0)


def test_fixed_sequence_stops_at_the_first_threshold_it_cannot_certify():
    assert _fixed_sequence(np.array([0.01, 0.02, 0.5, 0.01]), 0.05) == 1
    assert _fixed_sequence(np.array([0.2, 0.01]), 0.05) is None
    # a bump of risk in the middle of the grid: nothing beyond it is certified, even where it is low again
    rng = np.random.default_rng(2)
    base = np.array([0.01, 0.02, 0.03, 0.3, 0.02, 0.02])
    cert = certify_ltt(synthetic_population(rng, 500, base), 0.1, 0.1)
    assert cert.threshold == pytest.approx(np.linspace(0.01, 1, 6)[2])


def test_no_certifiable_threshold_names_the_smallest_certifiable_risk():
    rng = np.random.default_rng(3)
    counts = synthetic_population(rng, 100, np.linspace(0.15, 0.4, 20))
    with pytest.raises(RiskNotCertifiable, match=r"smallest certifiable risk is 0\.\d+") as err:
        certify_ltt(counts, 0.1, 0.1)
    smallest = err.value.smallest_alpha
    assert smallest == smallest_certifiable_alpha(counts, 0.1)
    certify_ltt(counts, smallest, 0.1)  # certifies at it ...
    with pytest.raises(RiskNotCertifiable):  # ... and not one grid step below
        certify_ltt(counts, smallest - 0.001, 0.1)


def test_the_worst_class_form_rejects_only_when_every_class_is_below_alpha():
    rng = np.random.default_rng(4)
    n, m = 300, 10
    base_good, base_bad = np.linspace(0.0, 0.1, m), np.linspace(0.0, 0.4, m)
    u = rng.random((n, 1))
    good = np.round((0.5 + u) * base_good * 500).astype(np.int64)
    bad = np.round((0.5 + u) * base_bad * 500).astype(np.int64)
    accepted_class = np.full((n, m, 2), 500)
    wrong_class = np.stack([good, bad], axis=-1)
    counts = FrameCounts(np.linspace(0.1, 1, m), accepted_class.sum(-1), wrong_class.sum(-1), accepted_class,
                         wrong_class)
    p_each = [ltt_p_values(FrameCounts(counts.thresholds, accepted_class[..., c], wrong_class[..., c],
                                       accepted_class[..., c:c + 1], wrong_class[..., c:c + 1]), 0.15) for c in (0, 1)]
    assert np.allclose(ltt_p_values(counts, 0.15, per_class=True), np.maximum(*p_each))
    overall, worst = certify_ltt(counts, 0.15, 0.1), certify_ltt(counts, 0.15, 0.1, per_class=True)
    assert worst.threshold < overall.threshold  # the bad class binds first
    j = list(counts.thresholds).index(worst.threshold)
    assert base_bad[j] <= 0.15 and worst.calibration_risk == pytest.approx(counts.class_losses()[:, j, 1].mean())


def test_conformal_risk_control_against_its_formula_and_in_expectation():
    rng = np.random.default_rng(5)
    base = np.linspace(0.0, 0.4, 41)
    counts = synthetic_population(rng, 100, base)
    cert = certify_crc(counts, 0.1)
    losses = np.maximum.accumulate(counts.losses(), axis=1)
    bounds = [100 / 101 * losses[:, j].mean() + 1 / 101 for j in range(41)]
    expected = max(j for j in range(41) if bounds[j] <= 0.1)
    assert cert.threshold == pytest.approx(counts.thresholds[expected]) and cert.delta is None
    # E[loss of a new frame at the chosen threshold] <= alpha over many calibration draws
    test_losses = []
    for _ in range(300):
        everything = synthetic_population(rng, 51, base)
        calibration, new = everything.subset(np.arange(50)), everything.subset(np.array([50]))
        j = list(calibration.thresholds).index(certify_crc(calibration, 0.1).threshold)
        test_losses.append(new.losses()[0, j])
    assert np.mean(test_losses) <= 0.1 + 3 * np.std(test_losses) / math.sqrt(300)
    with pytest.raises(RiskNotCertifiable, match=r"1/\(n\+1\)"):
        certify_crc(counts.subset(np.arange(5)), 0.1)


def test_bad_arguments():
    counts = synthetic_population(np.random.default_rng(0), 10, np.linspace(0, 0.2, 5))
    for alpha, delta in [(0, 0.1), (1, 0.1), (0.1, 0), (0.1, 1.5)]:
        with pytest.raises(ValueError):
            certify(counts, alpha, delta)
    with pytest.raises(ValueError, match="needs delta"):
        certify(counts, 0.1, None, method="ltt")
    with pytest.raises(ValueError, match="method"):
        certify(counts, 0.1, 0.1, method="bonferroni")


def test_calibrate_certifies_and_predict_rejects_at_the_certified_threshold(tmp_path):
    import json

    from selseg.api.arguments import ArgumentError
    from selseg.api.evaluation import calibrate
    from selseg.api.prediction import predict
    from tests.fakedata import tiny_camvid_checkpoint, write_segnet_tree

    checkpoint, _ = tiny_camvid_checkpoint(tmp_path / "net")
    frames = write_segnet_tree(tmp_path / "cal", {"train": 1, "val": 12, "test": 1}, seed=3)
    cal = calibrate(checkpoint, test_set=f"segnet:{frames}:val", class_table="camvid", risks=(0.98, 0.001),
                    delta=0.2, out=tmp_path / "cal.json")
    stored = json.loads((tmp_path / "cal.json").read_text())["certified"]
    assert set(stored) == set(cal.scorers) - {k for k in cal.scorers if k.endswith("_classwise")}
    loose, tight = stored["max_softmax"]
    assert loose["alpha"] == 0.98 and loose["frames"] == 12 and loose["method"] == "ltt-wsr" and loose["delta"] == 0.2
    assert loose.get("certified", True) and 0 < loose["coverage"] <= 1
    assert tight["certified"] is False and tight["smallest_alpha"] > 0.001
    # predict takes the certified threshold as it takes a calibrated coverage
    import shutil

    shutil.copyfile(tmp_path / "cal.json", f"{checkpoint}.calibration.json")
    run = predict(checkpoint, [frames / "val"], out=tmp_path / "pred", score="max_softmax", risk=0.98)
    record = json.loads((run.out / "predict.json").read_text())
    assert record["threshold"] == loose["threshold"]
    # the shift alarm: each frame's statistic is its mean score, and the calibration kept those of
    # its frames (the same frames here, so each statistic is one of them)
    kept = np.array(json.loads((tmp_path / "cal.json").read_text())["frame_statistics"]["max_softmax"])
    assert len(kept) == 12
    for entry in record["outputs"]:
        shift = entry["shift"]
        assert shift["statistic"] == pytest.approx(np.load(run.out / f"{entry['name']}_ood.npy").mean(), abs=1e-6)
        assert np.abs(kept - shift["statistic"]).min() < 1e-5
        assert 0 < shift["p_value"] <= 1 and shift["guarantee_holds"] is True
    with pytest.raises(ArgumentError, match=r"the smallest certifiable risk is"):
        predict(checkpoint, [frames / "val"], out=tmp_path / "pred2", score="max_softmax", risk=0.001)
    with pytest.raises(ArgumentError, match=r"not coverage and risk"):
        predict(checkpoint, [frames / "val"], out=tmp_path / "pred3", coverage=0.8, risk=0.98)
