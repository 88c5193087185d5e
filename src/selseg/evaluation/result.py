"""``metrics.json``: one layout for every evaluation (after training, ``selseg evaluate``, the
experiment runner), read back by :meth:`EvaluationResult.read`, which also reads the layouts
earlier versions wrote.

Layout 2 (``"layout": 2``)::

    score        the headline scorer
    seg          mIoU, pixel accuracy, per-class IoU
    scorers      {scorer: {ood, coverage, failure, calibrated}} for every scorer
    ood, coverage, failure, calibrated   the headline scorer's blocks (copies, for readers of one score)
    bootstrap    95% intervals over the images, or null
    groups       with ``group_by``: {group: {images, seg, coverage, failure}} (coverage and
                 failure keyed by scorer), e.g. per corruption family of a shifted set; or null
    manifest     what was evaluated, how, by which code

``ood`` is null for a scorer evaluated on data without OoD pixels; ``calibrated`` is null
without a calibration file.
"""

from __future__ import annotations

from selseg.errors import InputFileError
from selseg.files import read_json

import json
import math
from dataclasses import dataclass, field
from pathlib import Path

from selseg.conventions import DEFAULT_SCORER
from selseg.files import atomic_write_text

LAYOUT = 2
METRICS_FILE = "metrics.json"


class ResultFileError(ValueError):
    """A metrics or calibration file that cannot be read; the message names it."""


def format_number(x) -> str:
    """Three decimals, or "n/a" for a missing (None) or undefined (NaN) number."""
    return "n/a" if x is None or (isinstance(x, float) and math.isnan(x)) else f"{x:.3f}"


def finite(value):
    """NaN -> None, recursively, so the JSON is valid JSON."""
    if isinstance(value, float) and math.isnan(value):
        return None
    if isinstance(value, dict):
        return {k: finite(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [finite(v) for v in value]
    return value


@dataclass
class EvaluationResult:
    """The numbers of one evaluation and how they were made."""

    score: str
    seg: dict
    scorers: dict[str, dict]  # scorer -> {"ood", "coverage", "failure", "calibrated"}
    bootstrap: dict | None = None
    manifest: dict = field(default_factory=dict)
    groups: dict | None = None  # {group: {"images", "seg", "coverage": {scorer: ...}, "failure": {scorer: ...}}}

    def __post_init__(self) -> None:
        if self.score not in self.scorers:
            raise ValueError(f"headline scorer {self.score!r} is not among the evaluated {sorted(self.scorers)}")

    def block(self, scorer: str | None = None) -> dict:
        return self.scorers[scorer or self.score]

    @property
    def ood(self) -> dict | None:
        """The headline scorer's OoD metrics."""
        return self.block().get("ood")

    @property
    def coverage(self) -> dict | None:
        return self.block().get("coverage")

    @property
    def failure(self) -> dict | None:
        return self.block().get("failure")

    @property
    def calibrated(self) -> dict | None:
        return self.block().get("calibrated")

    @property
    def miou(self) -> float:
        return self.seg["miou"]

    def group(self, name: str) -> "EvaluationResult":
        """The numbers of one group of images as a result of their own (coverage and
        segmentation only; no OoD metrics, no intervals)."""
        if not self.groups or name not in self.groups:
            raise KeyError(f"no group {name!r}; the evaluation has {sorted(self.groups or {})}")
        g = self.groups[name]
        return EvaluationResult(score=self.score, seg=g["seg"],
                                scorers={s: {"ood": None, "coverage": g["coverage"].get(s),
                                             "failure": (g.get("failure") or {}).get(s), "calibrated": None}
                                         for s in self.scorers},
                                manifest={**self.manifest, "group": name, "image_count": g["images"]})

    def to_dict(self) -> dict:
        return finite({"layout": LAYOUT, "score": self.score, "ood": self.ood, "seg": self.seg,
                       "coverage": self.coverage, "failure": self.failure, "calibrated": self.calibrated,
                       "bootstrap": self.bootstrap, "scorers": self.scorers, "groups": self.groups,
                       "manifest": self.manifest})

    def write(self, folder: str | Path) -> Path:
        """Writes ``folder/metrics.json``; returns its path."""
        return atomic_write_text(Path(folder) / METRICS_FILE, json.dumps(self.to_dict(), indent=2))

    @classmethod
    def from_dict(cls, d: dict, source: str = "metrics") -> "EvaluationResult":
        """From layout 2, from the layout of ``selseg evaluate`` before it (the same blocks,
        no ``layout`` key), or from the layout the post-training report wrote before it
        (``ood`` and ``coverage`` keyed by scorer, no ``scorers``)."""
        if not isinstance(d, dict) or "seg" not in d and "scorers" not in d and "coverage" not in d:
            raise ResultFileError(f"{source}: not a selseg metrics file (no seg / scorers / coverage)")
        if "scorers" in d:
            scorers = {name: {"ood": b.get("ood"), "coverage": b.get("coverage"), "failure": b.get("failure"),
                              "calibrated": b.get("calibrated")} for name, b in d["scorers"].items()}
            score = d.get("score") or next(iter(scorers))
        else:  # the report's layout: per-scorer dicts under "ood" and "coverage"
            ood, cov = d.get("ood") or {}, d.get("coverage") or {}
            scorers = {name: {"ood": ood.get(name), "coverage": cov.get(name), "failure": None, "calibrated": None}
                       for name in dict.fromkeys([*cov, *ood])}
            score = DEFAULT_SCORER if DEFAULT_SCORER in scorers else next(iter(scorers))
        return cls(score=score, seg=d.get("seg") or {}, scorers=scorers, bootstrap=d.get("bootstrap"),
                   manifest=d.get("manifest") or {}, groups=d.get("groups"))

    @classmethod
    def read(cls, path: str | Path) -> "EvaluationResult":
        """Reads a metrics file, or ``metrics.json`` in a folder."""
        path = Path(path)
        file = path / METRICS_FILE if path.is_dir() else path
        if not file.is_file():
            raise FileNotFoundError(f"{file}: no metrics.json (train with evaluation, or run selseg evaluate)")
        try:
            data = read_json(file, "metrics file")
        except InputFileError as err:
            raise ResultFileError(str(err)) from None
        return cls.from_dict(data, str(file))

    def settings(self) -> dict:
        """What the numbers depend on besides the checkpoint: the headline scorer, the test
        images, the evaluation size, the calibration file, the test-time augmentation, the
        bootstrap resamples and, where computed, the component-metric size filters, the grouping
        of the images and the
        checksum of the image and label listing (``listing_sha256``: a rebuilt test set at the
        same path differs in it)."""
        comp = (self.ood or {}).get("components") or {}
        return {"score": self.score, "images": self.manifest.get("images"), "resize": self.manifest.get("resize"),
                "group_by": self.manifest.get("group_by"), "listing_sha256": self.manifest.get("listing_sha256"),
                "calibration": self.manifest.get("calibration"), "tta": self.manifest.get("tta"),
                "bootstrap": (self.bootstrap or {}).get("resamples"),
                "component_sizes": [comp["min_pred_size"], comp["min_gt_size"]] if "min_pred_size" in comp else None}
