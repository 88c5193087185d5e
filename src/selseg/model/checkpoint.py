"""Reading selseg checkpoints: the one loader every command and the Python API use.

A selseg checkpoint is a Lightning checkpoint whose ``state_dict`` holds the network under
``model.`` and whose ``"selseg"`` entry holds the metadata: the class table, the resolved
config, the stage and ``selseg_checkpoint_version``.

Versions:

* 1 (selseg 0.1, before the network owned its input normalisation): no ``model.normalize.*``
  buffers; those networks were trained on ImageNet-normalised input, whatever the backbone.
* 2: the normalisation's ``mean`` and ``std`` are buffers of the network.

Older versions are migrated in memory when read (:func:`migrate_state_dict`), so they load
and give the outputs they gave when they were written.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import torch
from torch import nn

from selseg.data.class_table import ClassTable
from selseg.errors import CheckpointError  # defined beside ArgumentError; imported from here by callers
from selseg.model.preprocessing import IMAGENET_MEAN, IMAGENET_STD
from selseg.model.segmenter import SelectiveSegmenter, build_model
from selseg.model.torch_files import load_failure

CHECKPOINT_VERSION = 2
MODEL_PREFIX = "model."


@dataclass(frozen=True)
class CheckpointMeta:
    """What a checkpoint says about its network."""

    path: Path
    class_table: ClassTable
    config: dict  # the resolved experiment config of the run that wrote it
    stage: str | None
    version: int

    @property
    def num_classes(self) -> int:
        return self.class_table.num_classes

    @property
    def class_names(self) -> tuple[str, ...]:
        return self.class_table.class_names


def read_checkpoint(path: str | Path) -> dict:
    """The checkpoint's dict (``weights_only=True``), with every way of failing turned into a
    :class:`CheckpointError` (or ``FileNotFoundError``) that names the file. ``path`` may be a
    shipped network's name (:mod:`selseg.model.zoo`) or a safetensors weights file."""
    from selseg.model.zoo import WEIGHTS_SUFFIX, not_found_hint, resolve_checkpoint

    path = resolve_checkpoint(path)
    if path.is_dir():
        raise CheckpointError(f"{path}: a folder, not a checkpoint file (a run folder keeps its checkpoints as "
                              "checkpoints/STAGE.ckpt)")
    if not path.is_file():
        raise FileNotFoundError(f"{path}: checkpoint not found {not_found_hint()}")
    if path.suffix.lower() == WEIGHTS_SUFFIX:
        return read_weights_file(path)
    try:
        checkpoint = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as err:  # truncated zip, pickle of foreign objects, empty file, ...
        raise CheckpointError(f"{path}: not a readable checkpoint ({load_failure(path, err)})") from None
    if not isinstance(checkpoint, dict):
        raise CheckpointError(f"{path}: not a selseg checkpoint (holds a {type(checkpoint).__name__}, not a dict)")
    return checkpoint


def checkpoint_meta(checkpoint: dict, path: str | Path) -> CheckpointMeta:
    """The metadata of a checkpoint dict read from ``path``."""
    meta = checkpoint.get("selseg")
    if not meta or not isinstance(meta, dict):
        raise CheckpointError(f"{path}: not a selseg checkpoint (no 'selseg' metadata)")
    missing = [k for k in ("class_table", "config") if k not in meta]
    if missing or not isinstance(checkpoint.get("state_dict"), dict):
        raise CheckpointError(f"{path}: incomplete selseg checkpoint (no {missing or ['state_dict']})")
    try:
        return CheckpointMeta(Path(path), ClassTable.from_dict(meta["class_table"]), dict(meta["config"]),
                              meta.get("stage"), checkpoint_version(checkpoint))
    except (KeyError, TypeError, ValueError) as err:
        raise CheckpointError(f"{path}: its selseg metadata is damaged ({type(err).__name__}: {err})") from None


def checkpoint_version(checkpoint: dict) -> int:
    """The ``selseg_checkpoint_version`` of a checkpoint dict (1: written before versions were kept)."""
    return int((checkpoint.get("selseg") or {}).get("selseg_checkpoint_version", 1))


def migrate_state_dict(state: dict, version: int, prefix: str = MODEL_PREFIX) -> dict:
    """A network state dict of checkpoint ``version`` in today's layout (keys under ``prefix``)."""
    state = dict(state)
    if version < 2:  # the network did not own its normalisation: it was always ImageNet's
        state.setdefault(f"{prefix}normalize.mean", torch.tensor(IMAGENET_MEAN).view(1, 3, 1, 1))
        state.setdefault(f"{prefix}normalize.std", torch.tensor(IMAGENET_STD).view(1, 3, 1, 1))
    return state


def model_from_config(model_cfg, num_classes: int, *, pretrained: bool | None = None) -> SelectiveSegmenter:
    """The network a ModelConfig (or its dict, as stored in checkpoints) describes;
    ``pretrained`` overrides the config's choice."""
    m = dict(model_cfg)
    mean, std = m.get("input_mean"), m.get("input_std")
    return build_model(num_classes, m["backbone"], m["pretrained"] if pretrained is None else pretrained,
                       weights_path=m.get("weights_path"), ood_hidden=tuple(m["ood_hidden"]),
                       projection_hidden=tuple(m["projection_hidden"]), projection_dim=m["projection_dim"],
                       input_mean=tuple(mean) if mean else None, input_std=tuple(std) if std else None,
                       output_stride=m.get("output_stride", 8), seg_decoder=m.get("seg_decoder", "deeplabv3"),
                       decoder_channels=m.get("decoder_channels", 256),
                       ood_decoder_skip=m.get("ood_decoder_skip", False))


