"""Trained networks shipped with selseg, used by name: ``--checkpoint NAME`` in every command
that takes a checkpoint, ``load_checkpoint(NAME)`` in Python, ``model.init_checkpoint: NAME``.

A shipped network is a weights file in ``selseg/zoo/`` (safetensors: tensors and a JSON
string of metadata, no pickle, so reading one runs no code) listed in ``selseg/zoo/registry.yaml``
with its sha256, checked whenever the name is loaded, the config that trains it and its
headline figures; its model card is ``docs/zoo/NAME.md``.

A weights file holds what a selseg checkpoint's network needs: the network's tensors (fp16
where that keeps its mIoU, read back as fp32) and the checkpoint's ``selseg`` metadata (class
table, config, stage). :func:`read_weights_file` gives it back as a checkpoint dict, so every
loader reads it as it reads a training checkpoint.
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import dataclass, field
from functools import cache
from pathlib import Path

import yaml

from selseg.model.checkpoint import CheckpointError

ZOO_DIR = Path(__file__).parents[1] / "zoo"
REGISTRY = ZOO_DIR / "registry.yaml"
WEIGHTS_SUFFIX = ".safetensors"


class ZooError(CheckpointError):
    """An unknown name, a shipped file that is missing or changed, an unreadable weights file."""


@dataclass(frozen=True)
class ShippedNetwork:
    name: str
    file: str  # in ZOO_DIR
    sha256: str
    summary: str  # one line: encoder, output stride, training data, resolution
    config: str  # the config that trains it, relative to the repository
    card: str  # its model card, relative to the repository
    figures: dict = field(default_factory=dict)  # headline figures: name -> value (docs/zoo.md has the regimes)

    @property
    def path(self) -> Path:
        return ZOO_DIR / self.file


@cache
def _registry(path: Path, stamp: int) -> dict[str, ShippedNetwork]:
    entries = yaml.safe_load(path.read_text()) or {}
    return {str(name): ShippedNetwork(name=str(name), **entry) for name, entry in entries.items()}


def shipped_networks() -> dict[str, ShippedNetwork]:
    """Name -> :class:`ShippedNetwork`, in the registry's order."""
    if not REGISTRY.is_file():
        return {}
    return dict(_registry(REGISTRY, REGISTRY.stat().st_mtime_ns))


def shipped_network(name: str) -> ShippedNetwork:
    networks = shipped_networks()
    if name not in networks:
        raise ZooError(f"no shipped network named {name!r}; shipped: {_names(networks)} (selseg models)")
    return networks[name]


def _names(networks: dict) -> str:
    return ", ".join(networks) if networks else "none"


def file_sha256(path: Path) -> str:
    digest = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


def verified_path(network: ShippedNetwork) -> Path:
    """The network's weights file, after checking it is there and its sha256 is the registry's."""
    path = network.path
    if not path.is_file():
        raise ZooError(f"shipped network {network.name!r}: its weights {path} are missing (a broken install: "
                       "reinstall selseg)")
    found = file_sha256(path)
    if found != network.sha256:
        raise ZooError(f"shipped network {network.name!r}: {path} has sha256 {found}, the registry says "
                       f"{network.sha256}: the file was changed or damaged (reinstall selseg)")
    return path


def resolve_checkpoint(checkpoint: str | Path) -> Path:
    """A checkpoint argument as a file: an existing path as it is, a shipped network's name as
    its verified weights file. Anything else stays a path (its loader says it is not found,
    and :func:`not_found_hint` adds the shipped names)."""
    path = Path(checkpoint)
    if path.exists():
        return path
    networks = shipped_networks()
    if str(checkpoint) in networks:
        return verified_path(networks[str(checkpoint)])
    return path


def not_found_hint() -> str:
    """What a missing checkpoint's message adds: the shipped names."""
    return f"(nor the name of a shipped network: {_names(shipped_networks())})"


def is_shipped_file(path: str | Path) -> bool:
    """Whether ``path`` is a weights file of the installed zoo (read-only: its calibration is shipped)."""
    try:
        return Path(path).resolve().parent == ZOO_DIR.resolve()
    except OSError:
        return False


def read_weights_file(path: str | Path) -> dict:
    """A safetensors weights file as a checkpoint dict ``{"state_dict": {"model.KEY": tensor},
    "selseg": metadata}``, floating-point tensors as fp32; every failure a :class:`ZooError`
    naming the file."""
    from safetensors import SafetensorError
    from safetensors.torch import load_file, safe_open

    from selseg.model.checkpoint import MODEL_PREFIX

    path = Path(path)
    try:
        with safe_open(str(path), framework="pt") as f:
            metadata = f.metadata() or {}
        tensors = load_file(str(path))
    except (SafetensorError, OSError, ValueError) as err:
        raise ZooError(f"{path}: not a readable safetensors file ({str(err).splitlines()[0][:200]})") from None
    if "selseg" not in metadata:
        raise ZooError(f"{path}: a safetensors file without selseg's metadata (not written by selseg export-weights)")
    try:
        meta = json.loads(metadata["selseg"])
    except json.JSONDecodeError as err:
        raise ZooError(f"{path}: its selseg metadata is not JSON ({err})") from None
    state = {MODEL_PREFIX + k: (v.float() if v.is_floating_point() else v) for k, v in tensors.items()}
    return {"state_dict": state, "selseg": meta}


def write_weights_file(checkpoint: str | Path, out: str | Path, half: bool = True) -> Path:
    """Writes the network of a selseg checkpoint as a weights file (weights only: no optimizer
    state, no loops, no random states): its tensors (floating ones in fp16 with ``half``) and its
    ``selseg`` metadata. Returns ``out``."""
    from safetensors.torch import save_file

    from selseg.model.checkpoint import (MODEL_PREFIX, checkpoint_meta, checkpoint_version, migrate_state_dict,
                                         read_checkpoint)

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


REFERENCE_FRAMES = ("0001TP_008550.jpg", "0001TP_010020.jpg", "Seq05VD_f02610.jpg")  # in CamVid test


def reference_outputs(checkpoint: str | Path, frames: list[Path]) -> list[dict]:
    """What a network makes of ``frames`` through :class:`~selseg.deployment.predictor.Predictor`
    at their own size (pre- and post-processing included): per frame the pixels of each
    predicted class and the mean OoD probability. Recorded when a network is shipped
    (``REFERENCE_FILE``), compared in CI: a change of weights or of pre-processing shows."""
    import numpy as np

    from selseg.data.image_io import read_rgb
    from selseg.deployment.predictor import Predictor

    predictor = Predictor(checkpoint)
    out = []
    for frame in frames:
        p = predictor(read_rgb(frame))
        counts = np.bincount(p.seg_ids.ravel(), minlength=predictor.class_table.num_classes)
        out.append({"frame": frame.name, "pixels": int(p.seg_ids.size), "class_pixels": counts.tolist(),
                    "mean_ood_probability": float(p.ood_probability.mean())})
    return out


def reference_file(network: ShippedNetwork) -> Path:
    """Where a shipped network's reference outputs are recorded: ``NAME.reference.json``."""
    return ZOO_DIR / f"{network.name}.reference.json"
