"""Ctrl-C and SIGTERM stop a training at the end of the current step with a checkpoint of that
step, instead of killing it wherever it is (a second Ctrl-C stops at once)."""

from __future__ import annotations

import signal
import threading

import lightning as L


class GracefulStop(L.Callback):
    """Installs SIGINT / SIGTERM handlers for the duration of a fit (main thread only). On a
    signal, the step in progress finishes, a checkpoint ``interrupted-stepN.ckpt`` is saved in
    ``dirpath`` and the trainer stops; ``signal_received`` says which signal it was."""

    def __init__(self, dirpath) -> None:
        self.dirpath = dirpath
        self.signal_received: int | None = None
        self.saved = None
        self._previous: dict[int, object] = {}

    def _handler(self, signum, frame) -> None:
        if self.signal_received is not None and signum == signal.SIGINT:
            raise KeyboardInterrupt  # the second Ctrl-C: stop now
        self.signal_received = signum

    def on_fit_start(self, trainer, pl_module) -> None:
        if threading.current_thread() is not threading.main_thread():
            return
        for sig in (signal.SIGINT, signal.SIGTERM):
            self._previous[sig] = signal.getsignal(sig)
            signal.signal(sig, self._handler)

    def on_train_batch_end(self, trainer, pl_module, outputs, batch, batch_idx) -> None:
        if self.signal_received is None or trainer.should_stop:
            return
        self.saved = f"{self.dirpath}/interrupted-step{trainer.global_step}.ckpt"
        trainer.save_checkpoint(self.saved)
        trainer.should_stop = True

    def _restore(self) -> None:
        for sig, handler in self._previous.items():
            signal.signal(sig, handler)
        self._previous = {}

    def on_fit_end(self, trainer, pl_module) -> None:
        self._restore()

    def on_exception(self, trainer, pl_module, exception) -> None:
        self._restore()
