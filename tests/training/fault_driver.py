"""A training run in its own process, for tests/training/test_faults.py: trains the demo's two
stages on tiny generated data and can kill itself (SIGKILL, no cleanup) before a given step or
in the middle of the N-th checkpoint write, or send itself SIGTERM before a given step.

    python -m tests.training.fault_driver RUN ID_ROOT OOD_ROOT [--resume] [--kill-at-step K]
        [--kill-in-save N] [--sigterm-at-step K] [--wait-at-step K --go FILE]
"""

from __future__ import annotations

import argparse
import io
import os
import signal
import sys
import time
from importlib import resources
from pathlib import Path

import lightning as L


class SignalAt(L.Callback):
    def __init__(self, step: int, signum: int) -> None:
        self.step, self.signum = step, signum

    def on_train_batch_start(self, trainer, *args) -> None:
        if trainer.global_step == self.step and trainer.state.stage == "train" and self.signum:
            signum, self.signum = self.signum, 0  # once
            os.kill(os.getpid(), signum)


class WaitAt(L.Callback):
    """Holds the training before ``step`` until ``path`` exists (at most 600 s)."""

    def __init__(self, step: int, path: Path) -> None:
        self.step, self.path = step, path

    def on_train_batch_start(self, trainer, *args) -> None:
        deadline = time.time() + 600
        while trainer.global_step == self.step and not self.path.exists() and time.time() < deadline:
            time.sleep(0.1)


def kill_in_save(n: int) -> None:
    """The n-th checkpoint write (1-based) stops half-way through its bytes, by SIGKILL."""
    import torch

    from selseg.training import checkpoint_io

    real_save, calls = torch.save, [0]

    def save(obj, f, *args, **kwargs):
        calls[0] += 1
        if calls[0] != n:
            return real_save(obj, f, *args, **kwargs)
        buffer = io.BytesIO()
        real_save(obj, buffer)
        f.write(buffer.getvalue()[: len(buffer.getvalue()) // 2])
        f.flush()
        os.kill(os.getpid(), signal.SIGKILL)

    checkpoint_io.torch = type("torch_shim", (), {"save": staticmethod(save)})


def main() -> int:
    p = argparse.ArgumentParser()
    p.add_argument("run")
    p.add_argument("id_root")
    p.add_argument("ood_root")
    p.add_argument("--resume", action="store_true")
    p.add_argument("--kill-at-step", type=int)
    p.add_argument("--kill-in-save", type=int)
    p.add_argument("--sigterm-at-step", type=int)
    p.add_argument("--wait-at-step", type=int, help="hold the training before this step until --go exists")
    p.add_argument("--go", type=Path)
    args = p.parse_args()
    from selseg.config import load_config
    from selseg.training.runner import TrainingInterrupted, train
    from tests.fakedata import tiny_overrides

    run = Path(args.run)
    overrides = tiny_overrides(run.parent, Path(args.id_root), Path(args.ood_root), (6, 2)) + [
        f"run_dir={run}", "evaluation.enabled=false", "data.num_workers=0", "trainer.accelerator=cpu"]
    cfg = load_config(resources.files("selseg") / "configs" / "demo.yaml", overrides)
    callbacks = []
    if args.kill_at_step is not None:
        callbacks.append(SignalAt(args.kill_at_step, signal.SIGKILL))
    if args.sigterm_at_step is not None:
        callbacks.append(SignalAt(args.sigterm_at_step, signal.SIGTERM))
    if args.wait_at_step is not None:
        callbacks.append(WaitAt(args.wait_at_step, args.go))
    if args.kill_in_save is not None:
        kill_in_save(args.kill_in_save)
    try:
        train(cfg, resume=args.resume, callbacks=callbacks)
    except TrainingInterrupted as err:
        print(f"interrupted: {err}", file=sys.stderr)
        return 128 + (err.signum or 2)
    return 0


if __name__ == "__main__":
    sys.exit(main())
