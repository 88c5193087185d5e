"""The run folder: resolved config, status, checkpoints and logs of one training run.

Layout::

    RUN/config.yaml                  the resolved config
    RUN/status.json                  state (running | interrupted | failed | finished), pid, host,
                                     stages done, wall time
    RUN/.lock                        pid and host of the process training in the folder (while it does)
    RUN/class_stats.json             training-label pixel counts and the CE class weights
    RUN/checkpoints/STAGE/stepN.ckpt the newest rolling checkpoint of the stage in progress
    RUN/checkpoints/STAGE/last.ckpt  link to it
    RUN/checkpoints/STAGE/interrupted-stepN.ckpt   written when Ctrl-C / SIGTERM stopped the stage
    RUN/checkpoints/STAGE.ckpt       the weights a stage ended with

Every checkpoint is written atomically (``checkpoint_io.py``); a resumed stage continues from
the newest checkpoint of the stage that loads (:meth:`RunFolder.resume_checkpoint`).
    RUN/logs/STAGE/                  TensorBoard events
    RUN/logs/STAGE/attemptN/         metrics.csv (CSVLogger) of the N-th start of the stage
"""

from __future__ import annotations

import fcntl
import json
import os
import re
import socket
import warnings
from pathlib import Path

import torch
from omegaconf import OmegaConf

from selseg.config import with_schema_defaults
from selseg.files import TMP_MARK, atomic_write_text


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

    @property
    def lock_path(self) -> Path:
        return self.path / ".lock"

    def check_fresh(self) -> None:
        """A folder for a new run: absent, empty, or holding a run (which :meth:`start` refuses
        or resumes) or what a start that failed before claiming it left (the dataset scans, the
        frame cache, the lock) or empty folders (an experiment's emptied ``eval/``); a folder of
        other files (predictions, say) is a RunFolderError naming one of them."""
        if self.config_path.exists() or self.status_path.exists() or not self.path.is_dir():
            return
        others = sorted(p.name for p in self.path.iterdir() if p.name not in PRE_START_ENTRIES
                        and (not p.is_dir() or any(f.is_file() for f in p.rglob("*"))))  # empty folders hold nothing
        if others:
            raise RunFolderError(f"{self.path} holds {len(others)} entries ({others[0]}, ...) and no selseg run: "
                                 "train into a new or empty folder (run_dir / --run-dir)")

    def status(self) -> dict | None:
        """The status, with a "running" state whose process is gone (the folder's lock is free
        and its pid does not run here) reported as "interrupted" (``stale: true``): a run killed
        before it could say so."""
        if not self.status_path.is_file():
            return None
        try:
            status = json.loads(self.status_path.read_text())
        except json.JSONDecodeError as err:
            raise RunFolderError(f"{self.status_path}: not valid JSON ({err}); delete it to start the folder anew") from None
        if status.get("state") == "running" and self._running_process_gone(status):
            status.update(state="interrupted", stale=True)
        return status

    def _running_process_gone(self, status: dict) -> bool:
        pid, host = status.get("pid"), status.get("host")
        if getattr(self, "_lock_fd", None) is not None:  # we hold the folder: any other "running" process is gone
            return not (pid == os.getpid() and host == socket.gethostname())
        return not self.is_locked() and not _alive(pid, host)

    def write_status(self, **fields) -> None:
        status = self.status() or {}
        status.pop("stale", None)
        status.update(fields)
        atomic_write_text(self.status_path, json.dumps(status, indent=2))

    def acquire_lock(self) -> None:
        """Claims the folder for this process: an exclusive ``flock`` on ``RUN/.lock``, held
        until :meth:`release_lock` or the process's end (the kernel releases it when the process
        dies, however it dies); the file records the holder's pid and host for the message a
        second process gets."""
        self.path.mkdir(parents=True, exist_ok=True)
        fd = os.open(self.lock_path, os.O_CREAT | os.O_RDWR, 0o644)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            os.close(fd)
            try:
                holder = json.loads(self.lock_path.read_text() or "{}")
            except (OSError, json.JSONDecodeError):
                holder = {}
            raise RunFolderError(
                f"{self.path}: another selseg process (pid {holder.get('pid', '?')} on {holder.get('host', '?')}) is "
                "training in this folder; wait for it, or stop it (it saves a checkpoint on Ctrl-C / SIGTERM)") from None
        os.ftruncate(fd, 0)
        os.write(fd, json.dumps({"pid": os.getpid(), "host": socket.gethostname()}).encode())
        os.fsync(fd)
        self._lock_fd = fd

    def release_lock(self) -> None:
        fd = getattr(self, "_lock_fd", None)
        if fd is not None:
            self.lock_path.unlink(missing_ok=True)
            os.close(fd)  # closing releases the lock
            self._lock_fd = None

    def is_locked(self) -> bool:
        """Whether a process (this one included) holds the folder's lock."""
        if getattr(self, "_lock_fd", None) is not None:
            return True
        if not self.lock_path.exists():
            return False
        fd = os.open(self.lock_path, os.O_RDONLY)
        try:
            fcntl.flock(fd, fcntl.LOCK_SH | fcntl.LOCK_NB)
            return False
        except BlockingIOError:
            return True
        finally:
            os.close(fd)

    def stage_checkpoints(self, stage: str) -> list[tuple[int, Path]]:
        """(step, path) of the stage's rolling and interrupt checkpoints, newest first."""
        found = []
        for p in self.stage_dir(stage).glob("*.ckpt"):
            m = re.fullmatch(r"(?:interrupted-)?step(\d+)\.ckpt", p.name)
            if m and TMP_MARK not in p.name and p.is_file():
                found.append((int(m.group(1)), p))
        return sorted(found, key=lambda sp: (sp[0], sp[1].name.startswith("interrupted")), reverse=True)

    def resume_checkpoint(self, stage: str) -> Path | None:
        """The newest checkpoint of ``stage`` that loads (None when the stage has none); warns
        when ``last.ckpt`` points elsewhere or nowhere. Checkpoint files that all fail to load
        are an error, never a silent restart."""
        for tmp in self.stage_dir(stage).glob(f".*{TMP_MARK}*"):  # half-written by a killed process (we hold the lock)
            tmp.unlink()
        candidates = self.stage_checkpoints(stage)
        broken = []
        chosen = None
        for step, path in candidates:
            try:
                ckpt = torch.load(path, map_location="cpu", weights_only=True)
                if isinstance(ckpt, dict) and "state_dict" in ckpt and "global_step" in ckpt:
                    chosen = path
                    break
                broken.append(f"{path.name} (not a training checkpoint)")
            except Exception as err:  # a truncated or foreign file
                broken.append(f"{path.name} ({type(err).__name__})")
        if candidates and chosen is None:
            raise RunFolderError(f"{self.stage_dir(stage)}: no checkpoint of stage {stage!r} loads ({', '.join(broken)}); "
                                 "delete them to restart the stage from its first step")
        last = self.last_checkpoint(stage)
        # an interrupt checkpoint is newer than last.ckpt by design: no warning then
        if chosen is not None and not chosen.name.startswith("interrupted-") and (last.exists() or last.is_symlink()):
            target = last.resolve() if last.is_symlink() else last
            if not target.exists() or target.resolve() != chosen.resolve():
                warnings.warn(f"{last} points to {target.name if last.is_symlink() else 'itself'}"
                              f"{'' if target.exists() else ' (missing)'}; resuming from the newest checkpoint that "
                              f"loads, {chosen.name}" + (f" (skipped: {', '.join(broken)})" if broken else ""),
                              stacklevel=2)
        elif broken:
            warnings.warn(f"skipped checkpoints that do not load: {', '.join(broken)}", stacklevel=2)
        return chosen

    def is_finished(self) -> bool:
        status = self.status()
        return bool(status) and status.get("state") == "finished"

    def check_config(self, cfg) -> None:
        """Refuses a config whose resolved values differ from the run's ``config.yaml``,
        naming the keys."""
        differing = config_differences(OmegaConf.to_container(OmegaConf.load(self.config_path)), cfg,
                                       str(self.config_path))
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
        atomic_write_text(self.config_path, resolved)
        self.write_status(state="running", pid=os.getpid(), host=socket.gethostname())


