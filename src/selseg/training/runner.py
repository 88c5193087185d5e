"""Runs the stages of an experiment config, in order, in one run folder."""

from __future__ import annotations

import contextlib
import json
import logging
import sys
import time
import warnings
from dataclasses import dataclass
from pathlib import Path

import lightning as L
import torch
from lightning.pytorch.callbacks import LearningRateMonitor, ModelCheckpoint
from lightning.pytorch.loggers import CSVLogger, TensorBoardLogger
from lightning.pytorch.utilities import rank_zero_only

from selseg.augmentation import build_augmentation
from selseg.config import to_dict
from selseg.data.datamodule import SelSegDataModule
from selseg.data.scan_cache import SCANS_FILE
from selseg.losses.criterion import Criterion
from selseg.losses.weighted_ce import enet_class_weights
from selseg.data.class_table import same_classes
from selseg.model.checkpoint import (CHECKPOINT_VERSION, CheckpointError, checkpoint_meta, load_model_weights,
                                     load_weights, model_from_config, read_checkpoint)
from selseg.training.checkpoint_io import AtomicCheckpointIO
from selseg.training.graceful_stop import INTERRUPT_PREFIX, GracefulStop
from selseg.training.module import SelSegModule
from selseg.training.stage_reuse import check_reusable
from selseg.training.progress_log import ProgressLog, peak_rss_mib
from selseg.training.run_folder import RunFolder

FRAME_CACHE = "frame_cache"  # the run folder's decoded training frames (selseg.data.frame_cache)


@dataclass
class TrainResult:
    run: RunFolder
    model: torch.nn.Module
    datamodule: SelSegDataModule
    wall_time_s: float


def is_global_zero() -> bool:
    """False in the processes that DDP launches for ranks > 0 (they re-run the command)."""
    return getattr(rank_zero_only, "rank", 0) == 0


class WallTimeHeartbeat(L.Callback):
    """Records the run's wall time in ``status.json`` whenever a checkpoint is saved, so a run
    that is killed (not interrupted cleanly) and resumed still counts its earlier attempts,
    up to the checkpoint it resumes from."""

    def __init__(self, run: RunFolder, stage: str, elapsed) -> None:
        self.run, self.stage, self.elapsed = run, stage, elapsed

    def on_save_checkpoint(self, trainer, pl_module, checkpoint) -> None:
        if trainer.is_global_zero:
            self.run.write_status(wall_time_s=self.elapsed(), stage=self.stage, step=trainer.global_step)


def _trainer(cfg, stage_name: str, stage, run: RunFolder, callbacks: list) -> L.Trainer:
    t = cfg.trainer
    checkpoints = ModelCheckpoint(dirpath=run.stage_dir(stage_name), filename="step{step}", auto_insert_metric_name=False,
                                  every_n_train_steps=stage.checkpoint_every_n_steps, save_last="link", save_top_k=1)
    # one CSV folder per attempt: Lightning's CSVLogger rewrites metrics.csv on resume
    attempt = len(list((run.log_dir() / stage_name).glob("attempt*")))
    loggers = [CSVLogger(run.log_dir(), name=stage_name, version=f"attempt{attempt}"),
               TensorBoardLogger(run.log_dir(), name=stage_name, version="", default_hp_metric=False)]
    val = ({"val_check_interval": stage.val_every_n_steps, "check_val_every_n_epoch": None}
           if stage.val_every_n_steps else {})
    validated = cfg.data.in_dist.val_split is not None  # no split: no validation loop
    return L.Trainer(accelerator=t.accelerator, devices=t.devices, num_nodes=t.num_nodes, strategy=t.strategy,
                     sync_batchnorm=t.sync_batchnorm, precision=t.precision,
                     max_steps=stage.max_steps, max_epochs=-1, log_every_n_steps=t.log_every_n_steps,
                     limit_val_batches=t.limit_val_batches if validated else 0, deterministic=t.deterministic,
                     # not a terminal (a log file, nohup, a cluster job): ProgressLog's lines instead of the bar's redraws
                     enable_progress_bar=t.enable_progress_bar and sys.stderr.isatty(), num_sanity_val_steps=int(validated),
                     enable_model_summary=t.verbose,
                     callbacks=[checkpoints, LearningRateMonitor("step"), *callbacks], logger=loggers,
                     default_root_dir=run.path, plugins=[AtomicCheckpointIO()], **val)


_DEPENDENCY_LOGGERS = ("lightning.pytorch", "lightning.fabric")


@contextlib.contextmanager
def _dependency_notes(verbose: bool):
    """Lightning's INFO lines ("GPU available: False", its litlogger tip, the limit_val_batches
    note) only with ``trainer.verbose``: without it a run's log holds our progress lines and the
    warnings that matter, and the levels are put back afterwards."""
    loggers = [logging.getLogger(name) for name in _DEPENDENCY_LOGGERS]
    levels = [logger.level for logger in loggers]
    if not verbose:
        for logger in loggers:
            logger.setLevel(max(logger.getEffectiveLevel(), logging.WARNING))
    try:
        yield
    finally:
        for logger, level in zip(loggers, levels):
            logger.setLevel(level)


