"""The jobs behind the commands: train (+ evaluate and report), and the demo."""

from __future__ import annotations

import shutil
from importlib import resources
from pathlib import Path

from selseg.config import load_config
from selseg.data.synthetic import write_ood_photos, write_street_dataset
from selseg.evaluation.report import write_report
from selseg.training.run_folder import RunFolder
from selseg.training.runner import is_global_zero, train


def train_and_report(config: str | Path, overrides: list[str], resume: bool = False, evaluate: bool = True) -> Path:
    cfg = load_config(config, overrides)
    result = train(cfg, resume=resume)
    run_dir = result.run.path
    if not is_global_zero():
        return run_dir
    if evaluate and cfg.evaluation.enabled:
        write_report(cfg, result.model, run_dir, result.datamodule.class_table, result.wall_time_s)
        print(f"selseg: report {run_dir / 'report.md'}, metrics {run_dir / 'metrics.json'}, figures {run_dir}/*.png")
    print(f"selseg: run folder {run_dir} (checkpoints in {run_dir / 'checkpoints'})")
    return run_dir


def run_demo(out: Path, overrides: list[str]) -> Path:
    """Generates the embedded dataset under ``out/data`` and runs the demo config there. An
    earlier demo in ``out`` is replaced."""
    data = out / "data"
    if RunFolder(out).config_path.exists():
        shutil.rmtree(out)
    write_street_dataset(data / "streets", {"train": 160, "val": 24, "test": 32}, size=(96, 128), seed=0)
    write_ood_photos(data / "ood")
    config = resources.files("selseg") / "configs" / "demo.yaml"
    with resources.as_file(config) as path:
        return train_and_report(path, [f"data.in_dist.root={data / 'streets'}", f"data.ood.root={data / 'ood'}",
                                       f"run_dir={out}", *overrides])
