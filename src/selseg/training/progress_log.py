"""Where a training is, for runs nobody watches (``nohup``, a script, a cluster job): a line on
stderr at each stage's start and every N steps or M seconds (step / total, losses, seconds a
step, ETA, peak memory), and the same step and ETA in ``status.json``."""

from __future__ import annotations

import resource
import sys
import time

import lightning as L

from selseg.training.run_folder import RunFolder


def peak_rss_mib() -> float:
    """Peak resident memory of this process and its finished children (MiB, Linux ru_maxrss)."""
    own = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    children = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss
    return max(own, children) / 1024.0


class ProgressLog(L.Callback):
    """``lines``: print the lines (default: when stderr is not a terminal, where Lightning's
    progress bar does not show); ``status.json`` gets ``step``, ``steps``, ``seconds_per_step``
    and ``eta_s`` at each report either way (rank 0 only)."""

    def __init__(self, run: RunFolder, stage: str, steps: int, every_n_steps: int = 50, every_s: float = 60.0,
                 lines: bool | None = None, stream=None) -> None:
        self.run, self.stage, self.steps = run, stage, steps
        self.every_n_steps, self.every_s = max(1, every_n_steps), every_s
        self.stream = stream or sys.stderr
        self.lines = (not self.stream.isatty()) if lines is None else lines
        self._start_time = self._start_step = self._last_time = self._last_step = None

    def on_train_start(self, trainer, pl_module) -> None:
        self._start_time = self._last_time = time.monotonic()
        self._start_step = self._last_step = trainer.global_step
        if trainer.is_global_zero and self.lines:
            # Lightning's own "Starting with N processes" is an INFO line, shown only with trainer.verbose
            ranks = (f", on {trainer.world_size} processes ({type(trainer.strategy).__name__})"
                     if trainer.world_size > 1 else "")
            print(f"selseg train: {self.stage} starts at step {trainer.global_step} of {self.steps} "
                  f"({self.run.path}){ranks}", file=self.stream, flush=True)

    def on_train_batch_end(self, trainer, pl_module, outputs, batch, batch_idx) -> None:
        step, now = trainer.global_step, time.monotonic()
        if not trainer.is_global_zero or self._start_time is None:
            return
        if step - self._last_step < self.every_n_steps and now - self._last_time < self.every_s and step < self.steps:
            return
        self._last_step, self._last_time = step, now
        done = step - self._start_step
        per_step = (now - self._start_time) / done if done else float("nan")
        eta = per_step * (self.steps - step) if done else float("nan")
        self.run.write_status(step=step, steps=self.steps, stage=self.stage,
                              seconds_per_step=round(per_step, 3) if done else None,
                              eta_s=round(eta, 1) if done else None)
        if self.lines:
            losses = {k.removeprefix("train/"): float(v) for k, v in trainer.callback_metrics.items()
                      if k.startswith("train/")}
            text = ", ".join(f"{k} {v:.4g}" for k, v in sorted(losses.items()))
            print(f"selseg train: {self.stage} step {step}/{self.steps} ({step / self.steps:.0%})"
                  + (f", {text}" if text else "") + f", {per_step:.2f} s/step, ETA {eta / 60:.1f} min, "
                  f"peak memory {peak_rss_mib() / 1024:.2f} GiB", file=self.stream, flush=True)
