"""The checks of a config that its schema's types cannot express: every number against its
range, the relations between keys, the names of the choices (:func:`validate`)."""

from __future__ import annotations

import math
import re
from collections.abc import Sequence
from dataclasses import dataclass

from omegaconf import DictConfig, OmegaConf
from omegaconf.errors import OmegaConfBaseException

from selseg.data.class_map import class_map_names
from selseg.errors import ArgumentError, ConfigError
from selseg.evaluation.corruptions import CORRUPTIONS, HELD_OUT
from selseg.losses.criterion import LOSS_TERMS
from selseg.model.segmenter import PARTS, SEG_DECODERS
from selseg.output_names import check_name


def validate(cfg: DictConfig, source: str) -> None:
    """Checks what the schema's types cannot express: every number against its range, the
    relations between keys, and the names of the choices; the first problem raises a one-line
    ConfigError naming ``source`` and the key (its :attr:`ConfigError.keys`)."""
    _check_resolvable(cfg, source)
    check = _Checks(source)
    try:  # the run folder's default is runs/${name}
        check_name(cfg.name, "name")
    except ArgumentError as err:
        check.require(False, "name", f"is not a folder name ({err})")
    _validate_data(cfg.data, check)
    _validate_stages(cfg.stages, check)
    for name, stage in cfg.stages.items():  # the corruptions need frames of 32 x 32 or more
        check.require(stage.corruption.probability == 0 or min(cfg.data.crop_size) >= 32, "data.crop_size",
                      f"must be at least [32, 32] when stages.{name}.corruption corrupts frames, got "
                      f"{show_value(cfg.data.crop_size)}", f"stages.{name}.corruption.probability")
    _validate_augmentation(cfg.augmentation, cfg.data.ood.part, check)
    _validate_model(cfg.model, check)
    check.require(cfg.data.label_map is None or cfg.model.init_checkpoint is not None, "model.init_checkpoint",
                  f"must be set with data.label_map {cfg.data.label_map} (the network that already segments the "
                  "map's source classes, to fine-tune through it)", "data.label_map")
    _validate_loss(cfg.loss, check)
    _validate_trainer(cfg.trainer, check)
    e = cfg.evaluation
    check.number("seed", cfg.seed, _Range(0, 2**32 - 1), integer=True)  # Lightning's seed range
    check.number("evaluation.pasted_ood_seed", e.pasted_ood_seed, NON_NEGATIVE, integer=True)
    check.number("evaluation.num_examples", e.num_examples, AT_LEAST_1, integer=True, why="rows of examples.png")
    check.number("evaluation.batch_size", e.batch_size, AT_LEAST_1, integer=True)


@dataclass(frozen=True)
class _Range:
    """An interval of allowed values; ``open_lo`` / ``open_hi`` exclude the end."""

    lo: float | None = None
    hi: float | None = None
    open_lo: bool = False
    open_hi: bool = False

    def __contains__(self, x: float) -> bool:
        return ((self.lo is None or (x > self.lo if self.open_lo else x >= self.lo))
                and (self.hi is None or (x < self.hi if self.open_hi else x <= self.hi)))

    def __str__(self) -> str:
        if self.lo is None and self.hi is None:
            return "finite"
        if self.hi is None:
            return f"{'>' if self.open_lo else '>='} {self.lo}"
        if self.lo is None:
            return f"{'<' if self.open_hi else '<='} {self.hi}"
        return f"in {'(' if self.open_lo else '['}{self.lo}, {self.hi}{')' if self.open_hi else ']'}"


POSITIVE, NON_NEGATIVE, AT_LEAST_1, AT_LEAST_2 = _Range(0, open_lo=True), _Range(0), _Range(1), _Range(2)
UNIT, OPEN_UNIT, UNIT_NO_ZERO, ANY = _Range(0, 1), _Range(0, 1, True, True), _Range(0, 1, open_lo=True), _Range()


def _is_number(x, integer: bool = False) -> bool:
    """A finite int or float (not a bool, a string or a nested list); an int when ``integer``."""
    if isinstance(x, bool) or not isinstance(x, int if integer else (int, float)):
        return False
    return isinstance(x, int) or math.isfinite(x)


def _is_sequence(x) -> bool:
    return isinstance(x, Sequence) and not isinstance(x, str)


def show_value(x) -> str:
    """A value as the error message shows it: one line, lists as lists."""
    if OmegaConf.is_config(x):
        x = OmegaConf.to_container(x)
    return repr(x)


