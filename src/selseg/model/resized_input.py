"""A network run at a fixed input size whatever the frame's size, its outputs brought back to
the frame: how a benchmark at 1024 x 2048 is scored by a network trained on smaller frames
(or in bounded memory), the metrics still counted on every native pixel."""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn


class ResizedInput(nn.Module):
    """``model`` run on each frame resized (bilinear) to ``size`` (H, W); every output map of
    that size (logits, OoD logits, per-pixel scores) resized back to the frame (bilinear)."""

    def __init__(self, model: nn.Module, size: tuple[int, int]) -> None:
        super().__init__()
        if len(size) != 2 or min(size) < 1:
            raise ValueError(f"size {list(size)} must be two positive sizes (H, W)")
        self.model, self.size = model, (int(size[0]), int(size[1]))

    def forward(self, images: torch.Tensor, return_embeddings: bool | None = False) -> dict[str, torch.Tensor]:
        frame = tuple(images.shape[-2:])
        if frame == self.size:
            return self.model(images, return_embeddings=False)
        x = F.interpolate(images.float(), size=self.size, mode="bilinear", align_corners=False)
        out = self.model(x.round().clamp(0, 255).to(images.dtype), return_embeddings=False)
        back = {}
        for key, value in out.items():
            if isinstance(value, torch.Tensor) and value.dim() in (3, 4) and tuple(value.shape[-2:]) == self.size:
                v = value.float() if value.dim() == 4 else value.float()[:, None]
                v = F.interpolate(v, size=frame, mode="bilinear", align_corners=False)
                back[key] = v if value.dim() == 4 else v[:, 0]
            else:
                back[key] = value
        return back
