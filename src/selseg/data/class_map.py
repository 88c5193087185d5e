"""Many-to-one maps between class tables, for evaluating a network in another dataset's
classes (a CamVid network on IDD) and for training on labels of a coarser table.

A map is data: ``data/class_maps/SOURCE__TARGET.yaml`` names, for every class of the source
table, the target class it belongs to or ``void`` (no honest counterpart). It is checked when
loaded: every source class mapped exactly once, every target name a class of the target table,
every target class reached by some source class. Maps are found by name, ``SOURCE:TARGET``.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cache
from pathlib import Path

import numpy as np
import torch

from selseg.conventions import IGNORE_INDEX
from selseg.data.class_table import CLASS_TABLES, ClassTable, get_class_table
from selseg.data.errors import DatasetError

MAPS_DIR = Path(__file__).parent / "class_maps"
VOID = "void"


@dataclass(frozen=True)
class ClassMap:
    """Source train id -> target train id (``-1``: void), in the source table's order."""

    source: ClassTable
    target: ClassTable
    assignment: tuple[int, ...]

    def __post_init__(self) -> None:
        k, t = self.source.num_classes, self.target.num_classes
        if len(self.assignment) != k or not all(-1 <= a < t for a in self.assignment):
            raise ValueError(f"class map {self.name}: {len(self.assignment)} assignments in [-1, {t}) for {k} classes")
        unreached = [self.target.class_names[c] for c in range(t) if c not in self.assignment]
        if unreached:
            raise DatasetError(f"class map {self.name}: target classes {unreached} receive no source class "
                               "(their IoU would be 0 by construction)")

    @property
    def name(self) -> str:
        return f"{self.source.name}:{self.target.name}"

    def groups(self) -> dict[str, list[str]]:
        """Target class -> the source classes summed into it (and ``void`` -> the dropped ones)."""
        out: dict[str, list[str]] = {n: [] for n in (*self.target.class_names, VOID)}
        for src, a in zip(self.source.class_names, self.assignment):
            out[self.target.class_names[a] if a >= 0 else VOID].append(src)
        return out if out[VOID] else {k: v for k, v in out.items() if k != VOID}

    def matrix(self) -> torch.Tensor:
        """[T, K] 0/1 matrix: row t sums the source classes of target class t."""
        m = torch.zeros(self.target.num_classes, self.source.num_classes)
        for src, a in enumerate(self.assignment):
            if a >= 0:
                m[a, src] = 1.0
        return m

    def train_id_lookup(self) -> np.ndarray:
        """A 256-entry uint8 table: source train id -> target train id (void and
        ``IGNORE_INDEX`` -> ``IGNORE_INDEX``), for label maps."""
        table = np.full(256, IGNORE_INDEX, dtype=np.uint8)
        for src, a in enumerate(self.assignment):
            if a >= 0:
                table[src] = a
        return table

    def map_probabilities(self, probabilities: torch.Tensor) -> torch.Tensor:
        """[B, K, ...] source class probabilities -> [B, T, ...] target class probabilities, each
        group's probabilities summed; the mass of void source classes is dropped and the rest
        renormalised (the prediction among the classes the target table has)."""
        grouped = torch.einsum("tk,bk...->bt...", self.matrix().to(probabilities), probabilities)
        if all(a >= 0 for a in self.assignment):
            return grouped
        return grouped / grouped.sum(dim=1, keepdim=True).clamp_min(torch.finfo(grouped.dtype).tiny)

    def to_dict(self) -> dict:
        return {"name": self.name, "groups": self.groups()}


def read_class_map(path: str | Path) -> ClassMap:
    """The map in the YAML file ``path`` (``source``, ``target``, ``map: {source class: target
    class | void}``), checked."""
    import yaml

    path = Path(path)
    try:
        raw = yaml.safe_load(path.read_text())
    except FileNotFoundError:
        raise DatasetError(f"{path}: class map file not found") from None
    except (yaml.YAMLError, UnicodeDecodeError, ValueError) as err:
        raise DatasetError(f"{path}: not a YAML class map ({type(err).__name__}: {str(err).splitlines()[0]})") from None
    if not isinstance(raw, dict) or set(raw) != {"source", "target", "map"} or not isinstance(raw["map"], dict):
        raise DatasetError(f"{path}: a class map holds exactly the keys source, target and map (a mapping of "
                           f"source class -> target class or {VOID!r})")
    try:
        source, target = get_class_table(str(raw["source"])), get_class_table(str(raw["target"]))
    except DatasetError as err:
        raise DatasetError(f"{path}: {err}") from None
    given = {str(k): str(v) for k, v in raw["map"].items()}
    missing = [n for n in source.class_names if n not in given]
    unknown_sources = sorted(set(given) - set(source.class_names))
    if missing or unknown_sources:
        raise DatasetError(f"{path}: every class of {source.name!r} must be mapped (to a class of {target.name!r} or "
                           f"{VOID!r}) exactly once; unmapped: {missing}; not classes of {source.name!r}: "
                           f"{unknown_sources}")
    index = {n: i for i, n in enumerate(target.class_names)}
    bad = sorted({v for v in given.values() if v != VOID and v not in index})
    if bad:
        raise DatasetError(f"{path}: {bad} are not classes of {target.name!r} (classes {list(target.class_names)}, "
                           f"or {VOID!r})")
    try:
        return ClassMap(source, target, tuple(index.get(given[n], -1) for n in source.class_names))
    except DatasetError as err:
        raise DatasetError(f"{path}: {err}") from None


@cache
def class_map_names() -> tuple[str, ...]:
    """The shipped maps' names, ``SOURCE:TARGET``."""
    return tuple(sorted(p.stem.replace("__", ":") for p in MAPS_DIR.glob("*__*.yaml")))


@cache
def get_class_map(name: str) -> ClassMap:
    """The shipped map ``SOURCE:TARGET`` (e.g. ``camvid:idd_level1``)."""
    if name.count(":") != 1 or name not in class_map_names():
        raise DatasetError(f"unknown class map {name!r}; known: {list(class_map_names())} (SOURCE:TARGET of the "
                           f"class tables {sorted(CLASS_TABLES)})")
    return read_class_map(MAPS_DIR / f"{name.replace(':', '__')}.yaml")