class _Checks:
    """The checks of :func:`validate`, each raising a one-line ConfigError that names the key."""

    def __init__(self, source: str) -> None:
        self.source = source

    def require(self, ok: bool, key: str, what: str, *other_keys: str) -> None:
        if not ok:
            raise ConfigError(f"{self.source}: {key} {what}", keys=(key, *other_keys))

    def number(self, key: str, x, allowed: _Range, *, integer: bool = False, nullable: bool = False,
               why: str = "") -> None:
        if x is None and nullable:
            return
        typed = _is_number(x, integer)
        if typed:
            what = f"must be {allowed}{' (or null)' if nullable else ''}"
        else:
            what = f"must be {'null or ' if nullable else ''}{'an integer' if integer else 'a finite number'} {allowed}"
        self.require(typed and x in allowed, key, f"{what}{f' ({why})' if why else ''}, got {show_value(x)}")

    def numbers(self, key: str, xs, length: int, allowed: _Range, *, integer: bool = False,
                ordered: str | None = None, nullable: bool = False, what: str = "") -> None:
        """``length`` numbers, each in ``allowed``; ``ordered`` "<=" or "<": non-decreasing or
        increasing (a [min, max] range)."""
        if xs is None and nullable:
            return
        kind = "integers" if integer else "finite numbers"
        order = {None: "", "<=": ", min <= max", "<": ", min < max"}[ordered]
        ok = _is_sequence(xs) and len(xs) == length
        ok = ok and all(_is_number(x, integer) and x in allowed for x in xs)
        if ok and ordered:
            ok = all(a <= b if ordered == "<=" else a < b for a, b in zip(xs, xs[1:]))
        self.require(ok, key, f"must be {'null or ' if nullable else ''}{what or f'{length} {kind}'}, each {allowed}"
                              f"{order}, got {show_value(xs)}")

    def choice(self, key: str, x, choices: tuple) -> None:
        names = [repr(c) for c in choices]
        self.require(x in choices, key, f"must be {', '.join(names[:-1])} or {names[-1]}, got {show_value(x)}")


def _check_resolvable(cfg: DictConfig, source: str) -> None:
    """Every ``${...}`` interpolation resolves (else the first use would fail, mid-run)."""
    try:
        OmegaConf.to_container(cfg, resolve=True)
    except OmegaConfBaseException as err:
        key = getattr(err, "full_key", None) or "?"
        raise ConfigError(f"{source}: {key}: {first_line(err)}", keys=(key,)) from None


def first_line(err: BaseException) -> str:
    lines = [line.strip() for line in str(err).splitlines() if line.strip()]
    return lines[0] if lines else type(err).__name__


def _validate_data(data: DictConfig, check: _Checks) -> None:
    datasets = [("data.in_dist", data.in_dist)] + [(f"data.extra_in_dist[{i}]", d)
                                                   for i, d in enumerate(data.extra_in_dist)]
    for part in ("in_dist", "ood"):
        check.require(not OmegaConf.is_missing(data[part], "root"), f"data.{part}.root", "must be set")
    for key, d in datasets[1:]:
        check.require(not OmegaConf.is_missing(d, "root"), f"{key}.root", "must be set")
    check.numbers("data.resize", data.resize, 2, AT_LEAST_1, integer=True, nullable=True, what="(H, W)")
    check.numbers("data.crop_size", data.crop_size, 2, AT_LEAST_1, integer=True, what="(H, W)")
    check.numbers("data.random_scale", data.random_scale, 2, POSITIVE, ordered="<=", nullable=True,
                  what="[min, max] resize factors")
    from selseg.data.labelled import PARTS as SPLIT_PARTS

    for key, d in datasets:
        check.number(f"{key}.weight", d.weight, POSITIVE)
        if d.train_part is not None:
            check.choice(f"{key}.train_part", d.train_part, SPLIT_PARTS)
        if d.label_map is not None:
            check.require(key != "data.in_dist", f"{key}.label_map",
                          "applies to data.extra_in_dist only (data.label_map maps the whole training)")
            check.require(d.label_map in class_map_names(), f"{key}.label_map",
                          f"must be one of {list(class_map_names())} (SOURCE:TARGET) or null, got {show_value(d.label_map)}")
        check.numbers(f"{key}.resize", d.resize, 2, AT_LEAST_1, integer=True, nullable=True, what="(H, W)")
    # no size beyond the decoded-size limit (selseg.limits): a frame of 100000 x 100000 would end
    # in the allocator's traceback, not in a line naming the key
    from selseg.limits import LIMIT_VARIABLE, max_pixels

    limit = max_pixels()
    for key, size in [("data.resize", data.resize), ("data.crop_size", data.crop_size)] + [
            (f"{k}.resize", d.resize) for k, d in datasets]:
        if size is not None and all(isinstance(v, int) for v in size) and len(size) == 2:
            check.require(size[0] * size[1] <= limit, key, f"{list(size)} is {size[0] * size[1]} pixels, above the "
                          f"limit of {limit} ({LIMIT_VARIABLE} raises it)")
    # the crop must fit every frame size it is cut from: data.resize and each dataset's own
    # (with every resize null the frame sizes are only known once the datasets are read)
    for key, size in [("data.resize", data.resize)] + [(f"{k}.resize", d.resize) for k, d in datasets]:
        if size is not None:
            check.require(all(c <= r for c, r in zip(data.crop_size, size)), "data.crop_size",
                          f"{list(data.crop_size)} exceeds {key} {list(size)}", key)
    ood = data.ood
    check.choice("data.ood.part", ood.part, ("all", "train", "holdout", "none"))
    check.number("data.ood.holdout_fraction", ood.holdout_fraction, OPEN_UNIT)
    check.numbers("data.ood.scale", ood.scale, 2, UNIT_NO_ZERO, ordered="<=", what="[min, max] area fractions")
    check.choice("data.verify_images", data.verify_images, ("none", "header", "full"))
    check.number("data.batch_size", data.batch_size, AT_LEAST_2, integer=True, why="BatchNorm in training")
    check.number("data.val_batch_size", data.val_batch_size, AT_LEAST_1, integer=True)
    check.number("data.num_workers", data.num_workers, NON_NEGATIVE, integer=True)
    if data.label_map is not None:
        check.require(data.label_map in class_map_names(), "data.label_map",
                      f"must be one of {list(class_map_names())} (SOURCE:TARGET) or null, got {show_value(data.label_map)}")


