"""A guaranteed error rate on accepted pixels: thresholds of a rejection score certified from
labelled calibration frames, with frames as the exchangeable units (the pixels of one frame
are not independent).

The risk. At threshold ``t`` a frame accepts its labelled pixels whose score is below ``t``;
its loss ``r_i(t)`` is the error rate among them (1 - pixel accuracy of the accepted pixels;
0 when it accepts none). The risk ``R(t) = E[r_i(t)]`` is the expected error rate of a new
frame's accepted pixels. The per-class form takes, for each class c, the error rate among the
accepted pixels labelled c over the frames that accept some (``R_c(t)``), and its worst class.

Two ways to choose ``t``:

* **Learn then Test** (Angelopoulos, Bates, Candes, Jordan, Lei, 2021): for each threshold of
  a fixed grid, a Hoeffding-Bentkus p-value of the null ``R(t) > alpha`` from the calibration
  frames' losses (valid for any losses in [0, 1]); **fixed-sequence testing** from the strictest
  threshold upwards, stopping at the first null not rejected at level ``delta``, controls the
  family-wise error: with probability at least ``1 - delta`` over the draw of the calibration
  frames, every certified threshold has ``R(t) <= alpha``. The largest certified one is
  returned. The per-class form tests, per threshold, every class's null and rejects when all
  are rejected (an intersection-union test: ``p = max_c p_c``, no correction needed).
* **Conformal risk control** (Angelopoulos, Bates, Fisch, Lei, Schuster, 2022), for the
  expected error: with ``L_i(t) = max_{t' <= t} r_i(t')`` (non-decreasing in t, in [0, 1]) the
  largest t with ``n / (n + 1) * mean_i L_i(t) + 1 / (n + 1) <= alpha`` has
  ``E[L_{n+1}(t)] <= alpha`` over calibration and test frame together, hence ``E[r] <= alpha``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.stats import binom

METHODS = ("ltt", "ltt-wsr", "crc")
BOUNDS = ("hb", "wsr")  # Learn then Test's p-value: Hoeffding-Bentkus, or Waudby-Smith-Ramdas betting
# the betting p-value's largest bet, as a fraction of the largest that keeps the capital
# nonnegative (1 / (1 - alpha)). Waudby-Smith and Ramdas suggest 0.5 or 0.75; 0.9 kept the most
# coverage with no violation on CamVid val's and IDD Lite zoo-val's splits (0.5 / 0.75 / 0.9
# compared on validation frames only: docs/evaluation.md, "Certified risk"). Any fraction below
# 1 is valid.
WSR_BET_FRACTION = 0.9


class RiskNotCertifiable(ValueError):
    """No threshold of the grid can be certified at the asked risk; ``smallest_alpha`` is the
    smallest risk that could be (None: none below 1)."""

    def __init__(self, message: str, smallest_alpha: float | None) -> None:
        super().__init__(message)
        self.smallest_alpha = smallest_alpha


@dataclass
class FrameCounts:
    """Per calibration frame i and threshold j of ``thresholds`` (increasing): ``accepted[i, j]``
    labelled pixels with score < thresholds[j], ``wrong[i, j]`` of them misclassified; per true
    class too (``accepted_class`` / ``wrong_class`` [n, m, K])."""

    thresholds: np.ndarray  # [m]
    accepted: np.ndarray  # [n, m]
    wrong: np.ndarray  # [n, m]
    accepted_class: np.ndarray  # [n, m, K]
    wrong_class: np.ndarray  # [n, m, K]

    @classmethod
    def from_coverage_cells(cls, cells: np.ndarray) -> "FrameCounts":
        """From :class:`~selseg.evaluation.streaming.PerImageSummaries`'s per-image coverage
        cells [n, B, 3, K] (correct, predicted, labelled pixels of each class per bin of
        sqrt(score)): threshold j is the upper edge of bin j, ``((j + 1) / B) ** 2``."""
        cells = np.asarray(cells, dtype=np.int64)
        cumulative = np.cumsum(cells, axis=1)
        correct, labelled = cumulative[:, :, 0], cumulative[:, :, 2]  # [n, B, K]
        bins = cells.shape[1]
        thresholds = ((np.arange(bins) + 1) / bins) ** 2
        return cls(thresholds, labelled.sum(-1), (labelled - correct).sum(-1), labelled, labelled - correct)

    @property
    def frames(self) -> int:
        return self.accepted.shape[0]

    def losses(self) -> np.ndarray:
        """[n, m] each frame's error rate among its accepted pixels (0 where it accepts none)."""
        return np.divide(self.wrong, self.accepted, out=np.zeros(self.accepted.shape), where=self.accepted > 0)

    def class_losses(self) -> np.ndarray:
        """[n, m, K] per class, NaN where the frame accepts no pixel labelled with the class."""
        out = np.full(self.accepted_class.shape, np.nan)
        np.divide(self.wrong_class, self.accepted_class, out=out, where=self.accepted_class > 0)
        return out

    def coverage(self) -> np.ndarray:
        """[m] the share of all labelled pixels accepted at each threshold (pooled)."""
        total = self.accepted[:, -1].sum()
        return self.accepted.sum(0) / total if total else np.zeros(self.accepted.shape[1])

    def subset(self, frames: np.ndarray) -> "FrameCounts":
        return FrameCounts(self.thresholds, self.accepted[frames], self.wrong[frames],
                           self.accepted_class[frames], self.wrong_class[frames])


