"""Tiny fake datasets written in the official on-disk layouts."""

from __future__ import annotations

import struct
import zlib
from pathlib import Path

import numpy as np
from PIL import Image

from selseg.data.synthetic import write_street_dataset


def write_segnet_tree(root: Path, splits: dict[str, int] | None = None, size: tuple[int, int] = (40, 48),
                      seed: int = 0, ext: str = ".png") -> Path:
    """SegNet/CamVid layout with class table ``synthetic_streets`` (raw ids 0-4, void 5)."""
    return write_street_dataset(root, splits or {"train": 8, "val": 3, "test": 3}, size, seed, ext, prefix="f")


def write_ood_folder(root: Path, count: int = 10, size: tuple[int, int] = (30, 44), seed: int = 1) -> Path:
    """Random-texture 'natural images' in nested folders, as in ImageNet's train/nXXXX/."""
    rng = np.random.default_rng(seed)
    for i in range(count):
        folder = root / f"n{i % 3:08d}"
        folder.mkdir(parents=True, exist_ok=True)
        image = rng.integers(0, 255, (size[0], size[1], 3), dtype=np.uint8)
        Image.fromarray(image).save(folder / f"img_{i}.{'jpg' if i % 2 else 'png'}")
    return root


def tiny_overrides(tmp: Path, id_root: Path, ood_root: Path, steps: tuple[int, ...] = (3, 2),
                   stages: tuple[str, ...] = ("stage1", "stage2"), ood_part: str = "all") -> list[str]:
    """Overrides that make a config (by default the demo's two stages) train in seconds on the
    fake trees; ``steps[i]`` for ``stages[i]``."""
    per_stage = [item for name, n in zip(stages, steps) for item in (
        f"stages.{name}.max_steps={n}", f"stages.{name}.val_every_n_steps=null", f"stages.{name}.checkpoint_every_n_steps=2")]
    return [f"data.in_dist.root={id_root}", f"data.ood.root={ood_root}", f"data.ood.part={ood_part}",
            f"run_dir={tmp / 'run'}", "data.crop_size=[32,32]", "data.batch_size=4", "data.val_batch_size=2",
            *per_stage, "trainer.enable_progress_bar=false", "trainer.log_every_n_steps=1", "evaluation.num_examples=2"]


def tiny_shipped_config(path, tmp: Path, id_root: Path, ood_root: Path, steps: int = 2):
    """A shipped config (any number of stages) made to train ``steps`` steps per stage on the
    fake trees, on the CPU; a config without OoD data (``data.ood.part: none``) keeps it that
    way. A config of another in-distribution format (and its mixed-in datasets) gets fixtures
    of its own formats under ``tmp`` instead of ``id_root``."""
    from selseg.config import load_config

    # a fine-tuning config's network to start from is the user's: here an untrained one
    shipped = load_config(path, [f"data.in_dist.root={id_root}", f"data.ood.root={ood_root}",
                                 "model.init_checkpoint=none.ckpt"])
    unset = []
    if shipped.data.label_map:
        from selseg.data.class_map import get_class_map

        start = write_untrained_checkpoint(tmp / "start.ckpt", shipped.model, get_class_map(shipped.data.label_map).source)
        unset = [f"model.init_checkpoint={start}"]
    ood_part = "none" if shipped.data.ood.part == "none" else "all"
    segnet = shipped.data.in_dist.format == "segnet"
    # a mixed dataset labelled through a class map needs data.in_dist in the map's source table:
    # the fake tree's raw ids 0-5 are valid CamVid ids
    mapped = [e.label_map for e in shipped.data.extra_in_dist if e.label_map]
    tree_table = "synthetic_streets"
    if mapped:
        from selseg.data.class_map import get_class_map

        tree_table = get_class_map(mapped[0]).source.name
    root = id_root if segnet else _official_fixture(shipped.data.in_dist.format, tmp / "in_dist")
    cfg = load_config(path, tiny_overrides(tmp, root, ood_root, (steps,) * len(shipped.stages),
                                           tuple(shipped.stages), ood_part)
                      + ([f"data.in_dist.class_table={tree_table}"] if segnet else [])
                      + ["data.resize=null", "data.num_workers=0", "trainer.accelerator=cpu", "trainer.precision=32-true",
                         *unset])
    for i, extra in enumerate(cfg.data.extra_in_dist):
        extra.root, extra.resize = str(_official_fixture(extra.format, tmp / f"extra{i}")), None
    return cfg


def _official_fixture(fmt: str, root: Path) -> Path:
    from tests.official_layouts import write_bdd100k, write_cityscapes, write_idd, write_wilddash

    def idd_lite(root):  # frames the tiny crop fits, a batch of them
        return write_idd(root, {"0": ["000011", "000012", "000013"], "4": ["000021", "000022", "000023"]}, size=(40, 48))

    writers = {"cityscapes": write_cityscapes, "bdd100k": write_bdd100k, "wilddash": write_wilddash, "idd_lite": idd_lite}
    return writers[fmt](root)[0]


def write_untrained_checkpoint(path: Path, model_cfg, table) -> Path:
    """A selseg checkpoint of the network ``model_cfg`` describes, in ``table``, untrained."""
    from omegaconf import OmegaConf

    from selseg.model.checkpoint import save_untrained_checkpoint

    model_dict = OmegaConf.to_container(model_cfg, resolve=True) if OmegaConf.is_config(model_cfg) else dict(model_cfg)
    return save_untrained_checkpoint(path, model_dict, table)


# training overrides that keep a network tiny and fast (resnet18 from scratch, frames as written)
SMALL_CPU = ["data.resize=null", "data.num_workers=0", "trainer.accelerator=cpu", "trainer.enable_progress_bar=false",
             "model.backbone=resnet18", "model.pretrained=false"]


def tiny_camvid_checkpoint(tmp: Path) -> tuple[Path, Path]:
    """(a checkpoint of a network in CamVid's 11 classes, trained 2 + 2 steps on a fake SegNet
    tree whose raw ids 0-5 are CamVid ids; the OoD folder it used)."""
    from importlib import resources

    from selseg.config import load_config
    from selseg.training.runner import train

    tree, ood = write_segnet_tree(tmp / "id"), write_ood_folder(tmp / "ood")
    cfg = load_config(resources.files("selseg") / "configs" / "demo.yaml", tiny_overrides(tmp, tree, ood, (2, 2))
                      + SMALL_CPU + ["data.in_dist.class_table=camvid", "evaluation.enabled=false"])
    return train(cfg).run.stage_checkpoint("stage2"), ood


def png_claiming(path: Path, height: int, width: int) -> Path:
    """A PNG whose header claims ``height`` x ``width`` grey pixels, with a few bytes of body."""
    def chunk(kind: bytes, data: bytes) -> bytes:
        return struct.pack(">I", len(data)) + kind + data + struct.pack(">I", zlib.crc32(kind + data) & 0xFFFFFFFF)

    ihdr = struct.pack(">IIBBBBB", width, height, 8, 0, 0, 0, 0)
    path.write_bytes(b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", ihdr) + chunk(b"IDAT", zlib.compress(b"\0" * 64))
                     + chunk(b"IEND", b""))
    return path