class TrainingInterrupted(KeyboardInterrupt):
    """A stage stopped before its last step (Ctrl-C, SIGTERM, or a callback that stopped it);
    its checkpoint of the step it reached is in the run folder: ``--resume`` continues."""

    def __init__(self, message: str, signum: int | None = None) -> None:
        super().__init__(message)
        self.signum = signum


def _stopped(stage: str, step: int, steps: int, stop: GracefulStop, err: BaseException | None = None) -> str:
    if stop.saved:
        how = f" by signal {stop.signal_received} (checkpoint {Path(stop.saved).name})"
    else:
        how = f" ({type(err).__name__}: no checkpoint of this step)" if err is not None else ""
    return f"stage {stage!r} stopped at step {step} of {steps}{how}; continue with --resume"


def _resume_point(run: RunFolder, stage_name: str) -> Path | None:
    chosen = run.resume_checkpoint(stage_name)
    if chosen is None and (run.log_dir() / stage_name).is_dir():
        warnings.warn(f"{run.stage_dir(stage_name)}: stage {stage_name!r} was started but wrote no checkpoint: it "
                      "restarts at its first step", stacklevel=2)
    return chosen


def train(cfg, resume: bool = False, callbacks: list | None = None) -> TrainResult:
    """Trains every stage of ``cfg`` (an ExperimentConfig) in ``cfg.run_dir``.

    ``callbacks`` are extra Lightning callbacks given to every stage's Trainer.
    Stages already finished in the run folder are skipped on ``resume`` (their weights are
    loaded); the stage in progress continues from its newest checkpoint that loads. The folder
    is locked while this process trains in it; Ctrl-C / SIGTERM stop at the end of the step
    with a checkpoint (:class:`TrainingInterrupted`), any other failure marks the run
    ``failed`` with its error.
    """
    start = time.time()
    run = RunFolder(cfg.run_dir)
    # Everything that can fail on user input fails here, before the run folder is claimed.
    # Rank 0 scans the datasets; DDP's later ranks (and a resumed run) read its record of them.
    datamodule = SelSegDataModule(cfg.data, scans_from=run.path / SCANS_FILE, cache_dir=run.path / FRAME_CACHE)
    class_weights = enet_class_weights(datamodule.class_pixel_counts)
    L.seed_everything(cfg.seed, workers=True, verbose=False)  # the initial weights follow the seed
    for name, stage in cfg.stages.items():
        if stage.weights_from:
            check_reusable(to_dict(cfg), name, stage.weights_from)
    model = model_from_config(cfg.model, datamodule.network_table.num_classes)
    if cfg.model.init_checkpoint:
        load_initial_weights(model, cfg.model.init_checkpoint, datamodule.network_table)
    if cfg.model.channels_last:
        model = model.to(memory_format=torch.channels_last)
    leader = is_global_zero()
    if leader:  # ranks > 0 only train; the run folder, its lock and its status are rank 0's
        run.acquire_lock()
    try:
        if leader:
            run.start(cfg, resume)
            datamodule.scans.write(run.path)
            (run.path / "class_stats.json").write_text(json.dumps(
                {"class_names": datamodule.training_id_names, "pixel_counts": datamodule.class_pixel_counts.tolist(),
                 "enet_weights": class_weights.tolist()}, indent=2))
        return _train_stages(cfg, run, model, datamodule, class_weights, resume, callbacks or [], start, leader)
    finally:
        if leader:
            run.release_lock()


def load_initial_weights(model: torch.nn.Module, path: str | Path, network_table) -> None:
    """``model.init_checkpoint``: the network weights of a selseg checkpoint of the same
    network in the same class table, loaded before the first stage."""
    checkpoint = read_checkpoint(path)
    meta = checkpoint_meta(checkpoint, path)
    if not same_classes(meta.class_table, network_table):
        raise CheckpointError(f"model.init_checkpoint {path}: its network segments the classes of "
                              f"{meta.class_table.name!r} {list(meta.class_names)}, this run's network those of "
                              f"{network_table.name!r} {list(network_table.class_names)} (data.label_map trains a "
                              "network through a class map)")
    try:
        load_weights(model, checkpoint, path)
    except CheckpointError as err:
        theirs = meta.config.get("model", {})
        raise CheckpointError(f"model.init_checkpoint {err} (it is a {theirs.get('backbone')} at output stride "
                              f"{theirs.get('output_stride', 8)}: model.* must describe the same network)") from None


def stage_module(cfg, stage_name: str, model, datamodule, class_weights, metadata: dict | None = None) -> SelSegModule:
    """The LightningModule that trains stage ``stage_name`` of ``cfg`` (its losses, augmentation,
    trainable parts and optimiser settings); ``metadata`` goes into its checkpoints."""
    stage = cfg.stages[stage_name]
    return SelSegModule(
        model, Criterion(dict(stage.losses), class_weights, cfg.loss.temperature, cfg.loss.rejection_ratio,
                         cfg.loss.max_vectors, cfg.loss.implementation, cfg.loss.gather_across_ranks,
                         label_groups=datamodule.label_groups.groups),
        build_augmentation(cfg.augmentation, stage.corruption), list(stage.trainable), lr=stage.lr,
        weight_decay=stage.weight_decay, max_steps=stage.max_steps, lr_schedule=stage.lr_schedule,
        void_is_ood=cfg.data.void_is_ood, num_classes=datamodule.class_table.num_classes,
        metadata={**(metadata or {}), "stage": stage_name}, channels_last=cfg.model.channels_last,
        compile=cfg.trainer.compile, encoder_lr_factor=stage.encoder_lr_factor, class_map=datamodule.class_map)


