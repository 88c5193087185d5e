"""Training from a config (every stage, then the evaluation and report), and the demo."""

from __future__ import annotations

import shutil
from dataclasses import dataclass
from importlib import resources
from pathlib import Path

from omegaconf import DictConfig

from selseg.config import apply_overrides, load_config
from selseg.data.synthetic import write_ood_photos, write_street_dataset
from selseg.evaluation.report import write_report
from selseg.evaluation.result import EvaluationResult
from selseg.model.class_mapped import ClassMappedModel
from selseg.progress import ProgressCallback
from selseg.api.paths import check_input_file, check_output_folder
from selseg.training.run_folder import RunFolder, RunFolderError
from selseg.training.runner import is_global_zero
from selseg.training.runner import train as train_stages

DEMO_MARKER = ".selseg-demo"


@dataclass
class TrainOutcome:
    """A finished run: its folder, the checkpoint of its last stage, its evaluation (None when
    not evaluated) and its wall time (earlier attempts of a resumed run included)."""

    run_dir: Path
    checkpoint: Path
    metrics: EvaluationResult | None
    wall_time_s: float
    already_finished: bool = False  # resumed a finished run: nothing was trained or written


def train(config: str | Path | DictConfig, *, overrides: list[str] = (), run_dir: str | Path | None = None,
          resume: bool = False, evaluate: bool = True, progress: ProgressCallback | None = None) -> TrainOutcome:
    """Trains every stage of an experiment config (a YAML file, or one loaded with
    :func:`selseg.config.load_config`) in its run folder, then, when ``evaluate`` and the
    config's ``evaluation.enabled``, evaluates it (``metrics.json``, ``report.md``, figures).

    Args:
        overrides: ``key=value`` config overrides, e.g. ``"stages.stage1.max_steps=100"``.
        run_dir: the run folder (overrides the config's ``run_dir``).
        resume: continue the run in the run folder (finished stages are kept).
        progress: ``progress(what, done, total)`` during the evaluation (training shows
            Lightning's own progress bar when ``trainer.enable_progress_bar``).
    """
    overrides = [*overrides, *([f"run_dir={run_dir}"] if run_dir is not None else [])]
    if isinstance(config, DictConfig):
        cfg = apply_overrides(config, list(overrides))
    else:
        check_input_file(config, "config", "YAML config")
        cfg = load_config(config, list(overrides))
    check_output_folder(cfg.run_dir, "run_dir")
    run = RunFolder(cfg.run_dir)
    if not resume:
        run.check_fresh()
    status = run.status() or {}
    if resume and status.get("state") == "finished" and is_global_zero():
        # nothing to do: the run is left exactly as it is (same config, or refused)
        run.check_config(cfg)
        final = run.stage_checkpoint(list(cfg.stages)[-1])
        metrics = EvaluationResult.read(run.path) if (run.path / "metrics.json").is_file() else None
        return TrainOutcome(run.path, final, metrics, status.get("wall_time_s", 0.0), already_finished=True)
    result = train_stages(cfg, resume=resume)
    run = result.run
    checkpoint = run.stage_checkpoint(list(cfg.stages)[-1])
    metrics = None
    if evaluate and cfg.evaluation.enabled and is_global_zero():
        model = result.model  # scored in the labels' classes (data.label_map: its grouped probabilities)
        if result.datamodule.class_map is not None:
            model = ClassMappedModel(model, result.datamodule.class_map)
        metrics = write_report(cfg, model, run.path, result.datamodule.class_table, result.wall_time_s,
                               loss_csvs={s: run.metrics_csvs(s) for s in cfg.stages}, status=run.status(),
                               progress=progress)
    return TrainOutcome(run.path, checkpoint, metrics, result.wall_time_s)


def run_demo(out: str | Path = "runs/demo", *, overrides: list[str] = (),
             progress: ProgressCallback | None = None) -> TrainOutcome:
    """Generates the embedded dataset under ``out/data`` and trains and evaluates the demo
    config there. An earlier demo in ``out`` (a folder with selseg's demo marker) is replaced;
    any other non-empty folder is refused, never deleted."""
    out = check_output_folder(out)
    data = out / "data"
    marker = out / DEMO_MARKER
    if out.exists() and any(out.iterdir()):
        if not marker.is_file():
            raise RunFolderError(f"{out} is not empty and was not written by selseg demo: choose another --out "
                                 "(selseg deletes only the demo folders it made)")
        shutil.rmtree(out)
    out.mkdir(parents=True, exist_ok=True)
    marker.write_text("written by selseg demo: `selseg demo` replaces this folder\n")
    write_street_dataset(data / "streets", {"train": 160, "val": 24, "test": 32}, size=(96, 128), seed=0)
    write_ood_photos(data / "ood")
    config = resources.files("selseg") / "configs" / "demo.yaml"
    with resources.as_file(config) as path:
        return train(path, overrides=[f"data.in_dist.root={data / 'streets'}", f"data.ood.root={data / 'ood'}",
                                      f"run_dir={out}", *overrides], progress=progress)
