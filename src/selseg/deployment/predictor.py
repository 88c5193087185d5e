"""One frame at a time, for a robot's perception node: uint8 RGB (H, W, 3) in, the segmentation,
the OoD probability, the rejection score and the rejected mask out, from an exported ONNX graph
(onnxruntime, graph optimisations on) or a checkpoint (PyTorch). ``selseg predict`` segments
image files and videos through it."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F

from selseg.conventions import DEFAULT_SCORER
from selseg.data.class_table import ClassTable, same_classes
from selseg.data.image_io import resized
from selseg.deployment.graph_metadata import GraphError, graph_class_table
from selseg.evaluation.classwise import CLASSWISE_BASES, base_of, classwise_scores, is_classwise
from selseg.evaluation.scores import ALL_SCORERS, NATIVE_SCORERS, SCORERS


@dataclass
class FramePrediction:
    seg_ids: np.ndarray  # [H, W] uint8 train ids
    ood_probability: np.ndarray  # [H, W] float32, sigmoid of the OoD decoder
    score: np.ndarray  # [H, W] float32, the rejection score (higher = reject)
    rejected: np.ndarray | None  # [H, W] bool, score >= threshold; None without a threshold


class Predictor:
    """Holds the inference session; ``predictor(frame)`` -> :class:`FramePrediction`.

    Args:
        model: an ``.onnx`` graph written by ``selseg export`` (fp32 or int8), a ``.ckpt``, a
            weights file or a shipped network's name (``selseg models``).
        score: the rejection scorer (any of selseg.evaluation.scores.SCORERS, or a classwise one,
            ``NAME_classwise``, with its ``class_cdf``).
        threshold: reject pixels whose score is >= this (None: no rejected mask).
        size: (H, W) the network runs at: the frame is resized to it (bilinear, as
            :func:`selseg.data.image_io.resized`) and the logits are resized back to the frame's
            size (bilinear) before the ids and scores are taken; None: the frame's own size.
        threads: onnxruntime / torch intra-op threads (None: their default).
        upsample: how the outputs get back to the frame's size when ``size`` differs from it:
            ``"logits"`` (every class's logits bilinear, then ids and scores: the accurate way,
            its cost grows with classes x camera pixels) or ``"outputs"`` (ids and scores taken at
            the network's size, then the ids nearest and the score and OoD probability bilinear:
            two channels to resize whatever the class count, blockier class borders).
        class_cdf: for a classwise ``score``, its per-class CDFs [K, bins] from the validation set
            (``Calibration.class_cdfs()[score]``; selseg.evaluation.classwise).
        class_map: segment in this map's target table (:class:`~selseg.data.class_map.ClassMap`:
            each group's probabilities summed, after the logits are back at the frame's size);
            the ``*_native`` scores need it.

    ``class_table`` names and colours the ids: the checkpoint's, or the one ``selseg export``
    writes into the graph's metadata (with ``class_map``, the map's target table).
    """

    def __init__(self, model: str | Path, *, score: str = DEFAULT_SCORER, threshold: float | None = None,
                 size: tuple[int, int] | None = None, threads: int | None = None, upsample: str = "logits",
                 class_cdf: torch.Tensor | None = None, class_map=None) -> None:
        if score not in ALL_SCORERS and not is_classwise(score):
            raise ValueError(f"score {score!r} is not one of {sorted(ALL_SCORERS)}, or NAME_classwise for NAME in "
                             f"{list(CLASSWISE_BASES)}")
        if score in NATIVE_SCORERS and class_map is None:
            raise ValueError(f"score {score!r} is a softmax score before a class map groups the classes: give class_map")
        self._base = base_of(score) if is_classwise(score) else None
        if self._base is not None and class_cdf is None:
            raise ValueError(f"score {score!r} ranks within the predicted classes: give its class_cdf (from the "
                             "calibration: Calibration.class_cdfs())")
        if self._base is None and class_cdf is not None:
            raise ValueError(f"class_cdf is for a classwise score (NAME_classwise), not {score!r}")
        self.class_cdf = class_cdf
        if upsample not in ("logits", "outputs"):
            raise ValueError(f"upsample {upsample!r} is not 'logits' or 'outputs'")
        self.upsample = upsample
        from selseg.model.zoo import resolve_checkpoint

        # a path, or a shipped network's name (selseg.model.zoo: its verified weights file)
        self.path, self.score_name, self.threshold, self.size = resolve_checkpoint(model), score, threshold, size
        if self.path.suffix.lower() == ".onnx":
            import onnxruntime

            options = onnxruntime.SessionOptions()
            options.graph_optimization_level = onnxruntime.GraphOptimizationLevel.ORT_ENABLE_ALL
            if threads:
                options.intra_op_num_threads = threads
            if not self.path.is_file():
                raise FileNotFoundError(f"{self.path}: ONNX graph not found")
            try:
                self._session = onnxruntime.InferenceSession(str(self.path), options,
                                                             providers=["CPUExecutionProvider"])
            except Exception as err:  # onnxruntime's own exception types: a truncated or foreign file
                reason = (str(err).strip().splitlines() or [type(err).__name__])[0]
                raise GraphError(f"{self.path}: not a readable ONNX graph ({reason[:200]})") from None
            self._network = None
            self._metadata = dict(self._session.get_modelmeta().custom_metadata_map)
            self._class_table: ClassTable | None = None
        else:
            from selseg.model.checkpoint import load_checkpoint
            from selseg.model.deployed import DeployedSegmenter

            if threads:
                torch.set_num_threads(threads)
            network, meta = load_checkpoint(self.path)
            self._network, self._session = DeployedSegmenter(network).eval(), None
            self._class_table = meta.class_table
        self.class_map = class_map
        if class_map is not None:
            if not same_classes(self.network_class_table, class_map.source):
                raise ValueError(f"{self.path} segments class table {self.network_class_table.name!r}, the class map "
                                 f"{class_map.name} maps the classes of {class_map.source.name!r}")

    @property
    def network_class_table(self) -> ClassTable:
        """The classes the network itself segments (the checkpoint's or the graph's)."""
        if self._class_table is None:
            self._class_table = graph_class_table(self.path, self._metadata)
        return self._class_table

    @property
    def class_table(self) -> ClassTable:
        """The classes of the predicted ids: the network's, or the class map's target table."""
        return self.class_map.target if self.class_map is not None else self.network_class_table

    def network_frame(self, frame: np.ndarray) -> np.ndarray:
        """``frame`` as the network sees it: resized to ``size`` (itself when no size is set)."""
        _check_frame(frame)
        if self.size is None or tuple(frame.shape[:2]) == tuple(self.size):
            return frame
        return resized(frame, self.size)

    def logits(self, images: np.ndarray) -> dict[str, torch.Tensor]:
        """``images`` float32 [B, 3, H, W] RGB in [0, 1] -> {"seg_logits", "ood_logits"} tensors."""
        if self._session is not None:
            seg, ood = self._session.run(None, {"images": images})
            return {"seg_logits": torch.from_numpy(seg), "ood_logits": torch.from_numpy(ood)}
        with torch.no_grad():
            seg, ood = self._network(torch.from_numpy(images))
        return {"seg_logits": seg, "ood_logits": ood}

    def __call__(self, frame: np.ndarray) -> FramePrediction:
        small = self.network_frame(frame)
        images = (small.astype(np.float32) / 255.0).transpose(2, 0, 1)[None].copy()
        outputs = self.logits(images)
        resize = small is not frame
        if resize and self.upsample == "logits":  # the logits back at the frame's size
            outputs = {k: F.interpolate(v.float(), size=frame.shape[:2], mode="bilinear", align_corners=False)
                       for k, v in outputs.items()}
        if self.class_map is not None:  # the grouped probabilities' logs, the native logits kept
            from selseg.model.class_mapped import mapped_outputs

            outputs = mapped_outputs(outputs, self.class_map)
        # numpy's argmax over the class axis: torch's (over a strided dim, its threads contending
        # with onnxruntime's spinning pool) cost as much as the int8 graph itself (docs/performance.md)
        ids = outputs["seg_logits"][0].float().numpy().argmax(0).astype(np.uint8)
        ood = torch.sigmoid(outputs["ood_logits"][:, 0].float())[0].numpy().astype(np.float32)
        if self.score_name == "ood_decoder":  # the same sigmoid: computed once (each torch call
            score = ood.copy()                # wakes its threads against onnxruntime's)
        elif self._base is None:
            score = ALL_SCORERS[self.score_name](outputs)[0].numpy().astype(np.float32)
        else:  # the base score ranked among the validation pixels of the same predicted class
            if self.class_cdf.shape[0] != outputs["seg_logits"].shape[1]:
                raise ValueError(f"class_cdf has {self.class_cdf.shape[0]} classes, {self.path} segments "
                                 f"{outputs['seg_logits'].shape[1]}: a calibration of another model")
            score = classwise_scores(SCORERS[self._base](outputs)[0], torch.from_numpy(ids),
                                     self.class_cdf).numpy().astype(np.float32)
        if resize and self.upsample == "outputs":
            h, w = frame.shape[:2]
            ids, ood, score = resized(ids, (h, w), nearest=True), resized(ood, (h, w)), resized(score, (h, w))
        rejected = None if self.threshold is None else score >= self.threshold
        return FramePrediction(ids, ood, score, rejected)


def _check_frame(frame: np.ndarray) -> None:
    if not isinstance(frame, np.ndarray) or frame.dtype != np.uint8 or frame.ndim != 3 or frame.shape[2] != 3:
        got = f"{frame.dtype} {frame.shape}" if isinstance(frame, np.ndarray) else type(frame).__name__
        raise ValueError(f"a frame is uint8 RGB (H, W, 3), got {got}")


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
