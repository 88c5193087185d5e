"""A checkpoint to ONNX, checked against onnxruntime."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import torch

from selseg.api.arguments import check_positive
from selseg.model.checkpoint import load_checkpoint
from selseg.model.deployed import DeployedSegmenter


@dataclass
class ExportResult:
    path: Path
    max_abs_difference: float | None  # onnxruntime vs PyTorch on a probe input; None without onnxruntime


def export_onnx(checkpoint: str | Path, *, out: str | Path, height: int = 360, width: int = 480,
                opset: int = 17) -> ExportResult:
    """Writes ``out``: RGB in [0, 1] ``images`` [B, 3, H, W] -> ``seg_logits``, ``ood_logits``,
    with dynamic batch, height and width (the example size only traces the graph); checks it
    with onnxruntime on another size."""
    check_positive(height, "height")
    check_positive(width, "width")
    model, _ = load_checkpoint(checkpoint)
    deployed = DeployedSegmenter(model).eval()
    example = torch.rand(1, 3, height, width)
    torch.onnx.export(deployed, (example,), str(out), input_names=["images"], output_names=["seg_logits", "ood_logits"],
                      dynamic_axes={"images": {0: "batch", 2: "height", 3: "width"},
                                    "seg_logits": {0: "batch", 2: "height", 3: "width"},
                                    "ood_logits": {0: "batch", 2: "height", 3: "width"}},
                      opset_version=opset, dynamo=False)
    try:
        import onnxruntime
    except ImportError:
        return ExportResult(Path(out), None)
    session = onnxruntime.InferenceSession(str(out), providers=["CPUExecutionProvider"])
    probe = torch.rand(2, 3, height // 2 + 8, width // 2 + 8)  # another size: the axes are dynamic
    got = session.run(None, {"images": probe.numpy()})
    with torch.no_grad():
        ref = deployed(probe)
    return ExportResult(Path(out), max(float((torch.from_numpy(g) - r).abs().max()) for g, r in zip(got, ref)))
