"""Loading a checkpoint to be scored in another class table (``label_map``: a shipped
``SOURCE:TARGET`` class map, e.g. ``camvid:idd_level1``)."""

from __future__ import annotations

from pathlib import Path

from torch import nn

from selseg.api.arguments import ArgumentError
from selseg.data.class_map import ClassMap, get_class_map
from selseg.data.class_table import ClassTable, same_classes
from selseg.data.errors import DatasetError
from selseg.model.checkpoint import CheckpointMeta, load_checkpoint


def class_map_argument(label_map: str | ClassMap, name: str = "label_map") -> ClassMap:
    """The class map ``label_map`` names (or is)."""
    if isinstance(label_map, ClassMap):
        return label_map
    try:
        return get_class_map(str(label_map))
    except DatasetError as err:
        raise ArgumentError(f"{name}: {err}") from None


def load_network(checkpoint: str | Path, label_map: str | ClassMap | None = None
                 ) -> tuple[nn.Module, CheckpointMeta, ClassTable]:
    """(network, checkpoint metadata, the class table its outputs are in): the checkpoint's
    own table, or with ``label_map`` the map's target table, the network wrapped in a
    :class:`~selseg.model.class_mapped.ClassMappedModel`. A map from another table than the
    checkpoint's is refused before any work."""
    cmap = class_map_argument(label_map) if label_map is not None else None
    model, meta = load_checkpoint(checkpoint)
    if cmap is None:
        return model, meta, meta.class_table
    if not same_classes(meta.class_table, cmap.source):
        raise ArgumentError(f"{checkpoint}: trained on class table {meta.class_table.name!r}, but the class map "
                            f"{cmap.name} maps the classes of {cmap.source.name!r}")
    from selseg.model.class_mapped import ClassMappedModel

    return ClassMappedModel(model, cmap), meta, cmap.target