def save_untrained_checkpoint(path: str | Path, model_cfg: dict, table: ClassTable) -> Path:
    """Writes a selseg checkpoint of the untrained network ``model_cfg`` (a ModelConfig's dict)
    describes, in ``table``'s classes (stage ``untrained``): what a graph of an architecture
    costs does not depend on its weights, and tests need networks without training them."""
    model_dict = dict(model_cfg)
    network = model_from_config({**model_dict, "pretrained": False}, table.num_classes)
    torch.save({"state_dict": {MODEL_PREFIX + k: v for k, v in network.state_dict().items()},
                "selseg": {"class_table": table.to_dict(), "config": {"model": model_dict}, "stage": "untrained",
                           "selseg_checkpoint_version": CHECKPOINT_VERSION}}, path)
    return Path(path)


def load_weights(model: nn.Module, checkpoint: dict, path: str | Path) -> None:
    """Loads the network weights of a checkpoint dict into ``model`` (migrating old versions);
    a mismatch of keys or shapes is a :class:`CheckpointError` naming the file."""
    state = migrate_state_dict(checkpoint["state_dict"], checkpoint_version(checkpoint))
    weights = {k[len(MODEL_PREFIX):]: v for k, v in state.items() if k.startswith(MODEL_PREFIX)}
    try:
        model.load_state_dict(weights)
    except RuntimeError as err:
        raise CheckpointError(f"{path}: its weights do not fit the network its config describes "
                              f"({str(err).splitlines()[0]} ...)") from None


def load_model_weights(model: nn.Module, path: str | Path) -> None:
    """Loads the network weights of the selseg checkpoint at ``path`` into ``model``."""
    load_weights(model, read_checkpoint(path), path)


def load_checkpoint(path: str | Path, *, device: str | torch.device = "cpu") -> tuple[SelectiveSegmenter, CheckpointMeta]:
    """The network a selseg checkpoint holds, in eval mode on ``device``, and its metadata.

    The network is rebuilt from the checkpoint's own config without pretrained weights (the
    checkpoint's weights replace them: nothing is looked up to rebuild it).
    """
    from selseg.model.zoo import resolve_checkpoint

    path = resolve_checkpoint(path)  # a shipped network's name: its weights file
    checkpoint = read_checkpoint(path)
    meta = checkpoint_meta(checkpoint, path)
    try:
        model = model_from_config(meta.config["model"], meta.num_classes, pretrained=False)
    except (KeyError, TypeError, ValueError, RuntimeError) as err:
        raise CheckpointError(f"{path}: its model config cannot be built ({type(err).__name__}: {err})") from None
    load_weights(model, checkpoint, path)
    return model.to(device).eval(), meta


def read_weights_file(path: str | Path) -> dict:
    """A safetensors weights file as a checkpoint dict ``{"state_dict": {"model.KEY": tensor},
    "selseg": metadata}``, floating-point tensors as fp32; every failure a :class:`CheckpointError`
    naming the file."""
    from safetensors import SafetensorError
    from safetensors.torch import load_file, safe_open

    path = Path(path)
    try:
        with safe_open(str(path), framework="pt") as f:
            metadata = f.metadata() or {}
        tensors = load_file(str(path))
    except (SafetensorError, OSError, ValueError) as err:
        raise CheckpointError(f"{path}: not a readable safetensors file ({str(err).splitlines()[0][:200]})") from None
    if "selseg" not in metadata:
        raise CheckpointError(f"{path}: a safetensors file without selseg's metadata (not written by selseg "
                              "export-weights)")
    try:
        meta = json.loads(metadata["selseg"])
    except json.JSONDecodeError as err:
        raise CheckpointError(f"{path}: its selseg metadata is not JSON ({err})") from None
    state = {MODEL_PREFIX + k: (v.float() if v.is_floating_point() else v) for k, v in tensors.items()}
    return {"state_dict": state, "selseg": meta}


def write_weights_file(checkpoint: str | Path, out: str | Path, half: bool = True) -> Path:
    """Writes the network of a selseg checkpoint as a weights file (weights only: no optimizer
    state, no loops, no random states): its tensors (floating ones in fp16 with ``half``) and its
    ``selseg`` metadata. Returns ``out``."""
    from safetensors.torch import save_file

    source = read_checkpoint(checkpoint)
    checkpoint_meta(source, checkpoint)  # a selseg checkpoint, or a CheckpointError
    state = migrate_state_dict(source["state_dict"], checkpoint_version(source))
    tensors = {k[len(MODEL_PREFIX):]: (v.half() if half and v.is_floating_point() else v).contiguous()
               for k, v in state.items() if k.startswith(MODEL_PREFIX)}
    meta = dict(source["selseg"])
    meta["weights"] = {"dtype": "float16" if half else "float32", "from": Path(checkpoint).name}
    out = Path(out)
    save_file(tensors, str(out), metadata={"selseg": json.dumps(meta)})
    return out
