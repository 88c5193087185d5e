"""selseg: robust selective segmentation (segmentation + per-pixel OoD detection).

The public API::

    run = selseg.train("configs/camvid/oodcon_cutmix.yaml", run_dir="runs/try")
    result = selseg.evaluate_checkpoint(run.checkpoint, images=..., labels=...)
    selseg.predict(run.checkpoint, ["frame.png"], out="runs/pred", threshold=0.5)

See docs/api.md for a first example and every function. The names are imported on
first use, so that ``import selseg.conventions`` (or ``selseg --help``) does not load Lightning.
"""

from __future__ import annotations

import importlib

__version__ = "0.1.0"

_EXPORTS = {
    "selseg.api": ("ArgumentError", "BenchmarkResult", "ExportResult", "PredictionRun", "TrainOutcome", "VideoRun", "calibrate",
                   "compare", "evaluate_checkpoint", "export_onnx", "make_ood_testset", "make_shifted_testset",
                   "predict", "predict_video", "predict_videos", "preview_corruptions", "run_benchmark", "run_demo",
                   "select_for_labelling", "select_hardest", "train"),
    "selseg.config": ("ConfigError", "load_config", "packaged_config"),
    "selseg.deployment.predictor": ("FramePrediction", "Predictor"),
    "selseg.evaluation.calibration": ("Calibration",),
    "selseg.evaluation.result": ("EvaluationResult",),
    "selseg.losses.oodcon": ("oodcon_loss",),
    "selseg.model.checkpoint": ("CheckpointError", "CheckpointMeta", "load_checkpoint"),
    "selseg.model.segmenter": ("SelectiveSegmenter", "build_model"),
}
_MODULE_OF = {name: module for module, names in _EXPORTS.items() for name in names}

__all__ = ["__version__", *sorted(_MODULE_OF)]


def __getattr__(name: str):
    if name in _MODULE_OF:
        value = getattr(importlib.import_module(_MODULE_OF[name]), name)
        globals()[name] = value
        return value
    raise AttributeError(f"module 'selseg' has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(_MODULE_OF))
