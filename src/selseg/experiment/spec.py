"""The experiment file: which methods (rows) to train, on which test sets to evaluate them,
and how the summary ranks them. Read and checked before anything runs."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Optional

from omegaconf import OmegaConf
from omegaconf.errors import OmegaConfBaseException

from selseg.api.network import check_tta
from selseg.config import ConfigError, load_config, read_yaml_mapping
from selseg.errors import ArgumentError
from selseg.conventions import COMPONENT_SIZES, DEFAULT_SCORER, IGNORE_INDEX, OOD_LABEL
from selseg.data.errors import DatasetError
from selseg.data.labelled import PARTS
from selseg.data.object_sources import CocoSource, ShapeSource
from selseg.output_names import check_name
from selseg.evaluation.classwise import CLASSWISE_BASES, is_classwise
from selseg.evaluation.scores import ENSEMBLE_SCORERS, SCORERS


@dataclass
class ShiftSpec:
    """``make-shifted-testset`` on another test set: corruptions (names, families or ``all``),
    severities, (corruption, severity) pairs per frame (null: every pair), seed. Frames are
    corrupted at the schedule's evaluation size."""

    corruptions: list[str] = field(default_factory=lambda: ["all"])
    severities: list[int] = field(default_factory=lambda: [1, 2, 3, 4, 5])
    copies: Optional[int] = 4
    seed: int = 0


@dataclass
class HardestSpec:
    """``select-hardest`` on another test set: the ``count`` frames that ``row``'s run of
    ``seed`` (under the schedule being run) segments worst ``by`` mIoU or pixel accuracy: the
    paper's protocol (WildDash's 1000 hardest for the baseline)."""

    row: str = "???"
    count: int = "???"  # type: ignore[assignment]
    seed: int = 0
    by: str = "miou"
    label_map: Optional[str] = None  # the row's network scored through this class map (another domain's labels)


@dataclass
class DatasetSpec:
    """Another labelled dataset than ``in_dist`` to build a test set from (a second domain)."""

    format: str = "???"
    root: str = "???"
    class_table: Optional[str] = None  # null: the format's own


@dataclass
class TestSetSpec:
    """A labelled OoD folder: given (``images`` + ``labels``); built by ``make-ood-testset``
    from the in-distribution ``split`` (or that of another ``dataset``, and only its fixed
    ``part``: val or test) and one object source, or none (``objects: [0, 0]``: the frames and
    labels alone); or derived from another test set (``source``) by a ``shift`` or a
    ``hardest`` selection, keeping its OoD and ignore ids."""

    images: Optional[str] = None
    labels: Optional[str] = None
    split: Optional[str] = None
    dataset: Optional[DatasetSpec] = None
    part: Optional[str] = None
    coco: Optional[CocoSource] = None
    shapes: Optional[ShapeSource] = None
    source: Optional[str] = None  # another test set's name
    shift: Optional[ShiftSpec] = None
    hardest: Optional[HardestSpec] = None
    seed: int = 0
    objects: tuple[int, int] = (1, 2)
    height: tuple[float, float] = (0.15, 0.4)
    in_dist_pastes: float = 0.0  # share of pastes cut from other in-distribution frames (seam control)
    feather: float = 0.0  # soft-edged pastes: Gaussian sigma (pixels) of the objects' opacity
    ood_id: int = OOD_LABEL
    ignore_id: int = IGNORE_INDEX


@dataclass
class TaskSpec:
    test: str = "???"  # a test set name
    calibrate: str = "???"  # the validation set its operating points come from
    kind: str = "ood"  # ood (OoD detection) | coverage (mIoU vs coverage on clean frames)
    group_by: Optional[str] = None  # also per group of the test set's frames (e.g. family of a shifted set)
    # a class map SOURCE:TARGET: the networks are scored in the target table of test sets labelled in it
    label_map: Optional[str] = None


@dataclass
class TTASpec:
    """Test-time augmentation's views (selseg.model.ensemble.TestTimeAugmentation)."""
    flip: bool = False  # the mirrored frame too
    scales: list[float] = field(default_factory=lambda: [1.0])  # the frame resized by each factor


