"""One frame at a time, for a robot's perception node: uint8 RGB (H, W, 3) in, the segmentation,
the OoD probability, the rejection score and the rejected mask out, from an exported ONNX graph
(onnxruntime, graph optimisations on) or a checkpoint (PyTorch)."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
from selseg.conventions import DEFAULT_SCORER
from selseg.data.image_io import resized
from selseg.evaluation.scores import SCORERS


@dataclass
class FramePrediction:
    seg_ids: np.ndarray  # [H, W] uint8 train ids
    ood_probability: np.ndarray  # [H, W] float32, sigmoid of the OoD decoder
    score: np.ndarray  # [H, W] float32, the rejection score (higher = reject)
    rejected: np.ndarray | None  # [H, W] bool, score >= threshold; None without a threshold


class Predictor:
    """Holds the inference session; ``predictor(frame)`` -> :class:`FramePrediction`.

    Args:
        model: an ``.onnx`` graph written by ``selseg export`` (fp32 or int8) or a ``.ckpt``.
        score: the rejection scorer (any of selseg.evaluation.scores.SCORERS).
        threshold: reject pixels whose score is >= this (None: no rejected mask).
        size: (H, W) the network runs at (the outputs are resized back to the frame's size,
            nearest for the ids); None: the frame's own size.
        threads: onnxruntime / torch intra-op threads (None: their default).
    """

    def __init__(self, model: str | Path, *, score: str = DEFAULT_SCORER, threshold: float | None = None,
                 size: tuple[int, int] | None = None, threads: int | None = None) -> None:
        if score not in SCORERS:
            raise ValueError(f"score {score!r} is not one of {sorted(SCORERS)}")
        self.path, self.score_name, self.threshold, self.size = Path(model), score, threshold, size
        if self.path.suffix == ".onnx":
            import onnxruntime

            options = onnxruntime.SessionOptions()
            options.graph_optimization_level = onnxruntime.GraphOptimizationLevel.ORT_ENABLE_ALL
            if threads:
                options.intra_op_num_threads = threads
            self._session = onnxruntime.InferenceSession(str(self.path), options, providers=["CPUExecutionProvider"])
            self._network = None
        else:
            from selseg.model.checkpoint import load_checkpoint
            from selseg.model.deployed import DeployedSegmenter

            if threads:
                torch.set_num_threads(threads)
            network, _ = load_checkpoint(self.path)
            self._network, self._session = DeployedSegmenter(network).eval(), None

    def logits(self, images: np.ndarray) -> dict[str, torch.Tensor]:
        """``images`` float32 [B, 3, H, W] RGB in [0, 1] -> {"seg_logits", "ood_logits"} tensors."""
        if self._session is not None:
            seg, ood = self._session.run(None, {"images": images})
            return {"seg_logits": torch.from_numpy(seg), "ood_logits": torch.from_numpy(ood)}
        with torch.no_grad():
            seg, ood = self._network(torch.from_numpy(images))
        return {"seg_logits": seg, "ood_logits": ood}

    def __call__(self, frame: np.ndarray) -> FramePrediction:
        if frame.dtype != np.uint8 or frame.ndim != 3 or frame.shape[2] != 3:
            raise ValueError(f"a frame is uint8 RGB (H, W, 3), got {frame.dtype} {frame.shape}")
        h, w = frame.shape[:2]
        small = frame if self.size is None else resized(frame, self.size)
        images = (small.astype(np.float32) / 255.0).transpose(2, 0, 1)[None].copy()
        outputs = self.logits(images)
        ids = outputs["seg_logits"].argmax(1)[0].numpy().astype(np.uint8)
        ood = torch.sigmoid(outputs["ood_logits"][:, 0].float())[0].numpy()
        score = SCORERS[self.score_name](outputs)[0].numpy().astype(np.float32)
        if small is not frame:  # back to the frame's size
            ids, ood, score = resized(ids, (h, w), nearest=True), resized(ood, (h, w)), resized(score, (h, w))
        rejected = None if self.threshold is None else score >= self.threshold
        return FramePrediction(ids, ood.astype(np.float32), score, rejected)


class GraphNetwork(torch.nn.Module):
    """A Predictor's network as the evaluation loop expects one: uint8 (or [0, 1] float) RGB
    [B, 3, H, W] -> {"seg_logits", "ood_logits"}, so ``selseg.evaluation.evaluate`` measures
    an exported graph exactly as it measures the checkpoint."""

    def __init__(self, predictor: Predictor) -> None:
        super().__init__()
        self.predictor = predictor

    def forward(self, images: torch.Tensor, return_embeddings: bool = False) -> dict[str, torch.Tensor]:
        x = images.float() / 255.0 if images.dtype == torch.uint8 else images.float()
        return self.predictor.logits(x.contiguous().numpy())
