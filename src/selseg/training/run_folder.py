"""The run folder: resolved config, status, checkpoints and logs of one training run.

Layout::

    RUN/config.yaml                  the resolved config
    RUN/status.json                  state (running | interrupted | finished), stages done, wall time
    RUN/class_stats.json             training-label pixel counts and the CE class weights
    RUN/checkpoints/STAGE/last.ckpt  link to the newest rolling checkpoint of the stage in progress
    RUN/checkpoints/STAGE.ckpt       the weights a stage ended with
    RUN/logs/STAGE/                  TensorBoard events
    RUN/logs/STAGE/attemptN/         metrics.csv (CSVLogger) of the N-th start of the stage
"""

from __future__ import annotations

import json
import os
from pathlib import Path

from omegaconf import OmegaConf

from selseg.config import with_schema_defaults


class RunFolderError(RuntimeError):
    """The run folder holds another run, or no run to resume."""


class RunFolder:
    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)

    @property
    def config_path(self) -> Path:
        return self.path / "config.yaml"

    @property
    def status_path(self) -> Path:
        return self.path / "status.json"

    def stage_dir(self, stage: str) -> Path:
        return self.path / "checkpoints" / stage

    def stage_checkpoint(self, stage: str) -> Path:
        return self.path / "checkpoints" / f"{stage}.ckpt"

    def last_checkpoint(self, stage: str) -> Path:
        return self.stage_dir(stage) / "last.ckpt"

    def log_dir(self) -> Path:
        return self.path / "logs"

    def metrics_csvs(self, stage: str) -> list[Path]:
        """The stage's CSV logs, one per attempt, oldest first."""
        paths = (self.log_dir() / stage).glob("attempt*/metrics.csv")
        return sorted(paths, key=lambda p: int(p.parent.name.removeprefix("attempt")))

    def status(self) -> dict | None:
        if not self.status_path.is_file():
            return None
        return json.loads(self.status_path.read_text())

    def write_status(self, **fields) -> None:
        status = self.status() or {}
        status.update(fields)
        _atomic_write(self.status_path, json.dumps(status, indent=2))

    def is_finished(self) -> bool:
        status = self.status()
        return bool(status) and status.get("state") == "finished"

    def check_config(self, cfg) -> None:
        """Refuses a config whose resolved values differ from the run's ``config.yaml``,
        naming the keys."""
        saved = with_schema_defaults(OmegaConf.to_container(OmegaConf.load(self.config_path)), str(self.config_path))
        differing = _differing_keys(_tables_by_name(saved), _tables_by_name(OmegaConf.to_container(cfg, resolve=True)))
        if differing:
            raise RunFolderError(f"{self.path}: the config differs from the run's {self.config_path} at {differing}")

    def start(self, cfg, resume: bool) -> None:
        """Claims the folder for ``cfg``: a fresh run needs a folder without a run; resuming
        needs the same resolved config as the run it continues."""
        resolved = OmegaConf.to_yaml(cfg, resolve=True)
        if resume:
            if not self.config_path.is_file():
                raise RunFolderError(f"{self.path}: nothing to resume (no config.yaml); start it without --resume")
            self.check_config(cfg)
        elif self.status_path.exists() or self.config_path.exists():
            state = (self.status() or {}).get("state", "unknown")
            raise RunFolderError(f"{self.path} already holds a run (state: {state}); pass --resume to continue "
                                 "it, or set run_dir to another folder")
        self.path.mkdir(parents=True, exist_ok=True)
        _atomic_write(self.config_path, resolved)
        self.write_status(state="running", pid=os.getpid())


def _tables_by_name(cfg: dict) -> dict:
    """``cfg`` with every in-distribution dataset's class table named (null = the format's
    own), so that a default written out, or left out, compares equal."""
    from selseg.data.formats import format_class_table

    data = cfg.get("data", {})
    for part in [data.get("in_dist", {}), *data.get("extra_in_dist", [])]:
        if "format" in part:
            part["class_table"] = format_class_table(part["format"], part.get("class_table")).name
    return cfg


def _differing_keys(a, b, prefix: str = "") -> list[str]:
    if isinstance(a, dict) and isinstance(b, dict):
        out: list[str] = []
        for key in sorted(set(a) | set(b), key=str):
            out += _differing_keys(a.get(key), b.get(key), f"{prefix}{key}.")
        return out
    if isinstance(a, (list, tuple)) and isinstance(b, (list, tuple)):
        a, b = list(a), list(b)
    return [] if a == b else [prefix.rstrip(".")]


def _atomic_write(path: Path, text: str) -> None:
    tmp = path.with_suffix(path.suffix + ".tmp")
    tmp.write_text(text)
    tmp.replace(path)
