"""What an exported ONNX graph carries besides its weights: the class table (names and palette
of the ids it predicts) and the checkpoint it came from, as the model's ``metadata_props``, so a
graph on a robot is segmented and coloured without the checkpoint beside it."""

from __future__ import annotations

import json
from pathlib import Path

from selseg.data.class_table import ClassTable
from selseg.model.checkpoint import CheckpointError

CLASS_TABLE_KEY = "selseg.class_table"
SOURCE_KEY = "selseg.checkpoint"


class GraphError(CheckpointError):
    """An ONNX graph that cannot be read, or that lacks (or has damaged) selseg metadata; the
    message names the file. A kind of CheckpointError: a model file that cannot be used."""


def write_graph_metadata(path: str | Path, table: ClassTable, checkpoint: str | Path) -> None:
    """Adds the class table and the source checkpoint's file name (not its path: the graph
    travels) to the graph ``path`` (rewritten in place)."""
    import onnx

    model = onnx.load(str(path))
    props = {p.key: p.value for p in model.metadata_props}
    props.update({CLASS_TABLE_KEY: json.dumps(table.to_dict()), SOURCE_KEY: Path(checkpoint).name})
    del model.metadata_props[:]
    for key, value in props.items():
        model.metadata_props.add(key=key, value=value)
    onnx.save(model, str(path))


def graph_class_table(path: str | Path, metadata: dict[str, str]) -> ClassTable:
    """The class table of a graph from its ``metadata`` (onnxruntime's custom metadata map)."""
    if CLASS_TABLE_KEY not in metadata:
        raise GraphError(f"{path}: the graph carries no class table ({CLASS_TABLE_KEY}); export it again "
                         f"with selseg export")
    try:
        return ClassTable.from_dict(json.loads(metadata[CLASS_TABLE_KEY]))
    except (KeyError, TypeError, ValueError) as err:
        raise GraphError(f"{path}: its class table metadata is damaged ({type(err).__name__}: {err})") from None