def config_differences(saved: dict, cfg, source: str = "config") -> list[str]:
    """The keys at which a resolved config written by a run (``saved``: its ``config.yaml``, or
    the one an evaluation's manifest records) differs from ``cfg``; keys added to the schema
    since ``saved`` was written compare at their defaults."""
    saved = with_schema_defaults(saved, source)
    return _differing_keys(_tables_by_name(saved), _tables_by_name(OmegaConf.to_container(cfg, resolve=True)))


def _tables_by_name(cfg: dict) -> dict:
    """``cfg`` with every in-distribution dataset's class table named (null = the format's
    own), so that a default written out, or left out, compares equal."""
    from selseg.data.formats import format_class_table

    data = cfg.get("data", {})
    for part in [data.get("in_dist", {}), *data.get("extra_in_dist", [])]:
        if "format" in part:
            part["class_table"] = format_class_table(part["format"], part.get("class_table")).name
    return cfg


# what a run folder holds before its run starts (scanned while the config is checked)
PRE_START_ENTRIES = {"dataset_scans.json", "frame_cache", ".lock", "class_stats.json"}
# where the run is, not what it computes: a copied or moved run folder resumes where it lies
LOCATION_KEYS = {"run_dir"}
# how a run is shown, not what it computes: a resume may change them
PRESENTATION_KEYS = {"trainer.enable_progress_bar", "trainer.progress_every_n_steps", "trainer.progress_every_s",
                     "trainer.verbose"}
# how the training frames are read, not which frames or draws: a run started with loader workers
# (the CamVid configs before the frame cache) resumes without them
READING_KEYS = {"data.num_workers", "data.cache_frames"}


def _differing_keys(a, b, prefix: str = "") -> list[str]:
    if isinstance(a, dict) and isinstance(b, dict):
        out: list[str] = []
        for key in sorted(set(a) | set(b), key=str):
            out += _differing_keys(a.get(key), b.get(key), f"{prefix}{key}.")
        return out
    if isinstance(a, (list, tuple)) and isinstance(b, (list, tuple)):
        a, b = list(a), list(b)
    key = prefix.rstrip(".")
    return [] if a == b or key in PRESENTATION_KEYS or key in READING_KEYS or key in LOCATION_KEYS else [key]


def _alive(pid, host) -> bool:
    """Whether process ``pid`` runs on this host (False for another host: the lock says)."""
    if not isinstance(pid, int) or (host is not None and host != socket.gethostname()):
        return False
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True
