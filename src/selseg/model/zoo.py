"""Trained networks shipped with selseg, used by name: ``--checkpoint NAME`` in every command
that takes a checkpoint, ``load_checkpoint(NAME)`` in Python, ``model.init_checkpoint: NAME``.

A shipped network is a weights file in ``selseg/zoo/`` (safetensors: tensors and a JSON
string of metadata, no pickle, so reading one runs no code) listed in ``selseg/zoo/registry.yaml``
with its sha256, checked whenever the name is loaded, the config that trains it and its
headline figures; its model card is ``docs/zoo/NAME.md``.

A weights file holds what a selseg checkpoint's network needs: the network's tensors (fp16
where that keeps its mIoU, read back as fp32) and the checkpoint's ``selseg`` metadata (class
table, config, stage); :mod:`selseg.model.checkpoint` reads and writes it
(``read_weights_file``, ``write_weights_file``), so every loader reads it as it reads a
training checkpoint.
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass, field
from functools import cache
from pathlib import Path

import yaml

from selseg.errors import CheckpointError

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


def reference_file(network: ShippedNetwork) -> Path:
    """Where a shipped network's reference outputs are recorded: ``NAME.reference.json``."""
    return ZOO_DIR / f"{network.name}.reference.json"