def hoeffding_bentkus_p_value(mean_loss: float, n: int, alpha: float) -> float:
    """The Hoeffding-Bentkus p-value of the null ``E[loss] > alpha`` (losses in [0, 1]) from the
    mean of n independent losses (Bates et al. 2021, Prop. 3.4 / LTT eq. 7):
    ``min(exp(-n h(min(mean, alpha), alpha)), e * P(Binomial(n, alpha) <= ceil(n * mean)))``
    with ``h(a, b) = a log(a / b) + (1 - a) log((1 - a) / (1 - b))``."""
    if n <= 0:
        return 1.0
    a = min(mean_loss, alpha)

    def h(a: float, b: float) -> float:
        first = 0.0 if a <= 0 else a * math.log(a / b)
        second = 0.0 if a >= 1 else (1 - a) * math.log((1 - a) / (1 - b))
        return first + second

    hoeffding = math.exp(-n * h(a, alpha))
    bentkus = math.e * float(binom.cdf(math.ceil(n * mean_loss - 1e-12), n, alpha))
    return min(1.0, hoeffding, bentkus)


def wsr_p_value(losses: np.ndarray, alpha: float, delta: float, bet_fraction: float | None = None) -> float:
    """The Waudby-Smith-Ramdas betting p-value of the null ``E[loss] >= alpha`` (losses in [0, 1],
    taken in the given order): the capital ``K_t = prod_{i <= t} (1 + lambda_i (alpha - loss_i))``
    of bets against the null, each ``lambda_i`` from the frames before it only (predictable: the
    plug-in ``sqrt(2 log(1 / delta) / (n var_{i-1}))``), is a nonnegative supermartingale under
    the null, so ``1 / max_t K_t`` is a valid p-value (Ville's inequality). Each bet is capped at
    ``bet_fraction / (1 - alpha)`` (default :data:`WSR_BET_FRACTION`): any fraction below 1 keeps
    every factor above ``1 - bet_fraction`` for any loss in [0, 1]. It adapts to the losses'
    variance, which Hoeffding-Bentkus ignores (Waudby-Smith and Ramdas 2020; LTT, Angelopoulos et
    al. 2021)."""
    c = WSR_BET_FRACTION if bet_fraction is None else bet_fraction
    if not 0 < c < 1:
        raise ValueError(f"bet_fraction {c} must lie in (0, 1): at 1 a single loss of 1 empties the capital")
    x = np.asarray(losses, dtype=np.float64)
    n = len(x)
    if n == 0:
        return 1.0
    mean_prev = np.concatenate([[0.5], np.cumsum(x)[:-1] / np.arange(1, n)]) if n > 1 else np.array([0.5])
    sq = (x - mean_prev) ** 2
    var_prev = (0.25 + np.concatenate([[0.0], np.cumsum(sq)[:-1]])) / (1 + np.arange(n))
    lam = np.minimum(np.sqrt(2 * math.log(1 / delta) / (n * var_prev)), c / (1 - alpha))
    log_capital = np.cumsum(np.log1p(lam * (alpha - x)))
    return float(min(1.0, math.exp(-max(0.0, log_capital.max()))))