def _train_stages(cfg, run: RunFolder, model, datamodule, class_weights, resume: bool, callbacks: list,
                  start: float, leader: bool) -> TrainResult:
    L.seed_everything(cfg.seed, workers=True, verbose=False)
    metadata = {"class_table": datamodule.network_table.to_dict(), "config": to_dict(cfg), "selseg_checkpoint_version": CHECKPOINT_VERSION}
    previous = (run.status() or {}) if resume else {}
    done = list(previous.get("stages_done", []))

    def elapsed() -> float:  # wall time of this run, earlier attempts included
        return round(float(previous.get("wall_time_s", 0.0)) + time.time() - start, 1)

    for stage_name, stage in cfg.stages.items():
        final = run.stage_checkpoint(stage_name)
        if stage.weights_from:  # trained by another run with the same settings (checked in train)
            load_model_weights(model, stage.weights_from)
            if stage_name not in done:
                done.append(stage_name)
                if leader:
                    run.write_status(stages_done=done)
            continue
        if resume and stage_name in done and final.is_file():
            load_model_weights(model, final)
            continue
        stop = GracefulStop(run.stage_dir(stage_name))
        trainer = None
        try:
            module = stage_module(cfg, stage_name, model, datamodule, class_weights, metadata)
            progress = ProgressLog(run, stage_name, stage.max_steps, cfg.trainer.progress_every_n_steps,
                                   cfg.trainer.progress_every_s)
            with _dependency_notes(cfg.trainer.verbose):
                trainer = _trainer(cfg, stage_name, stage, run, [WallTimeHeartbeat(run, stage_name, elapsed), stop,
                                                                 progress, *callbacks])
            resume_from = _resume_point(run, stage_name) if resume else None
            with warnings.catch_warnings(), stop.handling_signals(), _dependency_notes(cfg.trainer.verbose):
                # frozen parts are in eval mode on purpose (their BatchNorm statistics stay fixed)
                warnings.filterwarnings("ignore", message=r".*module\(s\) in eval mode at the start of training.*")
                # an epoch of a few labelled frames is shorter than the logging interval: the steps are
                # still logged every log_every_n_steps (Lightning counts them across epochs)
                warnings.filterwarnings("ignore", message=r".*smaller than the logging interval.*")
                if not cfg.trainer.verbose:  # the dependencies' deprecation notes, not the run's
                    warnings.filterwarnings("ignore", category=DeprecationWarning)
                    warnings.filterwarnings("ignore", category=FutureWarning)
                    warnings.filterwarnings("ignore", message=r".*isinstance\(treespec, LeafSpec\).*")
                trainer.fit(module, datamodule=datamodule, ckpt_path=resume_from, weights_only=True)
            finished = not trainer.interrupted and trainer.global_step >= stage.max_steps
            if finished:
                trainer.save_checkpoint(final, weights_only=False)  # collective: every rank calls it
        except (KeyboardInterrupt, SystemExit) as err:  # a second Ctrl-C; Lightning's own exit on SIGINT / SIGTERM
            step = trainer.global_step if trainer is not None else 0
            if leader:
                run.write_status(state="interrupted", stage=stage_name, step=step, wall_time_s=elapsed())
            raise TrainingInterrupted(_stopped(stage_name, step, stage.max_steps, stop, err),
                                      stop.signal_received) from None
        except BaseException as err:
            if leader:
                run.write_status(state="failed", stage=stage_name, step=trainer.global_step if trainer else 0,
                                 wall_time_s=elapsed(), error=f"{type(err).__name__}: {err}"[:500])
            raise
        if finished:
            done.append(stage_name)
            if leader:
                for _, path in run.stage_checkpoints(stage_name):  # selseg's own interrupt checkpoints
                    if path.name.startswith(INTERRUPT_PREFIX):
                        path.unlink()
                run.write_status(stages_done=done)
        if not finished or stop.signal_received is not None:  # a signal in the stage's last step stops here
            if leader:
                run.write_status(state="interrupted", stage=stage_name, step=trainer.global_step, wall_time_s=elapsed())
            message = (f"stopped by signal {stop.signal_received} after stage {stage_name!r} finished; continue with "
                       "--resume" if finished else _stopped(stage_name, trainer.global_step, stage.max_steps, stop))
            raise TrainingInterrupted(message, stop.signal_received)
    wall_time = elapsed()  # read once: the status and the result must report the same figure
    if leader:
        run.write_status(state="finished", wall_time_s=wall_time, peak_rss_mib=round(peak_rss_mib(), 1))
    return TrainResult(run, model, datamodule, wall_time)
