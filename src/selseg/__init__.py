"""selseg: robust selective segmentation (segmentation + per-pixel OoD detection).

The public API::

    run = selseg.train("configs/camvid/oodcon_cutmix.yaml", run_dir="runs/try")
    result = selseg.evaluate_checkpoint(run.checkpoint, images=..., labels=...)
    selseg.predict(run.checkpoint, ["frame.png"], out="runs/pred", threshold=0.5)

See README.md ("Python API") for every function.
"""

__version__ = "0.1.0"

from selseg.api import (ArgumentError, ExportResult, PredictionRun, TrainOutcome, calibrate, compare,
                        evaluate_checkpoint, export_onnx, make_ood_testset, predict, run_demo, select_hardest, train)
from selseg.config import ConfigError, load_config, packaged_config
from selseg.evaluation.calibration import Calibration
from selseg.evaluation.result import EvaluationResult
from selseg.losses.oodcon import oodcon_loss
from selseg.model.checkpoint import CheckpointError, CheckpointMeta, load_checkpoint
from selseg.model.segmenter import SelectiveSegmenter, build_model

__all__ = ["ArgumentError", "Calibration", "CheckpointError", "CheckpointMeta", "ConfigError", "EvaluationResult",
           "ExportResult", "PredictionRun", "SelectiveSegmenter", "TrainOutcome", "__version__", "build_model",
           "calibrate", "compare", "evaluate_checkpoint", "export_onnx", "load_checkpoint", "load_config",
           "make_ood_testset", "oodcon_loss", "packaged_config", "predict", "run_demo", "select_hardest", "train"]