@dataclass
class RowSpec:
    name: str = "???"
    config: Optional[str] = None  # a training config; or
    scores_of: Optional[str] = None  # another row's runs (a trained or an ensemble row's), scored differently
    # another (trained) row's runs of ``seeds`` (two or more) as one network: their ensemble (mean
    # probabilities; selseg.model.ensemble), evaluated in OUT/ROW/ensemble, never trained
    ensemble_of: Optional[str] = None
    # another (trained) row's runs of ``seeds``, each run with test-time augmentation (``tta``),
    # evaluated in OUT/ROW/seedS, never trained
    tta_of: Optional[str] = None
    tta: Optional[TTASpec] = None  # the views of a tta_of row (or of an ensemble_of row's ensemble)
    score: str = DEFAULT_SCORER
    set: list[str] = field(default_factory=list)  # config overrides
    seeds: list[int] = field(default_factory=lambda: [0])
    group: str = "main"  # main | ablation
    # stage -> another row whose run of the same seed trained it: its weights are loaded instead of
    # training the stage again (the rows must agree on everything up to it; see training/stage_reuse.py)
    stages_of: dict[str, str] = field(default_factory=dict)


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
    except TypeError as err:  # OmegaConf: a list where the schema has a mapping, or the other way round
        wrong = [k for k, v in raw.items() if k in ("test_sets", "tasks", "schedules") and not isinstance(v, dict)
                 or k == "rows" and not isinstance(v, list)]
        raise ConfigError(f"{path}: {wrong or 'a key'} has the wrong shape: test_sets, tasks and schedules are "
                          f"mappings (name: ...), rows a list ({err})") from None
    try:
        spec: ExperimentSpec = OmegaConf.to_object(node)
    except OmegaConfBaseException as err:  # a mandatory key left out (a task without calibrate, say)
        raise ConfigError(f"{path}: {getattr(err, 'full_key', None) or 'a key'} is missing or invalid: "
                          f"{str(err).splitlines()[0]}") from None
    names = [r.name for r in spec.rows]
    if len(set(names)) != len(names) or not names:
        raise ConfigError(f"{path}: rows need unique names, got {names}")
    for what, given in (("row name", names), ("test set name", list(spec.test_sets)),
                        ("task name", list(spec.tasks)), ("experiment name", [spec.name])):
        for name in given:  # each names a folder under the experiment's out
            try:
                check_name(name, what)
            except ArgumentError as err:
                raise ConfigError(f"{path}: {err}") from None
    trained = {r.name for r in spec.rows if r.config}
    for row in spec.rows:
        if bool(row.config) + bool(row.scores_of) + bool(row.ensemble_of) + bool(row.tta_of) != 1:
            raise ConfigError(f"{path}: row {row.name!r} needs exactly one of config / scores_of / ensemble_of / tta_of")
        if row.tta_of:
            source = next((r for r in spec.rows if r.name == row.tta_of and r.config), None)
            if source is None:
                raise ConfigError(f"{path}: row {row.name!r}: tta_of {row.tta_of!r} is not a trained row")
            if set(row.seeds) - set(source.seeds) or len(set(row.seeds)) != len(row.seeds):
                raise ConfigError(f"{path}: row {row.name!r}: seeds {list(row.seeds)} must be distinct seeds of "
                                  f"{row.tta_of!r} (it trains {list(source.seeds)})")
            if row.tta is None:
                raise ConfigError(f"{path}: row {row.name!r}: tta_of needs tta (its views: flip, scales)")
            if row.set or row.stages_of:
                raise ConfigError(f"{path}: row {row.name!r} views {row.tta_of!r}'s runs: it takes no set or stages_of")
        if row.tta is not None:
            if not (row.tta_of or row.ensemble_of):
                raise ConfigError(f"{path}: row {row.name!r}: tta belongs to a tta_of or ensemble_of row (a trained "
                                  "row is trained without it; a scores_of row scores its row's evaluation)")
            try:
                check_tta(tuple(row.tta.scales), row.tta.flip)
            except ArgumentError as err:
                raise ConfigError(f"{path}: row {row.name!r}: tta: {err}") from None
        if row.ensemble_of:
            members = next((r for r in spec.rows if r.name == row.ensemble_of and r.config), None)
            if members is None:
                raise ConfigError(f"{path}: row {row.name!r}: ensemble_of {row.ensemble_of!r} is not a trained row")
            if len(set(row.seeds)) < 2 or set(row.seeds) - set(members.seeds) or len(set(row.seeds)) != len(row.seeds):
                raise ConfigError(f"{path}: row {row.name!r}: seeds {list(row.seeds)} must be two or more distinct seeds "
                                  f"of {row.ensemble_of!r} (it trains {list(members.seeds)}): the ensemble's members")
            if row.set or row.stages_of:
                raise ConfigError(f"{path}: row {row.name!r} is an ensemble of {row.ensemble_of!r}'s runs: it takes no "
                                  "set or stages_of")
        ensembles = {r.name for r in spec.rows if r.ensemble_of or r.tta_of}  # several views of a frame
        if row.scores_of and row.scores_of not in trained | ensembles:
            raise ConfigError(f"{path}: row {row.name!r}: scores_of {row.scores_of!r} is not a trained, ensemble or "
                              "tta row")
        if row.scores_of and (row.set or row.seeds != [0]):
            raise ConfigError(f"{path}: row {row.name!r} reuses {row.scores_of!r}'s runs: it takes no set or seeds")
        for stage, other in row.stages_of.items():
            source = next((r for r in spec.rows if r.name == other and r.config), None)
            if source is None or other == row.name:
                raise ConfigError(f"{path}: row {row.name!r}: stages_of.{stage} names {other!r}, not another trained row")
            if set(row.seeds) - set(source.seeds):
                raise ConfigError(f"{path}: row {row.name!r} takes {stage} from {other!r}, which has no seeds "
                                  f"{sorted(set(row.seeds) - set(source.seeds))}")
        known = {**SCORERS, **(ENSEMBLE_SCORERS if row.name in ensembles or row.scores_of in ensembles else {})}
        if row.score not in known and not is_classwise(row.score):
            raise ConfigError(f"{path}: row {row.name!r}: score {row.score!r} is not one of {sorted(known)} or "
                              f"NAME_classwise for NAME in {list(CLASSWISE_BASES)}")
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
        given, built, derived = ts.images is not None and ts.labels is not None, ts.split is not None, ts.source is not None
        no_objects = list(ts.objects) == [0, 0] and ts.coco is None and ts.shapes is None
        if (given + built + derived != 1 or (built and (ts.coco is None) == (ts.shapes is None) and not no_objects)
                or (derived and (ts.shift is None) == (ts.hardest is None))):
            raise ConfigError(f"{path}: test set {name!r} needs images + labels, split + one of coco / shapes (or "
                              "objects: [0, 0], the frames alone), or source + one of shift / hardest")
        if (ts.dataset is not None or ts.part is not None) and not built:
            raise ConfigError(f"{path}: test set {name!r}: dataset and part go with split (a set built from frames)")
        if ts.part is not None and ts.part not in PARTS:
            raise ConfigError(f"{path}: test set {name!r}: part {ts.part!r} must be one of {list(PARTS)}")
        if ts.dataset is not None:
            from selseg.data.formats import format_class_table

            try:
                format_class_table(ts.dataset.format, ts.dataset.class_table)
            except DatasetError as err:
                raise ConfigError(f"{path}: test set {name!r}: {err}") from None
        if derived and ts.source not in spec.test_sets:
            raise ConfigError(f"{path}: test set {name!r}: source {ts.source!r} is not in test_sets")
        if not 0 <= ts.in_dist_pastes <= 1 or not ts.feather >= 0 or (ts.feather > 0 and ts.in_dist_pastes > 0):
            raise ConfigError(f"{path}: test set {name!r}: in_dist_pastes must be in [0, 1] and feather >= 0, "
                              f"not both set (got {ts.in_dist_pastes}, {ts.feather})")
        if ts.shift is not None:
            from selseg.evaluation.corruptions import SEVERITIES, resolve_corruptions

            try:
                resolve_corruptions(ts.shift.corruptions)
            except ValueError as err:
                raise ConfigError(f"{path}: test set {name!r}: {err}") from None
            if not ts.shift.severities or any(s not in SEVERITIES for s in ts.shift.severities):
                raise ConfigError(f"{path}: test set {name!r}: severities {ts.shift.severities} must be of {list(SEVERITIES)}")
        if ts.hardest is not None:
            if ts.hardest.row not in trained:
                raise ConfigError(f"{path}: test set {name!r}: hardest.row {ts.hardest.row!r} is not a trained row")
            row = next(r for r in spec.rows if r.name == ts.hardest.row)
            if ts.hardest.seed not in row.seeds:
                raise ConfigError(f"{path}: test set {name!r}: row {row.name!r} has no seed {ts.hardest.seed}")
            if ts.hardest.by not in ("miou", "pixel_accuracy") or ts.hardest.count < 1:
                raise ConfigError(f"{path}: test set {name!r}: hardest needs count >= 1 and by miou | pixel_accuracy")
    _inherit_ids(spec, path)
    for name, task in spec.tasks.items():
        _check_label_map(spec, path, f"task {name!r}", task.label_map, (task.test, task.calibrate))
    for name, ts in spec.test_sets.items():
        if ts.hardest is not None:
            _check_label_map(spec, path, f"test set {name!r}: hardest", ts.hardest.label_map, (ts.source,))
    for name, task in spec.tasks.items():
        if task.group_by is None:
            continue
        chain, ts = [], spec.test_sets[task.test]
        while ts is not None:
            chain.append(ts)
            ts = spec.test_sets[ts.source] if ts.source is not None else None
        if task.group_by not in ("family", "corruption", "severity") or not any(t.shift is not None for t in chain):
            raise ConfigError(f"{path}: task {name!r}: group_by {task.group_by!r} needs a shifted test set and one of "
                              "family, corruption, severity")
    return spec


