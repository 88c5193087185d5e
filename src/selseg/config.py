"""The experiment configuration: a typed schema, YAML files, ``key=value`` overrides.

A YAML file may name a parent with ``_base_: relative/path.yaml`` (or a list of them, merged
in order, e.g. a method file and a shared augmentation fragment); the file's keys override
its parents'. Unknown keys and values of the wrong type are errors that name the key and the
file, raised before anything is trained.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Optional

from omegaconf import DictConfig, OmegaConf
from omegaconf.errors import OmegaConfBaseException

from selseg.losses.criterion import LOSS_TERMS
from selseg.model.segmenter import PARTS


class ConfigError(ValueError):
    """A configuration file or override is invalid; the message names the key and file."""


def packaged_config(name: str) -> Path:
    """A config that ships inside the package (``demo``), as a file path."""
    path = Path(__file__).parent / "configs" / f"{name}.yaml"
    if not path.is_file():
        known = sorted(p.stem for p in path.parent.glob("*.yaml"))
        raise ConfigError(f"no packaged config {name!r}; packaged: {known}")
    return path


@dataclass
class InDistDataConfig:
    # segnet ({split}/ + {split}annot/, CamVid) | cityscapes | bdd100k | wilddash: data/formats.py
    format: str = "segnet"
    root: str = "???"
    class_table: Optional[str] = None  # null: the format's own (camvid, cityscapes, cityscapes_train_ids)
    train_split: str = "train"
    val_split: str = "val"
    test_split: str = "test"
    weight: float = 1.0  # share of the training samples drawn from this dataset when mixed (data.extra_in_dist)
    resize: Optional[tuple[int, int]] = None  # (H, W) for this dataset's frames; null: data.resize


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
    batch_size: int = 8
    val_batch_size: int = 4
    num_workers: int = 2
    void_is_ood: bool = True  # void pixels of the in-distribution data are OoD pixels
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
    weights_path: Optional[str] = None
    ood_hidden: tuple[int, int, int] = (256, 256, 256)
    projection_hidden: tuple[int, int] = (256, 256)
    projection_dim: int = 64
    channels_last: bool = False  # NHWC memory format (faster convolutions on recent GPUs)
    # the network's input normalisation (part of the network); null: the backbone's own
    input_mean: Optional[tuple[float, float, float]] = None
    input_std: Optional[tuple[float, float, float]] = None


@dataclass
class LossConfig:
    temperature: float = 0.1
    rejection_ratio: float = 0.2
    max_vectors: Optional[int] = 4096  # per batch, balanced in-dist / OoD; null = all
    implementation: str = "streamed"  # streamed (exact, memory linear in N, faster) | dense (N x N reference)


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


@dataclass
class TrainerConfig:
    accelerator: str = "auto"
    devices: Any = 1
    strategy: str = "auto"
    precision: str = "32-true"
    log_every_n_steps: int = 10
    limit_val_batches: Any = 1.0
    deterministic: bool = False
    enable_progress_bar: bool = True
    compile: bool = False  # torch.compile the network (first steps pay the compile time)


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


def read_yaml_mapping(path: Path, what: str = "config file") -> DictConfig:
    """A YAML file that must exist and hold a mapping; every failure a ConfigError naming it."""
    if not path.is_file():
        raise ConfigError(f"{path}: {what} not found")
    try:
        node = OmegaConf.load(path)
    except Exception as err:
        raise ConfigError(f"{path}: not valid YAML ({err})") from None
    if not isinstance(node, DictConfig):
        raise ConfigError(f"{path}: a {what} must be a mapping")
    return node


def _read_yaml(path: Path, seen: tuple[Path, ...] = ()) -> DictConfig:
    path = path.resolve()
    if path in seen:
        raise ConfigError(f"{path}: _base_ cycle through {[str(p) for p in seen]}")
    node = read_yaml_mapping(path)
    base = node.pop("_base_", None)
    if base is None:
        return node
    bases = [base] if isinstance(base, str) else list(base)
    parents = [_read_yaml(path.parent / str(b), seen + (path,)) for b in bases]
    return OmegaConf.merge(*parents, node)


def _apply(schema: DictConfig, node: DictConfig, source: str) -> DictConfig:
    try:
        return OmegaConf.merge(schema, node)
    except OmegaConfBaseException as err:
        key = getattr(err, "full_key", None)
        reason = str(err).splitlines()[0]
        raise ConfigError(f"{source}: invalid config key {key!r}: {reason}") from None


def load_config(path: str | Path | None = None, overrides: list[str] = ()) -> DictConfig:
    """Schema defaults <- YAML file (with its ``_base_`` chain) <- ``key=value`` overrides."""
    cfg = OmegaConf.structured(ExperimentConfig)
    if path is not None:
        cfg = _apply(cfg, _read_yaml(Path(path)), str(path))
    return apply_overrides(cfg, overrides, str(path) if path else "config")


def apply_overrides(cfg: DictConfig, overrides: list[str] = (), source: str = "config") -> DictConfig:
    """A copy of a loaded config with ``key=value`` overrides applied, validated again."""
    cfg = OmegaConf.merge(cfg)  # a copy
    for item in overrides:
        if "=" not in item:
            raise ConfigError(f"override {item!r} is not key=value")
        cfg = _apply(cfg, OmegaConf.from_dotlist([item]), f"override {item!r}")
    validate(cfg, source)
    return cfg


def with_schema_defaults(saved: dict, source: str = "config") -> dict:
    """A resolved config written by an earlier selseg, completed with the defaults of keys
    added to the schema since (so a schema change alone does not make a run's config differ)."""
    return OmegaConf.to_container(_apply(OmegaConf.structured(ExperimentConfig), OmegaConf.create(saved), source),
                                  resolve=True)


def validate(cfg: DictConfig, source: str) -> None:
    """Checks the relations the schema cannot express."""
    for part in ("in_dist", "ood"):
        if OmegaConf.is_missing(cfg.data[part], "root"):
            raise ConfigError(f"{source}: data.{part}.root must be set")
    for i, extra in enumerate(cfg.data.extra_in_dist):
        if OmegaConf.is_missing(extra, "root"):
            raise ConfigError(f"{source}: data.extra_in_dist[{i}].root must be set")
    for i, d in enumerate([cfg.data.in_dist, *cfg.data.extra_in_dist]):
        if not d.weight > 0:
            raise ConfigError(f"{source}: data.{'in_dist' if i == 0 else f'extra_in_dist[{i - 1}]'}.weight must be > 0")
    if not cfg.stages:
        raise ConfigError(f"{source}: 'stages' must name at least one training stage")
    for name, stage in cfg.stages.items():
        bad = sorted(set(stage.trainable) - set(PARTS))
        if bad or not stage.trainable:
            raise ConfigError(f"{source}: stages.{name}.trainable must be a non-empty subset of {list(PARTS)}, got {list(stage.trainable)}")
        bad = sorted(set(stage.losses) - set(LOSS_TERMS))
        if bad or not any(stage.losses.values()):
            raise ConfigError(f"{source}: stages.{name}.losses must be terms of {list(LOSS_TERMS)}, at least one with a "
                              f"non-zero weight, got {dict(stage.losses)}")
        if stage.max_steps < 1:
            raise ConfigError(f"{source}: stages.{name}.max_steps must be >= 1")
        if not stage.lr > 0 or not stage.encoder_lr_factor >= 0:
            raise ConfigError(f"{source}: stages.{name}.lr must be > 0 and encoder_lr_factor >= 0")
        if stage.lr_schedule not in ("poly", "constant"):
            raise ConfigError(f"{source}: stages.{name}.lr_schedule must be 'poly' or 'constant'")
    aug = cfg.augmentation
    if aug.name not in ("none", "cutmix", "domainmix"):
        raise ConfigError(f"{source}: augmentation.name must be 'none', 'cutmix' or 'domainmix', got {aug.name!r}")
    if cfg.data.ood.part not in ("all", "train", "holdout", "none"):
        raise ConfigError(f"{source}: data.ood.part must be 'all', 'train', 'holdout' or 'none', got {cfg.data.ood.part!r}")
    if cfg.data.ood.part == "none" and aug.name != "none":
        raise ConfigError(f"{source}: data.ood.part=none (no OoD images) needs augmentation.name=none, "
                          f"got {aug.name!r}")
    if aug.border_label not in ("hard", "ignore"):
        raise ConfigError(f"{source}: augmentation.border_label must be 'hard' or 'ignore'")
    if aug.hue_value_method not in ("shift", "chroma_gamma"):
        raise ConfigError(f"{source}: augmentation.hue_value_method must be 'shift' or 'chroma_gamma', "
                          f"got {aug.hue_value_method!r}")
    for key in ("probability", "ood_background_probability", "same_dataset_probability"):
        if not 0 <= aug[key] <= 1:
            raise ConfigError(f"{source}: augmentation.{key} must be in [0, 1], got {aug[key]}")
    if aug.max_crops < 1 or not 0 <= aug.blend_sigma[0] <= aug.blend_sigma[1] or min(aug.jitter) < 0:
        raise ConfigError(f"{source}: augmentation needs max_crops >= 1, 0 <= blend_sigma min <= max, jitter >= 0")
    if cfg.data.resize is not None and any(c > r for c, r in zip(cfg.data.crop_size, cfg.data.resize)):
        raise ConfigError(f"{source}: data.crop_size {list(cfg.data.crop_size)} exceeds data.resize {list(cfg.data.resize)}")
    if cfg.data.verify_images not in ("none", "header", "full"):
        raise ConfigError(f"{source}: data.verify_images must be 'none', 'header' or 'full'")
    if cfg.data.batch_size < 2:
        raise ConfigError(f"{source}: data.batch_size must be >= 2 (BatchNorm in training)")
    lo, hi = cfg.augmentation.crop_area
    if not 0 < lo <= hi <= 1:
        raise ConfigError(f"{source}: augmentation.crop_area must satisfy 0 < min <= max <= 1")
    if cfg.loss.implementation not in ("dense", "streamed"):
        raise ConfigError(f"{source}: loss.implementation must be 'dense' or 'streamed'")
    if cfg.model.output_stride not in (8, 16):
        raise ConfigError(f"{source}: model.output_stride must be 8 or 16, got {cfg.model.output_stride}")
    if not 0 <= cfg.loss.rejection_ratio < 1:
        raise ConfigError(f"{source}: loss.rejection_ratio must be in [0, 1)")


def to_yaml(cfg: DictConfig) -> str:
    return OmegaConf.to_yaml(cfg, resolve=True)


def to_dict(cfg: DictConfig) -> dict:
    return OmegaConf.to_container(cfg, resolve=True)
