"""Whole frames corrupted during training, after the paste (``stages.NAME.corruption``).

Meant for the failure-prediction stage 2 (``losses.failure``): on clean training frames the
frozen segmenter, trained on those very frames, is rarely wrong, so the OoD decoder sees few
failures to learn from. Corrupted frames make it fail where a shifted test frame would, and the
failure target (OoD, or wrongly segmented) follows the segmenter's output on the corrupted
frame. The default corruptions are ImageNet-C's four validation corruptions
(:data:`selseg.evaluation.corruptions.HELD_OUT`), which no shifted test set contains; labels are
unchanged (the corruptions move no pixel)."""

from __future__ import annotations

import numpy as np
import torch

from selseg.evaluation.corruptions import corrupt


class FrameCorruption:
    """Each frame of a batch, with probability ``probability``, under one of ``names`` (drawn
    uniformly) at a severity drawn uniformly from ``severities`` = [lo, hi] (within 1-5).

    Draws come from ``generator`` (torch's global stream when None, which checkpoints restore),
    so a run is deterministic from its seed. Images are uint8 or float in [0, 1] [B, 3, H, W];
    a corrupted float frame is the uint8 corruption of its rounded uint8 copy, divided by 255.
    The batch gains ``corrupted``: bool [B].
    """

    def __init__(self, probability: float, names: list[str] | tuple[str, ...],
                 severities: tuple[int, int] = (1, 5)) -> None:
        self.probability = float(probability)
        self.names = tuple(names)
        self.severities = (int(severities[0]), int(severities[1]))

    def sample(self, batch: int, generator: torch.Generator | None = None) -> list[tuple[int, str, int, int]]:
        """(frame index, corruption, severity, seed) of the frames to corrupt."""
        chosen = torch.rand(batch, generator=generator) < self.probability
        which = torch.randint(len(self.names), (batch,), generator=generator)
        lo, hi = self.severities
        severity = torch.randint(lo, hi + 1, (batch,), generator=generator)
        seed = torch.randint(2**31 - 1, (batch,), generator=generator)
        return [(i, self.names[int(which[i])], int(severity[i]), int(seed[i]))
                for i in range(batch) if bool(chosen[i])]

    def __call__(self, batch: dict, generator: torch.Generator | None = None) -> dict:
        images = batch["image"]
        draws = self.sample(images.shape[0], generator)
        out = dict(batch)
        corrupted = torch.zeros(images.shape[0], dtype=torch.bool, device=images.device)
        if draws:
            images = images.clone()
            for i, name, severity, seed in draws:
                images[i] = _frame_back(corrupt(_frame(images[i]), name, severity, seed), images[i])
                corrupted[i] = True
        out["image"] = images
        out["corrupted"] = corrupted
        return out


class Sequential:
    """Augmentations applied in turn, each as ``augmentation(batch, generator) -> batch``."""

    def __init__(self, *steps) -> None:
        self.steps = steps

    def __call__(self, batch: dict, generator: torch.Generator | None = None) -> dict:
        for step in self.steps:
            batch = step(batch, generator)
        return batch


def _frame(image: torch.Tensor) -> np.ndarray:
    """[3, H, W] uint8 or float in [0, 1] -> uint8 H x W x 3 on the host."""
    if image.dtype != torch.uint8:
        image = (image.float().clamp(0, 1) * 255).round().to(torch.uint8)
    return image.permute(1, 2, 0).cpu().numpy()


def _frame_back(frame: np.ndarray, like: torch.Tensor) -> torch.Tensor:
    out = torch.from_numpy(np.ascontiguousarray(frame)).permute(2, 0, 1).to(like.device)
    return out if like.dtype == torch.uint8 else (out.float() / 255).to(like.dtype)
