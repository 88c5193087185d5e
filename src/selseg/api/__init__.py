"""The application layer: what every ``selseg`` command does, as functions to call from Python.

Keyword-only options, ``Path``-or-``str`` arguments, typed results; errors name the argument.
Long jobs take ``progress(what, done, total)`` and print nothing.
"""

from selseg.api.arguments import ArgumentError
from selseg.api.benchmark import BenchmarkResult, run_benchmark
from selseg.api.comparison import compare
from selseg.api.evaluation import calibrate, evaluate_checkpoint
from selseg.api.export import ExportResult, export_onnx
from selseg.api.prediction import PredictionRun, VideoRun, predict, predict_video, predict_videos
from selseg.api.hardest import select_hardest
from selseg.api.labelling import select_for_labelling
from selseg.api.testsets import make_ood_testset, make_shifted_testset, preview_corruptions
from selseg.api.training import TrainOutcome, run_demo, train

__all__ = ["ArgumentError", "BenchmarkResult", "ExportResult", "PredictionRun", "TrainOutcome", "VideoRun", "calibrate", "compare",
           "evaluate_checkpoint", "export_onnx", "make_ood_testset", "make_shifted_testset", "predict", "predict_video", "predict_videos",
           "preview_corruptions", "run_benchmark", "run_demo", "select_for_labelling", "select_hardest", "train"]
