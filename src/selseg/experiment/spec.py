"""The experiment file: which methods (rows) to train, on which test sets to evaluate them,
and how the summary ranks them. Read and checked before anything runs."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Optional

from omegaconf import OmegaConf
from omegaconf.errors import OmegaConfBaseException

from selseg.config import ConfigError, load_config, read_yaml_mapping
from selseg.conventions import COMPONENT_SIZES, DEFAULT_SCORER, IGNORE_INDEX, OOD_LABEL
from selseg.data.object_sources import CocoSource, ShapeSource
from selseg.evaluation.scores import SCORERS


@dataclass
class TestSetSpec:
    """A labelled OoD folder, either given (``images`` + ``labels``) or built by
    ``make-ood-testset`` from the in-distribution ``split`` and one object source."""

    images: Optional[str] = None
    labels: Optional[str] = None
    split: Optional[str] = None
    coco: Optional[CocoSource] = None
    shapes: Optional[ShapeSource] = None
    seed: int = 0
    objects: tuple[int, int] = (1, 2)
    height: tuple[float, float] = (0.15, 0.4)
    in_dist_pastes: float = 0.0  # share of pastes cut from other in-distribution frames (seam control)
    ood_id: int = OOD_LABEL
    ignore_id: int = IGNORE_INDEX


@dataclass
class TaskSpec:
    test: str = "???"  # a test set name
    calibrate: str = "???"  # the validation set its operating points come from
    kind: str = "ood"  # ood (OoD detection) | coverage (mIoU vs coverage on clean frames)


@dataclass
class RowSpec:
    name: str = "???"
    config: Optional[str] = None  # a training config; or
    scores_of: Optional[str] = None  # another row's runs, scored differently (no training)
    score: str = DEFAULT_SCORER
    set: list[str] = field(default_factory=list)  # config overrides
    seeds: list[int] = field(default_factory=lambda: [0])
    group: str = "main"  # main | ablation


@dataclass
class ScheduleSpec:
    set: list[str] = field(default_factory=list)  # overrides for every row (a row's own set wins)
    step_factor: float = 1.0  # every stage's steps (and its validation / checkpoint intervals) times this
    resize: Optional[tuple[int, int]] = None  # evaluation size under this schedule (default: the experiment's)
    component_sizes: Optional[tuple[int, int]] = None  # SMIYC size filters under this schedule


@dataclass
class ExperimentSpec:
    name: str = "experiment"
    out: str = "runs/experiments/${name}"
    in_dist: dict[str, Any] = field(default_factory=dict)  # root, class_table (for building test sets)
    resize: Optional[tuple[int, int]] = None  # evaluation size (H, W)
    bootstrap: int = 0  # resamples for the 95% intervals
    # SegmentMeIfYouCan size filters (predicted, ground truth) in pixels at the evaluation size
    component_sizes: tuple[int, int] = COMPONENT_SIZES
    test_sets: dict[str, TestSetSpec] = field(default_factory=dict)
    tasks: dict[str, TaskSpec] = field(default_factory=dict)
    schedules: dict[str, ScheduleSpec] = field(default_factory=dict)
    rows: list[RowSpec] = field(default_factory=list)


def load_experiment(path: str | Path) -> ExperimentSpec:
    """The experiment file, merged onto the schema and checked (rows' configs load, names are
    unique, references resolve, scores exist)."""
    path = Path(path)
    raw = read_yaml_mapping(path, "experiment file")
    try:
        node = OmegaConf.merge(OmegaConf.structured(ExperimentSpec), raw)
    except OmegaConfBaseException as err:
        raise ConfigError(f"{path}: invalid experiment key {getattr(err, 'full_key', None)!r}: "
                          f"{str(err).splitlines()[0]}") from None
    spec: ExperimentSpec = OmegaConf.to_object(node)
    names = [r.name for r in spec.rows]
    if len(set(names)) != len(names) or not names:
        raise ConfigError(f"{path}: rows need unique names, got {names}")
    trained = {r.name for r in spec.rows if r.config}
    for row in spec.rows:
        if bool(row.config) == bool(row.scores_of):
            raise ConfigError(f"{path}: row {row.name!r} needs exactly one of config / scores_of")
        if row.scores_of and row.scores_of not in trained:
            raise ConfigError(f"{path}: row {row.name!r}: scores_of {row.scores_of!r} is not a trained row")
        if row.scores_of and (row.set or row.seeds != [0]):
            raise ConfigError(f"{path}: row {row.name!r} reuses {row.scores_of!r}'s runs: it takes no set or seeds")
        if row.score not in SCORERS:
            raise ConfigError(f"{path}: row {row.name!r}: score {row.score!r} is not one of {sorted(SCORERS)}")
        if row.config:
            cfg = load_config(row.config, list(row.set))  # fails now, naming the key, not after hours
            for ts_name, ts in spec.test_sets.items():
                if ts.shapes is None or Path(ts.shapes.root).resolve() != Path(cfg.data.ood.root).resolve():
                    continue
                if (cfg.data.ood.part != "none" and (ts.shapes.part == cfg.data.ood.part or "all" in (ts.shapes.part, cfg.data.ood.part)
                                                     or ts.shapes.holdout_fraction != cfg.data.ood.holdout_fraction)):
                    raise ConfigError(f"{path}: test set {ts_name!r} cuts from the {ts.shapes.part!r} part "
                                      f"(holdout_fraction {ts.shapes.holdout_fraction}) of {ts.shapes.root}, which row "
                                      f"{row.name!r} may train on (part {cfg.data.ood.part!r}, holdout_fraction "
                                      f"{cfg.data.ood.holdout_fraction})")
    for name, task in spec.tasks.items():
        for ref in (task.test, task.calibrate):
            if ref not in spec.test_sets:
                raise ConfigError(f"{path}: task {name!r} names test set {ref!r}, not in test_sets")
        if task.kind not in ("ood", "coverage"):
            raise ConfigError(f"{path}: task {name!r}: kind must be 'ood' or 'coverage'")
    for name, ts in spec.test_sets.items():
        given, built = ts.images is not None and ts.labels is not None, ts.split is not None
        if given == built or (built and (ts.coco is None) == (ts.shapes is None)):
            raise ConfigError(f"{path}: test set {name!r} needs images + labels, or split + one of coco / shapes")
    return spec
