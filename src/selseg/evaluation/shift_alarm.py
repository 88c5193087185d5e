"""A label-free alarm for when a certified risk no longer holds: the frames a robot sees stop
looking like the calibration frames.

Per frame, a statistic (the frame's mean rejection score over all its pixels) is compared with
the calibration frames' by a **conformal p-value**, ``p = (#{s_i > s} + U (#{s_i = s} + 1)) /
(n + 1)`` with U uniform on [0, 1]: a large statistic (more rejection than the calibration
frames had) gives a small p. While the frames are exchangeable with the calibration frames the
p-values are uniform. They are combined over the stream by the **Shiryaev-Roberts** procedure
on the power betting function ``b(p) = epsilon p^(epsilon - 1)`` (a likelihood ratio of a
stream skewed to small p against the uniform): ``R_t = (1 + R_{t-1}) b(p_t)``, an alarm when
``R_t >= A``. Under uniform independent p-values ``R_t - t`` is a martingale, so the mean
number of frames to a false alarm is at least ``A`` (Pollak 1985; Vovk's conformal test
martingales): ``A = 1000`` means at most about one false alarm per 1000 in-domain frames.
After an alarm the procedure restarts (``R = 0``), so a stream that stays shifted keeps
alarming.

The p-values share one calibration set, so they are exchangeable rather than independent; with
a few hundred calibration frames the difference is small, and the false-alarm rate is measured
on in-domain streams rather than assumed (docs/evaluation.md, "Certified risk").
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np


def conformal_p_value(calibration: np.ndarray, statistic: float, u: float) -> float:
    """The smoothed conformal p-value of ``statistic`` against the sorted ``calibration``
    statistics (larger = more unusual), with the tie-breaking uniform ``u``."""
    n = len(calibration)
    below, up_to = np.searchsorted(calibration, statistic, side="left"), np.searchsorted(calibration, statistic,
                                                                                           side="right")
    return (n - int(up_to) + u * (int(up_to - below) + 1)) / (n + 1)


@dataclass
class ShiftAlarm:
    """``alarm.update(statistic)`` per frame -> :class:`AlarmStep`.

    Args:
        calibration: the calibration frames' statistics (their mean scores).
        threshold: A, the Shiryaev-Roberts statistic at which to alarm (the mean frames to a
            false alarm is at least A).
        epsilon: the betting function's exponent, in (0, 1): small bets hard on small p.
        seed: of the tie-breaking uniforms (a stream is scored the same way twice).
    """

    calibration: np.ndarray
    threshold: float = 1000.0
    epsilon: float = 0.1
    seed: int = 0
    statistic: float = field(default=0.0, init=False)  # R_t
    frames: int = field(default=0, init=False)
    alarms: int = field(default=0, init=False)

    def __post_init__(self) -> None:
        self.calibration = np.sort(np.asarray(self.calibration, dtype=np.float64))
        if self.calibration.size < 1:
            raise ValueError("a shift alarm needs the statistics of at least one calibration frame")
        if not 0 < self.epsilon < 1:
            raise ValueError(f"epsilon {self.epsilon} must be in (0, 1)")
        if not self.threshold > 1:
            raise ValueError(f"threshold {self.threshold} must be > 1")
        self._rng = np.random.default_rng(self.seed)

    def update(self, statistic: float) -> "AlarmStep":
        p = conformal_p_value(self.calibration, float(statistic), float(self._rng.random()))
        self.statistic = (1.0 + self.statistic) * self.epsilon * p ** (self.epsilon - 1.0)
        self.frames += 1
        alarm = self.statistic >= self.threshold
        step = AlarmStep(self.frames - 1, float(statistic), p, self.statistic, alarm)
        if alarm:
            self.alarms += 1
            self.statistic = 0.0
        return step


@dataclass(frozen=True)
class AlarmStep:
    frame: int
    statistic: float
    p_value: float
    shiryaev_roberts: float
    alarm: bool  # the guarantee no longer holds for this stream

    def to_dict(self) -> dict:
        return {"frame": self.frame, "statistic": self.statistic, "p_value": self.p_value,
                "shiryaev_roberts": self.shiryaev_roberts, "alarm": self.alarm}


def run_stream(calibration: np.ndarray, stream: np.ndarray, **options) -> list[AlarmStep]:
    """Every frame of ``stream`` through one :class:`ShiftAlarm`."""
    alarm = ShiftAlarm(calibration, **options)
    return [alarm.update(s) for s in stream]


def first_alarm(steps: list[AlarmStep], after: int = 0) -> int | None:
    """The index of the first alarm at or after frame ``after``, or None."""
    return next((s.frame for s in steps if s.alarm and s.frame >= after), None)
