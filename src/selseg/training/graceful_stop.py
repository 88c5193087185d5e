"""Ctrl-C and SIGTERM stop a training at the end of the current step with a checkpoint of that
step, instead of killing it wherever it is (a second Ctrl-C stops at once)."""

from __future__ import annotations

import signal
import threading
from contextlib import contextmanager

import lightning as L

INTERRUPT_PREFIX = "interrupted-"


class GracefulStop(L.Callback):
    """Records SIGINT / SIGTERM while :meth:`handling_signals` is active; at the end of the
    step in progress it saves ``interrupted-stepN.ckpt`` in ``dirpath`` and stops the trainer.
    ``signal_received`` says which signal came, ``saved`` where the checkpoint went.

    The handlers are installed around ``Trainer.fit`` by the caller (not in a hook: Lightning
    saves and restores the handlers it finds when fit starts, so ones installed in a hook would
    outlive the fit)."""

    def __init__(self, dirpath) -> None:
        self.dirpath = dirpath
        self.signal_received: int | None = None
        self.saved: str | None = None

    def _handler(self, signum, frame) -> None:
        if self.signal_received is not None and signum == signal.SIGINT:
            raise KeyboardInterrupt  # the second Ctrl-C: stop now
        self.signal_received = signum

    @contextmanager
    def handling_signals(self):
        if threading.current_thread() is not threading.main_thread():
            yield self
            return
        previous = {sig: signal.getsignal(sig) for sig in (signal.SIGINT, signal.SIGTERM)}
        for sig in previous:
            signal.signal(sig, self._handler)
        try:
            yield self
        finally:
            for sig, handler in previous.items():
                signal.signal(sig, handler)

    def _save(self, trainer) -> None:
        self.saved = f"{self.dirpath}/{INTERRUPT_PREFIX}step{trainer.global_step}.ckpt"
        trainer.save_checkpoint(self.saved)

    def on_train_batch_end(self, trainer, pl_module, outputs, batch, batch_idx) -> None:
        if self.signal_received is not None and self.saved is None:
            self._save(trainer)
            trainer.should_stop = True

    def on_exception(self, trainer, pl_module, exception) -> None:
        # Lightning's own SIGTERM exit can come from inside a validation, before a step ended:
        # the weights are those of the last finished step, so save them
        if self.signal_received is not None and self.saved is None and not isinstance(exception, KeyboardInterrupt):
            self._save(trainer)