@dataclass(frozen=True)
class RiskCertificate:
    """A certified threshold: reject pixels with score >= ``threshold``."""

    method: str  # "ltt", "ltt-wsr" or "crc"
    alpha: float
    delta: float | None  # LTT's; None for CRC (a bound in expectation)
    per_class: bool
    threshold: float
    frames: int
    coverage: float  # of the calibration frames' labelled pixels, at the threshold
    calibration_risk: float  # the calibration frames' mean loss at the threshold (worst class: per_class)

    def to_dict(self) -> dict:
        return {"method": self.method, "alpha": self.alpha, "delta": self.delta, "per_class": self.per_class,
                "threshold": self.threshold, "frames": self.frames, "coverage": self.coverage,
                "calibration_risk": self.calibration_risk}

    @classmethod
    def from_dict(cls, d: dict) -> "RiskCertificate":
        return cls(**{k: d[k] for k in ("method", "alpha", "delta", "per_class", "threshold", "frames", "coverage",
                                        "calibration_risk")})


def ltt_p_values(counts: FrameCounts, alpha: float, per_class: bool = False, bound: str = "hb",
                 delta: float = 0.1) -> np.ndarray:
    """[m] the p-value of ``R(t_j) > alpha`` (per class: of some class's ``R_c > alpha``), by
    ``bound`` (``hb``: Hoeffding-Bentkus; ``wsr``: Waudby-Smith-Ramdas betting, tuned for ``delta``)."""
    if bound not in BOUNDS:
        raise ValueError(f"bound {bound!r} must be one of {list(BOUNDS)}")
    if bound == "wsr" and not per_class:
        losses = counts.losses()
        return np.array([wsr_p_value(losses[:, j], alpha, delta) for j in range(losses.shape[1])])
    if bound == "wsr":
        raise ValueError("the worst-class form uses the Hoeffding-Bentkus bound (bound='hb')")
    if not per_class:
        means = counts.losses().mean(0)
        return np.array([hoeffding_bentkus_p_value(float(m), counts.frames, alpha) for m in means])
    losses = counts.class_losses()  # [n, m, K]
    present = ~np.isnan(losses)
    n_c = present.sum(0)  # [m, K] frames that accept some pixel of the class
    means = np.divide(np.nansum(losses, 0), n_c, out=np.zeros(n_c.shape), where=n_c > 0)
    p = np.ones(n_c.shape)
    for j, k in zip(*np.nonzero(n_c)):
        p[j, k] = hoeffding_bentkus_p_value(float(means[j, k]), int(n_c[j, k]), alpha)
    p[n_c == 0] = 0.0  # a class no frame accepts has nothing accepted to be wrong about
    return p.max(1)


def _fixed_sequence(p_values: np.ndarray, delta: float) -> int | None:
    """The index of the last threshold certified testing from the first, stopping at the first
    p-value above ``delta``; None when the first is not rejected."""
    last = None
    for j, p in enumerate(p_values):
        if p > delta:
            break
        last = j
    return last


def _risk_at(counts: FrameCounts, j: int, per_class: bool) -> float:
    if not per_class:
        return float(counts.losses()[:, j].mean())
    losses = counts.class_losses()[:, j]  # [n, K]
    with np.errstate(invalid="ignore"):
        means = np.nanmean(np.where(np.isnan(losses).all(0, keepdims=True), 0.0, losses), axis=0)
    return float(np.nanmax(means))


def certify_ltt(counts: FrameCounts, alpha: float, delta: float, per_class: bool = False,
                bound: str = "hb", explain: bool = True) -> RiskCertificate:
    """The largest threshold certified by Learn then Test with fixed-sequence testing (see the
    module's text); :class:`RiskNotCertifiable` with the smallest certifiable alpha when none is
    (``explain=False``: without it, which saves its search where thousands of splits are tried)."""
    _check(alpha, delta)
    p = ltt_p_values(counts, alpha, per_class, bound, delta)
    j = _fixed_sequence(p, delta)
    if j is None:
        smallest = smallest_certifiable_alpha(counts, delta, per_class, bound=bound) if explain else None
        raise RiskNotCertifiable(
            f"no threshold certifies an error rate of accepted pixels <= {alpha} with probability {1 - delta} from "
            f"{counts.frames} frames (Learn then Test{', worst class' if per_class else ''})"
            + (f"; the smallest certifiable risk is {'none below 1' if smallest is None else f'{smallest:.3f}'}"
               if explain else ""), smallest)
    return RiskCertificate("ltt" if bound == "hb" else "ltt-wsr", alpha, delta, per_class, float(counts.thresholds[j]),
                           counts.frames,
                           float(counts.coverage()[j]), _risk_at(counts, j, per_class))


