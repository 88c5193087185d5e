"""The label-free shift alarm (selseg.evaluation.shift_alarm): conformal p-values against an
independent count, their uniformity under exchangeability, the false-alarm rate on in-domain
streams and the delay after a shift, by simulation."""

import numpy as np
import pytest
from scipy.stats import kstest

from selseg.evaluation.shift_alarm import ShiftAlarm, conformal_p_value, first_alarm, run_stream


def test_the_conformal_p_value_counts_the_calibration_statistics_at_least_as_large():
    calibration = np.sort(np.array([0.1, 0.2, 0.2, 0.5, 0.9]))
    for s, u in [(0.2, 0.0), (0.2, 1.0), (0.3, 0.5), (0.95, 0.5), (0.0, 0.25)]:
        greater, equal = (calibration > s).sum(), (calibration == s).sum()
        assert conformal_p_value(calibration, s, u) == pytest.approx((greater + u * (equal + 1)) / 6)


def test_p_values_of_exchangeable_frames_are_uniform():
    rng = np.random.default_rng(0)
    p = [conformal_p_value(np.sort(rng.gamma(2.0, size=40)), rng.gamma(2.0), rng.random()) for _ in range(4000)]
    assert kstest(p, "uniform").pvalue > 0.001


def test_in_domain_streams_alarm_at_most_about_once_per_threshold_frames():
    rng = np.random.default_rng(1)
    alarms = frames = 0
    for _ in range(10):  # ten calibration sets of 300 frames, each watching 5000 in-domain frames
        calibration = rng.normal(size=300)
        steps = run_stream(calibration, rng.normal(size=5000), threshold=1000.0, seed=int(rng.integers(1 << 30)))
        alarms += sum(s.alarm for s in steps)
        frames += len(steps)
    assert alarms / frames <= 2 / 1000  # the mean frames to a false alarm is at least A = 1000 (2x margin)


@pytest.mark.parametrize("shift, median_delay, max_delay", [(1.5, 15, 50), (3.0, 5, 10)])
def test_a_shifted_stream_alarms_within_frames_of_the_switch(shift, median_delay, max_delay):
    """A shift of the statistic by 3 standard deviations alarms within 10 frames every time; by
    1.5, within 15 frames in the median (epsilon 0.1, A 1000)."""
    rng = np.random.default_rng(2)
    delays = []
    for _ in range(50):
        calibration = rng.normal(size=300)
        stream = np.concatenate([rng.normal(size=100), rng.normal(loc=shift, size=50)])
        steps = run_stream(calibration, stream, seed=int(rng.integers(1 << 30)))
        start = first_alarm(steps)
        if start is not None and start < 100:
            continue  # a false alarm before the switch: counted by the in-domain test
        switch = first_alarm(steps, after=100)
        delays.append(50 if switch is None else switch - 100)
    assert len(delays) >= 45 and np.median(delays) <= median_delay and max(delays) <= max_delay


def test_bad_alarm_settings():
    with pytest.raises(ValueError):
        ShiftAlarm(np.array([]))
    with pytest.raises(ValueError):
        ShiftAlarm(np.array([1.0]), epsilon=1.0)
    with pytest.raises(ValueError):
        ShiftAlarm(np.array([1.0]), threshold=0.5)