def labelled_table(spec: ExperimentSpec, name: str) -> str:
    """The class table test set ``name`` is labelled in: its dataset's, or the in-distribution
    one (a derived set: its source's)."""
    ts = spec.test_sets[name]
    while ts.source is not None:
        ts = spec.test_sets[ts.source]
    if ts.dataset is not None:
        from selseg.data.formats import format_class_table

        return format_class_table(ts.dataset.format, ts.dataset.class_table).name
    if ts.images is not None:
        return "unknown"  # a given folder: the evaluation checks its manifest, when it has one
    return _in_dist_table(spec)


def _check_label_map(spec: ExperimentSpec, path: Path, what: str, label_map: str | None, sets: tuple[str, ...]) -> None:
    """A class map that exists and leads to the class table of the test sets it scores; a test
    set of another domain's table scored without one is refused as well."""
    from selseg.data.class_map import get_class_map
    from selseg.data.class_table import get_class_table, same_classes

    tables = {labelled_table(spec, s) for s in sets} - {"unknown"}
    if label_map is None:
        home = get_class_table(_in_dist_table(spec))
        foreign = sorted(t for t in tables if not same_classes(get_class_table(t), home))
        if foreign:
            raise ConfigError(f"{path}: {what}: its test sets are labelled in {foreign}, not the networks' "
                              f"{_in_dist_table(spec)!r}: give a label_map SOURCE:TARGET")
        return
    try:
        cmap = get_class_map(label_map)
    except DatasetError as err:
        raise ConfigError(f"{path}: {what}: {err}") from None
    if not same_classes(cmap.source, get_class_table(_in_dist_table(spec))):
        raise ConfigError(f"{path}: {what}: label_map {label_map} maps from {cmap.source.name!r}, the networks "
                          f"segment {_in_dist_table(spec)!r}")
    wrong = sorted(t for t in tables if not same_classes(get_class_table(t), cmap.target))
    if wrong:
        raise ConfigError(f"{path}: {what}: label_map {label_map} leads to {cmap.target.name!r}, its test sets are "
                          f"labelled in {wrong}")


def _in_dist_table(spec: ExperimentSpec) -> str:
    from selseg.data.formats import format_class_table

    return format_class_table(spec.in_dist.get("format", "segnet"), spec.in_dist.get("class_table")).name


def _inherit_ids(spec: ExperimentSpec, path: Path) -> None:
    """A derived test set labels OoD and void as its source does (its own ids are ignored)."""
    def root(name: str, seen: tuple[str, ...] = ()) -> TestSetSpec:
        if name in seen:
            raise ConfigError(f"{path}: test sets {' -> '.join((*seen, name))} derive from each other in a cycle")
        ts = spec.test_sets[name]
        return root(ts.source, (*seen, name)) if ts.source is not None else ts

    for name, ts in spec.test_sets.items():
        origin = root(name)
        ts.ood_id, ts.ignore_id = origin.ood_id, origin.ignore_id
