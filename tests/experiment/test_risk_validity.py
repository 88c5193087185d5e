"""The promise checks of certified risks (selseg.experiment.risk_validity) on populations whose
risk is known."""

import numpy as np
import pytest
from scipy.stats import binomtest

from selseg.evaluation.risk_control import FrameCounts
from selseg.experiment.risk_validity import (alarm_streams, clopper_pearson, in_domain_splits, oracle_coverage,
                                             shifted_splits)


def population(rng, n: int, scale: float = 1.0, m: int = 40) -> FrameCounts:
    """Frames accepting a growing share of their 1000 labelled pixels as the threshold grows
    (10% to 100%), with error rate ``scale * base_j * (0.5 + u)`` among them."""
    share = np.linspace(0.1, 1.0, m)
    base = np.linspace(0.0, 0.3, m)
    u = rng.random((n, 1))
    accepted = np.round(np.tile(share * 1000, (n, 1))).astype(np.int64)
    wrong = np.round(np.clip(scale * base * (0.5 + u), 0, 1) * accepted).astype(np.int64)
    return FrameCounts(np.linspace(0.02, 1, m), accepted, wrong, accepted[:, :, None], wrong[:, :, None])


def test_clopper_pearson_is_scipy_s_exact_interval():
    for k, n in [(0, 50), (3, 200), (20, 200), (50, 50)]:
        ci = binomtest(k, n).proportion_ci(confidence_level=0.95, method="exact")
        assert clopper_pearson(k, n) == pytest.approx((ci.low, ci.high), abs=1e-9)


def test_in_domain_splits_keep_the_promise_and_report_the_oracle_coverage():
    rows = in_domain_splits(population(np.random.default_rng(0), 400), [0.1], [0.1], splits=200,
                            calibration_frames=200)
    (row,) = rows
    assert row["splits"] == 200 and row["holds"] and row["violation_rate"] <= 0.1
    assert 0 < row["coverage"] <= row["oracle_coverage"] <= 1
    # the oracle: the largest coverage whose risk on the frames is <= alpha
    counts = population(np.random.default_rng(1), 100)
    risks, coverage = counts.losses().mean(0), counts.coverage()
    assert oracle_coverage(counts, 0.1) == pytest.approx(max(c for r, c in zip(risks, coverage) if r <= 0.1))


def test_a_calibration_of_another_domain_breaks_the_promise_and_recalibration_restores_it():
    rng = np.random.default_rng(2)
    home, away = population(rng, 300), population(rng, 300, scale=2.0)
    rows = {r["recalibrate"]: r for r in shifted_splits(home, away, [0.1], [0.1], splits=100, calibration_frames=200,
                                                       recalibration=(50,))}
    assert rows[0]["violation_rate"] > 0.9  # the home threshold accepts too much on the harder domain
    assert rows[50]["holds"] and rows[50]["coverage"] < rows[0]["coverage"]


def test_alarm_streams_measure_delay_and_false_alarms():
    rng = np.random.default_rng(3)
    result = alarm_streams(rng.normal(size=200), rng.normal(size=300), rng.normal(loc=3.0, size=100), runs=40)
    assert result["median_delay"] <= 10 and result["within_10"] >= 0.9
    assert result["false_alarms_per_1000"] <= 2
    none = alarm_streams(rng.normal(size=200), rng.normal(size=300), rng.normal(size=100), runs=20)
    assert none["never"] >= 18  # no shift: almost no stream alarms after the "switch"


def test_the_experiment_script_records_a_set_and_analyses_splits(tmp_path):
    import json
    import subprocess
    import sys
    from pathlib import Path

    from tests.fakedata import tiny_camvid_checkpoint, write_segnet_tree

    checkpoint, _ = tiny_camvid_checkpoint(tmp_path / "net")
    frames = write_segnet_tree(tmp_path / "frames", {"train": 1, "val": 30, "test": 12}, seed=5)
    script = str(Path(__file__).parents[2] / "experiments" / "risk_validity.py")
    env = {"PYTHONPATH": str(Path(__file__).parents[2] / "src"), "PATH": "/usr/bin:/bin"}
    for split in ("val", "test"):
        done = subprocess.run([sys.executable, script, "record", "--checkpoint", str(checkpoint), "--test-set",
                               f"segnet:{frames}:{split}", "--name", split, "--out", str(tmp_path / "out")],
                              capture_output=True, text=True, timeout=300, env=env)
        assert done.returncode == 0, done.stderr[-2000:]
    recorded = np.load(tmp_path / "out" / "val.npz")
    assert recorded["max_softmax.cells"].shape[0] == 30 and recorded["max_softmax.means"].shape == (30,)
    done = subprocess.run([sys.executable, script, "analyse", "--out", str(tmp_path / "out"), "--home", "val",
                           "--shifted", "test", "--splits", "20", "--calibration-frames", "20", "--recalibration", "5",
                           "--alphas", "0.9", "--deltas", "0.2"], capture_output=True, text=True, timeout=300, env=env)
    assert done.returncode == 0, done.stderr[-2000:]
    result = json.loads((tmp_path / "out" / "risk_validity.json").read_text())
    assert result["in_domain"]["ltt"][0]["splits"] == 20 and {r["recalibrate"] for r in result["shifted"]["test"]} == {0, 5}
    assert "median_delay" in result["alarm"]["test"]