def _validate_stages(stages: DictConfig, check: _Checks) -> None:
    check.require(bool(stages), "stages", "must name at least one training stage")
    for name, stage in stages.items():
        key = f"stages.{name}"
        bad = sorted(set(stage.trainable) - set(PARTS))
        check.require(not bad and bool(stage.trainable), f"{key}.trainable",
                      f"must be a non-empty subset of {list(PARTS)}, got {list(stage.trainable)}")
        weights = dict(stage.losses)
        good = (not set(weights) - set(LOSS_TERMS) and any(w != 0 for w in weights.values())
                and all(_is_number(w) and w >= 0 for w in weights.values()))
        check.require(good, f"{key}.losses", f"must be terms of {list(LOSS_TERMS)} with finite weights >= 0, at "
                                             f"least one non-zero, got {weights}")
        check.number(f"{key}.max_steps", stage.max_steps, AT_LEAST_1, integer=True)
        check.number(f"{key}.lr", stage.lr, POSITIVE)
        check.number(f"{key}.encoder_lr_factor", stage.encoder_lr_factor, NON_NEGATIVE)
        check.number(f"{key}.weight_decay", stage.weight_decay, NON_NEGATIVE)
        check.choice(f"{key}.lr_schedule", stage.lr_schedule, ("poly", "constant"))
        check.number(f"{key}.val_every_n_steps", stage.val_every_n_steps, AT_LEAST_1, integer=True, nullable=True)
        check.number(f"{key}.checkpoint_every_n_steps", stage.checkpoint_every_n_steps, AT_LEAST_1, integer=True)
        _validate_corruption(stage.corruption, f"{key}.corruption", check)


def _validate_corruption(c: DictConfig, key: str, check: _Checks) -> None:
    check.number(f"{key}.probability", c.probability, UNIT)
    known = [*HELD_OUT, *CORRUPTIONS]
    unknown = sorted(set(c.names) - set(known))
    check.require(bool(c.names) and not unknown, f"{key}.names",
                  f"must be a non-empty list of {known}, got {show_value(c.names)}")
    check.numbers(f"{key}.severities", c.severities, 2, _Range(1, 5), integer=True, ordered="<=",
                  what="[lo, hi] severities")


def _validate_augmentation(aug: DictConfig, ood_part: str, check: _Checks) -> None:
    check.choice("augmentation.name", aug.name, ("none", "cutmix", "domainmix"))
    check.require(ood_part != "none" or aug.name == "none", "data.ood.part",
                  f"is none (no OoD images), which needs augmentation.name=none, got {aug.name!r}", "augmentation.name")
    check.choice("augmentation.border_label", aug.border_label, ("hard", "ignore"))
    check.choice("augmentation.hue_value_method", aug.hue_value_method, ("shift", "chroma_gamma"))
    for key in ("probability", "ood_background_probability", "same_dataset_probability"):
        check.number(f"augmentation.{key}", aug[key], UNIT)
    check.number("augmentation.max_crops", aug.max_crops, AT_LEAST_1, integer=True)
    check.numbers("augmentation.crop_area", aug.crop_area, 2, UNIT_NO_ZERO, ordered="<=",
                  what="[min, max] fractions of the image area")
    check.numbers("augmentation.crop_aspect", aug.crop_aspect, 2, POSITIVE, ordered="<=", what="[min, max] width / height")
    check.numbers("augmentation.blend_sigma", aug.blend_sigma, 2, NON_NEGATIVE, ordered="<=", what="[min, max] pixels")
    # the factors 1 -/+ c of contrast and saturation stay >= 0; the hue moves at most half a turn
    j = aug.jitter
    ok = _is_sequence(j) and len(j) == 4 and all(_is_number(x) for x in j)
    ok = ok and all(0 <= x <= 1 for x in j[:3]) and 0 <= j[3] <= 0.5
    check.require(ok, "augmentation.jitter", f"must be (brightness, contrast, saturation, hue): the first three in "
                                             f"[0, 1], the hue in [0, 0.5] turns, got {show_value(j)}")
    check.numbers("augmentation.border_band", aug.border_band, 2, UNIT, ordered="<", what="[lo, hi] alpha values")


