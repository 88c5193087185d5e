"""``selseg export``: a trained checkpoint to ONNX, checked against onnxruntime."""

from __future__ import annotations

from pathlib import Path

import torch
from torch import nn

from selseg.config import ConfigError
from selseg.training.module import Normalize


class DeployedSegmenter(nn.Module):
    """What is exported: RGB in [0, 1] -> (seg_logits [B, K, H, W], ood_logits [B, 1, H, W]).
    ImageNet normalisation is part of the graph; the projection head is not."""

    def __init__(self, model: nn.Module) -> None:
        super().__init__()
        self.model = model
        self.normalize = Normalize()

    def forward(self, images: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        out = self.model(self.normalize(images), return_embeddings=False)
        return out["seg_logits"], out["ood_logits"]


def model_from_checkpoint(path: str | Path) -> tuple[nn.Module, dict]:
    """Rebuilds the model a selseg checkpoint was trained with and loads its weights."""
    from selseg.training.runner import build_model_from_dict, load_model_weights

    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"{path}: checkpoint not found")
    meta = torch.load(path, map_location="cpu", weights_only=True).get("selseg")
    if not meta:
        raise ConfigError(f"{path}: not a selseg checkpoint (no 'selseg' metadata)")
    # the checkpoint's weights replace any pretrained ones: never download to rebuild
    model = build_model_from_dict(meta["config"]["model"], len(meta["class_table"]["class_names"]), pretrained=False)
    load_model_weights(model, path)
    return model.eval(), meta


def export_onnx(checkpoint: str | Path, out: str | Path, height: int = 360, width: int = 480,
                opset: int = 17) -> float | None:
    """Writes ``out`` (dynamic batch, height, width). Returns the largest absolute difference
    between onnxruntime's and PyTorch's outputs on a random input, or None without onnxruntime."""
    model, _ = model_from_checkpoint(checkpoint)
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
        return None
    session = onnxruntime.InferenceSession(str(out), providers=["CPUExecutionProvider"])
    probe = torch.rand(2, 3, height // 2 + 8, width // 2 + 8)  # another size: the axes are dynamic
    got = session.run(None, {"images": probe.numpy()})
    with torch.no_grad():
        ref = deployed(probe)
    return max(float((torch.from_numpy(g) - r).abs().max()) for g, r in zip(got, ref))
