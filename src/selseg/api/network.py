"""The network an evaluation scores: one checkpoint or an ensemble of several (of one class
table), optionally in another class table (``label_map``: a shipped ``SOURCE:TARGET`` class
map, e.g. ``camvid:idd_level1``)."""

from __future__ import annotations

from pathlib import Path

from torch import nn

from selseg.api.paths import check_input_file
from selseg.api.arguments import ArgumentError
from selseg.data.class_map import ClassMap, get_class_map
from selseg.data.class_table import ClassTable, same_classes
from selseg.data.errors import DatasetError
from selseg.model.checkpoint import CheckpointMeta, load_checkpoint
from selseg.model.zoo import ZooError, not_found_hint, resolve_checkpoint


def class_map_argument(label_map: str | ClassMap, name: str = "label_map") -> ClassMap:
    """The class map ``label_map`` names (or is)."""
    if isinstance(label_map, ClassMap):
        return label_map
    try:
        return get_class_map(str(label_map))
    except DatasetError as err:
        raise ArgumentError(f"{name}: {err}") from None


def checkpoint_file(checkpoint, name: str = "checkpoint", what: str = "checkpoint file") -> Path:
    """One checkpoint argument as a readable file: a path, or a shipped network's name (its
    verified weights file, :mod:`selseg.model.zoo`)."""
    try:
        path = resolve_checkpoint(checkpoint)
    except ZooError as err:
        raise ArgumentError(f"{name}: {err}") from None
    if not path.exists():
        raise ArgumentError(f"{name}={checkpoint} does not exist {not_found_hint()}")
    return check_input_file(path, name, what)


def checkpoint_list(checkpoint) -> list[Path]:
    """``checkpoint`` as a list of files: one path or shipped network's name, or several (an
    ensemble); two of one file are refused (an ensemble of a network with itself counts it
    twice)."""
    given = list(checkpoint) if isinstance(checkpoint, (list, tuple)) else [checkpoint]
    paths = [checkpoint_file(c) for c in given]
    if not paths:
        raise ArgumentError("checkpoint: give one checkpoint, or several for an ensemble")
    resolved = [p.resolve() for p in paths]
    twice = sorted({str(p) for p, r in zip(paths, resolved) if resolved.count(r) > 1})
    if twice:
        raise ArgumentError(f"checkpoint: {twice} given twice; an ensemble's members are different checkpoints")
    return paths


def is_ensemble(checkpoint) -> bool:
    return len(checkpoint_list(checkpoint)) > 1


def check_tta(tta_scales, tta_flip: bool) -> tuple[tuple[float, ...], bool] | None:
    """(scales, flip) of test-time augmentation, or None for none."""
    if not tta_scales and not tta_flip:
        return None
    scales = tuple(float(x) for x in (tta_scales or (1.0,)))
    if any(not 0 < x <= 4 for x in scales) or len(set(scales)) != len(scales):
        raise ArgumentError(f"tta_scales={list(scales)} must be distinct factors in (0, 4]")
    if len(scales) == 1 and not tta_flip:
        raise ArgumentError(f"tta_scales={list(scales)} alone is one view: give two scales or more, or tta_flip")
    return scales, bool(tta_flip)


def load_network(checkpoint, label_map: str | ClassMap | None = None, tta: tuple[tuple[float, ...], bool] | None = None
                 ) -> tuple[nn.Module, CheckpointMeta, ClassTable]:
    """(network, the first checkpoint's metadata, the class table its outputs are in).

    ``checkpoint``: a path, or a list of several (an :class:`~selseg.model.ensemble.Ensemble`:
    they must segment the same classes). ``label_map``: the network wrapped in a
    :class:`~selseg.model.class_mapped.ClassMappedModel`, its outputs in the map's target table.
    ``tta``: (scales, flip) from :func:`check_tta`, the network (or ensemble) run on those views
    of each frame (:class:`~selseg.model.ensemble.TestTimeAugmentation`).
    A map from another table than the checkpoints', or members of other classes, are refused
    before any work."""
    paths = checkpoint_list(checkpoint)
    cmap = class_map_argument(label_map) if label_map is not None else None
    loaded = [load_checkpoint(p) for p in paths]
    model, meta = loaded[0]
    for path, (_, other) in zip(paths[1:], loaded[1:]):
        if not same_classes(meta.class_table, other.class_table):
            raise ArgumentError(f"ensemble: {paths[0]} segments class table {meta.class_table.name!r} "
                                f"{list(meta.class_names)}, {path} segments {other.class_table.name!r} "
                                f"{list(other.class_names)}: the members must segment the same classes")
    if len(loaded) > 1:
        from selseg.model.ensemble import Ensemble

        model = Ensemble([m for m, _ in loaded]).eval()
    if tta is not None:
        from selseg.model.ensemble import TestTimeAugmentation

        model = TestTimeAugmentation(model, *tta).eval()
    if cmap is None:
        return model, meta, meta.class_table
    if not same_classes(meta.class_table, cmap.source):
        raise ArgumentError(f"{meta.path}: trained on class table {meta.class_table.name!r}, but the class map "
                            f"{cmap.name} maps the classes of {cmap.source.name!r}")
    from selseg.model.class_mapped import ClassMappedModel

    return ClassMappedModel(model, cmap), meta, cmap.target