def _validate_model(model: DictConfig, check: _Checks) -> None:
    import timm

    check.require(isinstance(model.backbone, str) and timm.is_model(model.backbone), "model.backbone",
                  f"must be a timm model name (e.g. 'tf_efficientnet_lite0', 'resnet18'; timm.list_models() lists "
                  f"them), got {show_value(model.backbone)}")
    check.choice("model.output_stride", model.output_stride, (8, 16))
    check.choice("model.seg_decoder", model.seg_decoder, SEG_DECODERS)
    check.number("model.decoder_channels", model.decoder_channels, AT_LEAST_1, integer=True)
    check.numbers("model.ood_hidden", model.ood_hidden, 3, AT_LEAST_1, integer=True, what="3 layer widths")
    check.numbers("model.projection_hidden", model.projection_hidden, 2, AT_LEAST_1, integer=True, what="2 layer widths")
    check.number("model.projection_dim", model.projection_dim, AT_LEAST_1, integer=True)
    check.numbers("model.input_mean", model.input_mean, 3, ANY, nullable=True, what="3 channel means (R, G, B)")
    check.numbers("model.input_std", model.input_std, 3, POSITIVE, nullable=True, what="3 channel stds (R, G, B)")


def _validate_loss(loss: DictConfig, check: _Checks) -> None:
    check.number("loss.temperature", loss.temperature, POSITIVE)
    check.number("loss.rejection_ratio", loss.rejection_ratio, _Range(0, 1, open_hi=True))
    check.number("loss.max_vectors", loss.max_vectors, AT_LEAST_2, integer=True, nullable=True)
    check.choice("loss.implementation", loss.implementation, ("dense", "streamed"))


# the values Lightning's Trainer(precision=...) and Trainer(accelerator=...) accept
PRECISIONS = ("32-true", "16-mixed", "bf16-mixed", "16-true", "bf16-true", "64-true", "transformer-engine",
              "transformer-engine-float16", "32", "16", "bf16", "64", 32, 16, 64)
ACCELERATORS = ("cpu", "gpu", "cuda", "mps", "tpu", "auto")


def _validate_trainer(t: DictConfig, check: _Checks) -> None:
    check.choice("trainer.precision", t.precision, PRECISIONS)
    check.choice("trainer.accelerator", t.accelerator, ACCELERATORS)
    check.number("trainer.log_every_n_steps", t.log_every_n_steps, AT_LEAST_1, integer=True)
    check.number("trainer.num_nodes", t.num_nodes, AT_LEAST_1, integer=True)
    check.number("trainer.progress_every_n_steps", t.progress_every_n_steps, AT_LEAST_1, integer=True)
    check.number("trainer.progress_every_s", t.progress_every_s, POSITIVE)
    # Lightning's meanings: a float is a fraction of the batches, an int a number of them
    limit = t.limit_val_batches
    check.require(_is_number(limit, integer=True) and limit >= 0 or _is_number(limit) and 0 <= limit <= 1,
                  "trainer.limit_val_batches", f"must be a fraction in [0.0, 1.0] or a number of batches >= 0, "
                                               f"got {show_value(limit)}")
    devices = t.devices
    if _is_sequence(devices):
        ok = len(devices) > 0 and all(_is_number(d, integer=True) and d >= 0 for d in devices)
    elif isinstance(devices, str):
        ok = devices.strip() == "auto" or re.fullmatch(r"\s*(-1|\d+(\s*,\s*\d+)*\s*,?)\s*", devices) is not None
    else:
        ok = _is_number(devices, integer=True) and (devices >= 1 or devices == -1)
    check.require(ok, "trainer.devices", f"must be a number of devices >= 1, -1 (all), 'auto' or a list of device "
                                         f"indices, got {show_value(devices)}")
