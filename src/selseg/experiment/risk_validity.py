"""Does a certified risk keep its promise? Random calibration / test splits of labelled frames
(issue 48): how often the test frames' error rate of accepted pixels exceeds alpha, and the
coverage kept against the oracle's (the best threshold chosen on the test frames themselves);
the same with the calibration from one domain and the test frames from another (the promise
under shift), recalibration from K frames of the new domain, and the shift alarm's delay and
false alarms on streams of frames.

Everything here works on :class:`~selseg.evaluation.risk_control.FrameCounts` and frames' mean
scores that an evaluation recorded once (``experiments/risk_validity.py``), so thousands of
splits cost seconds.
"""

from __future__ import annotations

import numpy as np
from scipy.stats import beta

from selseg.evaluation.risk_control import FrameCounts, RiskNotCertifiable, certify
from selseg.evaluation.shift_alarm import first_alarm, run_stream


def clopper_pearson(k: int, n: int, level: float = 0.95) -> tuple[float, float]:
    """The exact binomial interval of k successes in n trials."""
    a = (1 - level) / 2
    lo = 0.0 if k == 0 else float(beta.ppf(a, k, n - k + 1))
    hi = 1.0 if k == n else float(beta.ppf(1 - a, k + 1, n - k))
    return lo, hi


def frames_risk(counts: FrameCounts, j: int) -> float:
    """The frames' mean error rate of accepted pixels at threshold index j."""
    return float(counts.losses()[:, j].mean())


def oracle_coverage(counts: FrameCounts, alpha: float) -> float:
    """The largest coverage of a threshold whose risk on these frames is <= alpha (0: none)."""
    risks, coverage = counts.losses().mean(0), counts.coverage()
    ok = risks <= alpha
    return float(coverage[ok].max()) if ok.any() else 0.0


def _index(counts: FrameCounts, threshold: float) -> int:
    return int(np.searchsorted(counts.thresholds, threshold))


def one_split(calibration: FrameCounts, test: FrameCounts, alpha: float, delta: float | None,
              method: str) -> dict:
    """Certify on ``calibration``, measure on ``test``: a threshold that cannot be certified
    rejects everything (no violation, coverage 0)."""
    try:
        cert = certify(calibration, alpha, delta, method, explain=False)
    except RiskNotCertifiable:
        return {"certified": False, "violation": False, "coverage": 0.0, "risk": 0.0,
                "oracle_coverage": oracle_coverage(test, alpha)}
    j = _index(test, cert.threshold)
    risk = frames_risk(test, j)
    return {"certified": True, "violation": risk > alpha, "coverage": float(test.coverage()[j]), "risk": risk,
            "oracle_coverage": oracle_coverage(test, alpha)}


def summarise(rows: list[dict], delta: float | None) -> dict:
    n, k = len(rows), sum(r["violation"] for r in rows)
    lo, hi = clopper_pearson(k, n)
    return {"splits": n, "violations": k, "violation_rate": k / n, "violation_interval": [lo, hi],
            "holds": None if delta is None else lo <= delta,  # the rate is at most delta within its interval
            "certified_share": sum(r["certified"] for r in rows) / n,
            "coverage": float(np.mean([r["coverage"] for r in rows])),
            "oracle_coverage": float(np.mean([r["oracle_coverage"] for r in rows])),
            "mean_test_risk": float(np.mean([r["risk"] for r in rows]))}


def in_domain_splits(counts: FrameCounts, alphas, deltas, *, splits: int = 200, calibration_frames: int = 200,
                     method: str = "ltt", seed: int = 0) -> list[dict]:
    """Random divisions of one domain's frames into ``calibration_frames`` to certify on and the
    rest to test on, for every alpha and delta (CRC: delta is None)."""
    if not 0 < calibration_frames < counts.frames:
        raise ValueError(f"calibration_frames {calibration_frames} must leave test frames of the {counts.frames}")
    rng = np.random.default_rng(seed)
    orders = [rng.permutation(counts.frames) for _ in range(splits)]
    out = []
    for alpha in alphas:
        for delta in ([None] if method == "crc" else deltas):
            rows = [one_split(counts.subset(o[:calibration_frames]), counts.subset(o[calibration_frames:]), alpha,
                              delta, method) for o in orders]
            out.append({"alpha": alpha, "delta": delta, "method": method, **summarise(rows, delta)})
    return out


def shifted_splits(calibration_pool: FrameCounts, shifted: FrameCounts, alphas, deltas, *, splits: int = 200,
                   calibration_frames: int = 200, recalibration: tuple[int, ...] = (), method: str = "ltt",
                   seed: int = 0) -> list[dict]:
    """Certify on ``calibration_frames`` drawn from one domain, test on all of ``shifted``
    (``recalibrate: 0``); and certify on K frames drawn from ``shifted`` itself, test on its
    other frames (``recalibrate: K``)."""
    rng = np.random.default_rng(seed)
    out = []
    for alpha in alphas:
        for delta in ([None] if method == "crc" else deltas):
            rows = [one_split(calibration_pool.subset(rng.permutation(calibration_pool.frames)[:calibration_frames]),
                              shifted, alpha, delta, method) for _ in range(splits)]
            out.append({"alpha": alpha, "delta": delta, "method": method, "recalibrate": 0, **summarise(rows, delta)})
            for k in recalibration:
                if not 0 < k < shifted.frames:
                    continue
                orders = [rng.permutation(shifted.frames) for _ in range(splits)]
                rows = [one_split(shifted.subset(o[:k]), shifted.subset(o[k:]), alpha, delta, method) for o in orders]
                out.append({"alpha": alpha, "delta": delta, "method": method, "recalibrate": k,
                            **summarise(rows, delta)})
    return out


def alarm_streams(calibration: np.ndarray, in_domain: np.ndarray, shifted: np.ndarray, *, runs: int = 200,
                  before: int = 50, seed: int = 0, **alarm_options) -> dict:
    """The shift alarm on streams of frame statistics: ``before`` in-domain frames then the
    shifted frames, each part in a random order (the delay: frames from the switch to the first
    alarm after it; a stream without one counts its length), and the in-domain frames alone in
    random orders (false alarms per 1000 frames)."""
    rng = np.random.default_rng(seed)
    delays, early, false_alarms, frames = [], 0, 0, 0
    before = min(before, len(in_domain))
    for _ in range(runs):
        stream = np.concatenate([rng.permutation(in_domain)[:before], rng.permutation(shifted)])
        steps = run_stream(calibration, stream, seed=int(rng.integers(1 << 31)), **alarm_options)
        if first_alarm(steps) is not None and first_alarm(steps) < before:
            early += 1
        switch = first_alarm(steps, after=before)
        delays.append(len(shifted) if switch is None else switch - before)
        quiet = run_stream(calibration, rng.permutation(in_domain), seed=int(rng.integers(1 << 31)), **alarm_options)
        false_alarms += sum(s.alarm for s in quiet)
        frames += len(quiet)
    d = np.array(delays)
    return {"runs": runs, "before": before, "median_delay": float(np.median(d)), "p90_delay": float(np.quantile(d, 0.9)),
            "within_10": float((d <= 10).mean()), "never": int((d >= len(shifted)).sum()),
            "alarm_before_switch": early, "false_alarms_per_1000": 1000 * false_alarms / frames}