def smallest_certifiable_alpha(counts: FrameCounts, delta: float, per_class: bool = False,
                               step: float = 0.001, bound: str = "hb") -> float | None:
    """The smallest alpha on a grid of ``step`` for which Learn then Test certifies a threshold."""
    def certifies(k: int) -> bool:
        return _fixed_sequence(ltt_p_values(counts, k * step, per_class, bound, delta), delta) is not None

    lo, hi = 1, int(round(1 / step)) - 1
    if not certifies(hi):
        return None
    # certification is monotone in alpha (each p-value falls as alpha grows): bisect the grid
    while lo < hi:
        mid = (lo + hi) // 2
        lo, hi = (lo, mid) if certifies(mid) else (mid + 1, hi)
    return lo * step


def certify_crc(counts: FrameCounts, alpha: float, per_class: bool = False) -> RiskCertificate:
    """The largest threshold whose conformal risk bound is <= alpha (the module's text): the
    expected error rate of a new frame's accepted pixels at most alpha."""
    _check(alpha, None)
    if per_class:
        raise ValueError("conformal risk control bounds the expected error over all accepted pixels; the per-class "
                         "form is Learn then Test's")
    n = counts.frames
    envelope = np.maximum.accumulate(counts.losses(), axis=1)  # [n, m], non-decreasing in t
    bound = n / (n + 1) * envelope.mean(0) + 1 / (n + 1)
    ok = np.nonzero(bound <= alpha)[0]
    if ok.size == 0:
        smallest = float(bound.min())
        raise RiskNotCertifiable(
            f"no threshold bounds the expected error of accepted pixels by {alpha} from {n} frames (conformal risk "
            f"control; its bound is at least 1/(n+1) = {1 / (n + 1):.4f}); the smallest bound reached is "
            f"{smallest:.3f}", smallest)
    # the bound is non-decreasing in t: the accepted thresholds are a prefix of the grid
    j = int(ok[-1])
    return RiskCertificate("crc", alpha, None, False, float(counts.thresholds[j]), n, float(counts.coverage()[j]),
                           float(envelope[:, j].mean()))


def certify(counts: FrameCounts, alpha: float, delta: float | None = None, method: str = "ltt",
            per_class: bool = False, explain: bool = True) -> RiskCertificate:
    """``method``: ``ltt`` (Hoeffding-Bentkus p-values), ``ltt-wsr`` (Waudby-Smith-Ramdas
    betting p-values) or ``crc``."""
    if method not in METHODS:
        raise ValueError(f"method {method!r} must be one of {list(METHODS)}")
    if method in ("ltt", "ltt-wsr"):
        if delta is None:
            raise ValueError("Learn then Test needs delta (the probability the guarantee may fail)")
        return certify_ltt(counts, alpha, delta, per_class, bound="hb" if method == "ltt" else "wsr", explain=explain)
    return certify_crc(counts, alpha, per_class)


def _check(alpha: float, delta: float | None) -> None:
    if not 0 < alpha < 1:
        raise ValueError(f"alpha {alpha} must be in (0, 1)")
    if delta is not None and not 0 < delta < 1:
        raise ValueError(f"delta {delta} must be in (0, 1)")


def certify_evaluator(ev, risks: tuple[float, ...], delta: float, method: str = "ltt",
                      per_class: bool = False) -> dict[str, list[dict]]:
    """Per scorer of a filled :class:`~selseg.evaluation.evaluate.Evaluator` kept with its
    per-image summaries: for each alpha of ``risks`` the certificate's dict, or a record of why
    there is none (``certified: false`` with the smallest certifiable risk)."""
    if ev.per_image is None:
        raise ValueError("certifying a risk needs the evaluator's per-image summaries (per_image=True)")
    out: dict[str, list[dict]] = {}
    for name, cells in ev.per_image.coverage.items():
        if not cells:
            continue
        counts = FrameCounts.from_coverage_cells(np.stack([c.numpy() for c in cells]))
        entries = []
        for alpha in risks:
            try:
                entries.append(certify(counts, alpha, None if method == "crc" else delta, method, per_class).to_dict())
            except RiskNotCertifiable as err:
                entries.append({"alpha": alpha, "delta": None if method == "crc" else delta, "method": method,
                                "per_class": per_class, "frames": counts.frames, "certified": False,
                                "smallest_alpha": err.smallest_alpha, "why": str(err)})
        out[name] = entries
    return out


def frame_statistics(ev) -> dict[str, list[float]]:
    """Per scorer, the calibration frames' mean scores over all their pixels (sorted): what
    :class:`~selseg.evaluation.shift_alarm.ShiftAlarm` compares a deployed frame's with."""
    return {name: sorted(round(v, 7) for v in means) for name, means in ev.per_image.frame_means.items() if means}
