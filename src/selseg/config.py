"""The experiment configuration: a typed schema, YAML files, ``key=value`` overrides.

A YAML file may name a parent with ``_base_: relative/path.yaml`` (or a list of them, merged
in order, e.g. a method file and a shared augmentation fragment); the file's keys override
its parents'. Unknown keys, values of the wrong type, numbers out of their range (see
:func:`validate`) and malformed ``--set`` values are one-line ConfigErrors that name the key
and the file or override, raised before a run folder is claimed.
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any, Optional

import yaml
from omegaconf import DictConfig, OmegaConf
from omegaconf.errors import OmegaConfBaseException

from selseg.evaluation.corruptions import HELD_OUT
from selseg.config_checks import first_line, show_value, validate
from selseg.errors import ConfigError  # noqa: F401  (raised here; imported from here by callers)


def packaged_config(name: str) -> Path:
    """A config that ships inside the package (``demo``), as a file path."""
    path = Path(__file__).parent / "configs" / f"{name}.yaml"
    if not path.is_file():
        known = sorted(p.stem for p in path.parent.glob("*.yaml"))
        raise ConfigError(f"no packaged config {name!r}; packaged: {known}")
    return path


@dataclass
class InDistDataConfig:
    # segnet ({split}/ + {split}annot/, CamVid) | cityscapes | bdd100k | wilddash | idd_lite | idd: data/formats.py
    format: str = "segnet"
    root: str = "???"
    class_table: Optional[str] = None  # null: the format's own (camvid, cityscapes, cityscapes_train_ids)
    train_split: str = "train"
    val_split: Optional[str] = "val"  # null: no validation during training (a few labelled frames, no split to spare)
    test_split: str = "test"
    weight: float = 1.0  # share of the training samples drawn from this dataset when mixed (data.extra_in_dist)
    resize: Optional[tuple[int, int]] = None  # (H, W) for this dataset's frames; null: data.resize
    # a file of the frames of train_split to train on (a labelling queue's CSV / JSON, or one per
    # line: the end of an image path or a frame name; selseg.data.frame_list); null: all of them
    train_frames: Optional[str] = None
    # a fixed part of train_split to train on (selseg.data.labelled.DIVISIONS: zoo-train keeps IDD
    # Lite's zoo-val / zoo-test sequences out of training); null: the whole split
    train_part: Optional[str] = None
    # an extra dataset labelled in a coarser table (data.extra_in_dist only): SOURCE:TARGET with
    # SOURCE data.in_dist's table and TARGET this dataset's; its pixels train the network's
    # classes through their groups (the probabilities of a group's classes summed:
    # selseg.data.coarse_labels); null: labelled in data.in_dist's classes
    label_map: Optional[str] = None
    # this dataset's void pixels are OoD pixels; null: data.void_is_ood
    void_is_ood: Optional[bool] = None


@dataclass
class OoDDataConfig:
    root: str = "???"
    # the part trained on: all | train | holdout (fixed CRC32 rule, see data/image_folder.py) |
    # none (no OoD images in training: the segmentation-only baseline; the held-out part
    # still serves the report's pasted-OoD test)
    part: str = "train"
    holdout_fraction: float = 0.2
    scale: tuple[float, float] = (0.25, 1.0)  # random-resized-crop area range of OoD images


@dataclass
class DataConfig:
    in_dist: InDistDataConfig = field(default_factory=InDistDataConfig)
    ood: OoDDataConfig = field(default_factory=OoDDataConfig)
    # more in-distribution training sets mixed with in_dist (e.g. BDD100K beside Cityscapes): the
    # same classes in the same order, samples drawn in proportion to their `weight`s; validation
    # and test stay on in_dist
    extra_in_dist: list[InDistDataConfig] = field(default_factory=list)
    resize: Optional[tuple[int, int]] = (180, 240)  # (H, W) every frame is resized to first
    crop_size: tuple[int, int] = (128, 128)  # (H, W) random training crop
    hflip: bool = True
    # [min, max]: each training frame is resized by a factor drawn uniformly from it, after
    # resize and before the crop (DeepLab's scale jitter; never below the crop); null: none
    random_scale: Optional[tuple[float, float]] = None
    batch_size: int = 8
    val_batch_size: int = 4
    num_workers: int = 2
    # the training frames (resized) and OoD images decoded once into RUN/frame_cache when training
    # starts, memory-mapped (selseg.data.frame_cache); false: decoded for every sample (datasets
    # too large for the run folder's disk)
    cache_frames: bool = True
    void_is_ood: bool = True  # void pixels of the in-distribution data are OoD pixels
    # SOURCE:TARGET (selseg.data.class_map): the labels are in TARGET's classes (data.in_dist's
    # table) and the network keeps SOURCE's; the segmentation loss is on its probabilities summed
    # per TARGET class (a CamVid network fine-tuned on IDD's level-1 labels); null: one table
    label_map: Optional[str] = None
    # before training: "header" opens every image's header, "full" decodes every image
    # (slow on ImageNet-sized pools), "none" skips (label maps are always read in full)
    verify_images: str = "header"


@dataclass
class AugmentationConfig:
    """The paste augmentation. The paper gives no numbers: every default here is ours."""

    name: str = "cutmix"  # none | cutmix | domainmix
    probability: float = 1.0  # chance that a sample gets pasted crops
    max_crops: int = 1  # 1 .. max_crops crops per sample
    crop_area: tuple[float, float] = (0.05, 0.3)  # crop area as a fraction of the image area
    crop_aspect: tuple[float, float] = (0.5, 2.0)  # width / height range
    # DomainMix only (CutMix is OoD-into-in-distribution, hard edges, no colour changes):
    ood_background_probability: float = 0.25  # in-distribution crops pasted into an OoD image
    same_dataset_probability: float = 0.25  # a crop from the background's own dataset
    blend_sigma: tuple[float, float] = (1.0, 3.0)  # Gaussian blend std in pixels; [0, 0] = hard paste
    match_hue_value: bool = True
    hue_value_method: str = "shift"  # shift (plain means, clipped value: the paper's words) | chroma_gamma (ours)
    jitter: tuple[float, float, float, float] = (0.2, 0.2, 0.2, 0.05)  # brightness, contrast, saturation, hue
    border_label: str = "hard"  # hard | ignore (blended border pixels get IGNORE_INDEX)
    border_band: tuple[float, float] = (0.1, 0.9)  # alpha range of the "border" for border_label=ignore


@dataclass
class ModelConfig:
    # a timm name; resnet18 is the paper's, tf_efficientnet_lite0/1/2 have offline ImageNet
    # weights (`selseg weights` lists them)
    backbone: str = "resnet18"
    pretrained: bool = False
    output_stride: int = 8  # 8 (the paper's) or 16
    # deeplabv3 (ASPP on the deep features: the paper's) | deeplabv3plus (ASPP, then a skip
    # from the encoder's stride-4 features: detail back at output stride 16)
    seg_decoder: str = "deeplabv3"
    decoder_channels: int = 256  # the ASPP's width (256: DeepLabV3's)
    # the OoD decoder at stride 4 (its deep layers joined by the encoder's stride-4 features),
    # for output stride 16; false: per vector of the deep features (the paper's)
    ood_decoder_skip: bool = False
    weights_path: Optional[str] = None
    ood_hidden: tuple[int, int, int] = (256, 256, 256)
    projection_hidden: tuple[int, int] = (256, 256)
    projection_dim: int = 64
    channels_last: bool = False  # NHWC memory format (faster convolutions on recent GPUs)
    # the network's input normalisation (part of the network); null: the backbone's own
    input_mean: Optional[tuple[float, float, float]] = None
    input_std: Optional[tuple[float, float, float]] = None
    # a selseg checkpoint whose network weights start the run (fine-tuning): the same network
    # (backbone, heads) in the network's class table; null: initialised by backbone/pretrained
    init_checkpoint: Optional[str] = None


@dataclass
class LossConfig:
    temperature: float = 0.1
    rejection_ratio: float = 0.2
    max_vectors: Optional[int] = 4096  # per batch, balanced in-dist / OoD; null = all
    implementation: str = "streamed"  # streamed (exact, memory linear in N, faster) | dense (N x N reference)
    # OoDCon over every DDP rank's vectors (max_vectors then per global batch); null: on under DDP
    gather_across_ranks: Optional[bool] = None


@dataclass
class CorruptionConfig:
    """Whole frames corrupted in a stage's training batches, after the paste (for the failure
    stage 2: selseg.augmentation.frame_corruption). Default names: ImageNet-C's validation
    corruptions, which no shifted test set uses."""

    probability: float = 0.0  # chance that a frame is corrupted; 0 = off
    names: list[str] = field(default_factory=lambda: list(HELD_OUT))
    severities: tuple[int, int] = (1, 5)  # [lo, hi], drawn uniformly


@dataclass
class StageConfig:
    trainable: list[str] = field(default_factory=lambda: ["encoder", "seg_decoder", "projection_head"])
    # term -> weight (0 = off); no default, since YAML dicts merge into (not replace) a default dict
    losses: dict[str, float] = field(default_factory=dict)
    max_steps: int = 1000
    lr: float = 1e-3
    encoder_lr_factor: float = 1.0  # the encoder's lr is lr times this (e.g. 0.1 for an ImageNet encoder)
    weight_decay: float = 1e-4
    lr_schedule: str = "poly"  # poly | constant
    val_every_n_steps: Optional[int] = None  # null: once per epoch
    checkpoint_every_n_steps: int = 100
    corruption: CorruptionConfig = field(default_factory=CorruptionConfig)
    # another run's finished checkpoint of this stage, loaded instead of training it (the runs must
    # agree on seed, model, data, augmentation, loss and every stage so far; selseg.training.stage_reuse)
    weights_from: Optional[str] = None


@dataclass
class TrainerConfig:
    accelerator: str = "auto"
    devices: Any = 1
    num_nodes: int = 1  # machines (Lightning's num_nodes; each with ``devices`` processes)
    strategy: str = "auto"
    sync_batchnorm: bool = False  # BatchNorm statistics over every rank's batch (small batches per GPU)
    precision: str = "32-true"
    log_every_n_steps: int = 10
    limit_val_batches: Any = 1.0
    deterministic: bool = False
    enable_progress_bar: bool = True
    compile: bool = False  # torch.compile the network (first steps pay the compile time)
    # where a run is, on stderr when it is not a terminal and in status.json: every N steps or M seconds
    progress_every_n_steps: int = 50
    progress_every_s: float = 60.0
    verbose: bool = False  # Lightning's model table and the dependencies' warnings


@dataclass
class EvaluationConfig:
    enabled: bool = True  # evaluate on the test split and a pasted-OoD test set after training
    pasted_ood_seed: int = 0
    num_examples: int = 4  # rows of the qualitative figure
    batch_size: int = 4


@dataclass
class ExperimentConfig:
    name: str = "experiment"
    run_dir: str = "runs/${name}"
    seed: int = 0
    data: DataConfig = field(default_factory=DataConfig)
    augmentation: AugmentationConfig = field(default_factory=AugmentationConfig)
    model: ModelConfig = field(default_factory=ModelConfig)
    loss: LossConfig = field(default_factory=LossConfig)
    trainer: TrainerConfig = field(default_factory=TrainerConfig)
    stages: dict[str, StageConfig] = field(default_factory=dict)  # run in file order
    evaluation: EvaluationConfig = field(default_factory=EvaluationConfig)


_TOP_LEVEL_KEYS = frozenset(f.name for f in fields(ExperimentConfig))


def read_yaml_mapping(path: Path, what: str = "config file") -> DictConfig:
    """A YAML file that must exist and hold a mapping; every failure a ConfigError naming it."""
    if not path.is_file():
        raise ConfigError(f"{path}: {what} not found")
    try:
        node = OmegaConf.load(path)
    except Exception as err:
        if "expansion exceeds" in str(err) and not _has_aliases(path):
            raise ConfigError(f"{path}: too large for a {what} (more YAML nodes than the {_first_number(err)} a "
                              "config may hold; selseg's configs hold a few hundred)") from None
        raise ConfigError(f"{path}: not valid YAML ({first_line(err)[:300]})") from None
    if not isinstance(node, DictConfig):
        raise ConfigError(f"{path}: a {what} must be a mapping")
    return node


def _has_aliases(path: Path) -> bool:
    """Whether the YAML file uses anchors or aliases (``&a`` / ``*a``): whether a node limit
    that it exceeds is about their expansion or about its own size."""
    try:
        with open(path, encoding="utf-8", errors="replace") as f:
            return any(isinstance(t, (yaml.AliasToken, yaml.AnchorToken)) for t in yaml.scan(f))
    except yaml.YAMLError:
        return True


def _first_number(err: BaseException) -> str:
    found = re.search(r"\d+", str(err))
    return found.group(0) if found else "limit of nodes"


def _read_yaml(path: Path, seen: tuple[Path, ...] = ()) -> DictConfig:
    path = path.resolve()
    if path in seen:
        raise ConfigError(f"{path}: _base_ cycle through {[str(p) for p in seen]}")
    node = read_yaml_mapping(path)
    unknown = [k for k in node if k != "_base_" and k not in _TOP_LEVEL_KEYS]
    if unknown and seen:  # a _base_ that is not a selseg config (the schema names the keys of one)
        raise ConfigError(f"{path}: not a selseg config (top-level key {str(unknown[0])[:40]!r}{'...' if len(str(unknown[0])) > 40 else ''} is not one of "
                          f"{sorted(_TOP_LEVEL_KEYS)}), named by the _base_ of {seen[-1]}", keys=("_base_",))
    base = node.pop("_base_", None)
    if base is None:
        return node
    bases = [base] if isinstance(base, str) else list(base) if OmegaConf.is_list(base) else None
    if bases is None or not all(isinstance(b, str) for b in bases):
        raise ConfigError(f"{path}: _base_ must be a file name or a list of them, got {show_value(base)}", keys=("_base_",))
    parents = [_read_yaml(path.parent / str(b), seen + (path,)) for b in bases]
    return OmegaConf.merge(*parents, node)


def _apply(schema: DictConfig, node: DictConfig, source: str, key: str | None = None) -> DictConfig:
    """``node`` merged over ``schema``; any failure a ConfigError naming the key (OmegaConf's,
    else ``key``: the override's) and ``source``."""
    try:
        return OmegaConf.merge(schema, node)
    # OmegaConf's errors, and the TypeError of a list merged with a mapping (``--set x.0.y=1``)
    except (OmegaConfBaseException, TypeError, ValueError, KeyError, AttributeError) as err:
        key = getattr(err, "full_key", None) or key
        shown = key if key is None or len(str(key)) <= 80 else f"{str(key)[:77]}..."
        where = f"invalid config key {shown!r}" if key else "invalid config"
        raise ConfigError(f"{source}: {where}: {first_line(err)}", keys=(key,) if key else ()) from None


def load_config(path: str | Path | None = None, overrides: list[str] = ()) -> DictConfig:
    """Schema defaults <- YAML file (with its ``_base_`` chain) <- ``key=value`` overrides."""
    cfg = OmegaConf.structured(ExperimentConfig)
    if path is not None:
        cfg = _apply(cfg, _read_yaml(Path(path)), str(path))
    return apply_overrides(cfg, overrides, str(path) if path else "config")


def _parse_override(item: str) -> tuple[str, DictConfig]:
    """``key=value`` -> (key, a config holding the YAML value at the key); one-line errors."""
    key, sep, value = item.partition("=")
    if not sep:
        raise ConfigError(f"override {item!r} is not key=value")
    try:
        return key, OmegaConf.from_dotlist([item])
    # yaml's errors (an unclosed [ or {, a stray ':', an unknown tag), OmegaConf's for the key
    except (yaml.YAMLError, OmegaConfBaseException, ValueError, TypeError) as err:
        problem = "; ".join(str(x) for x in (getattr(err, "context", None), getattr(err, "problem", None)) if x)
        raise ConfigError(f"override {item!r}: {value!r} is not a valid YAML value for {key!r} "
                          f"({problem or first_line(err)})", keys=(key,)) from None


def _concerns(override_key: str, key: str) -> bool:
    """Whether an override of ``override_key`` set ``key`` (or a key below or above it)."""
    a, b = override_key.replace("[", ".").replace("]", ""), key.replace("[", ".").replace("]", "")
    return a == b or b.startswith(a + ".") or a.startswith(b + ".")


def apply_overrides(cfg: DictConfig, overrides: list[str] = (), source: str = "config") -> DictConfig:
    """A copy of a loaded config with ``key=value`` overrides applied, validated again. A value
    an override set is blamed on that override, any other on ``source``."""
    cfg = OmegaConf.merge(cfg)  # a copy
    for item in overrides:
        key, node = _parse_override(item)
        cfg = _apply(cfg, node, f"override {item!r}", key)
    try:
        validate(cfg, source)
    except ConfigError as err:
        blamed = next((item for item in reversed(overrides)
                       if any(_concerns(item.partition("=")[0], k) for k in err.keys)), None)
        if blamed is None:
            raise
        message = str(err).removeprefix(f"{source}: ")
        raise ConfigError(f"override {blamed!r}: {message}", keys=err.keys) from None
    return cfg


def with_schema_defaults(saved: dict, source: str = "config") -> dict:
    """A resolved config written by an earlier selseg, completed with the defaults of keys
    added to the schema since (so a schema change alone does not make a run's config differ)."""
    return OmegaConf.to_container(_apply(OmegaConf.structured(ExperimentConfig), OmegaConf.create(saved), source),
                                  resolve=True)


def to_yaml(cfg: DictConfig) -> str:
    return OmegaConf.to_yaml(cfg, resolve=True)


def to_dict(cfg: DictConfig) -> dict:
    return OmegaConf.to_container(cfg, resolve=True)
