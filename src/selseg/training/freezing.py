"""Which parts of the model a stage trains: the rest is frozen (no gradient, BatchNorm in
eval mode so its running statistics stay as the previous stage left them)."""

from __future__ import annotations

from torch import nn

from selseg.model.segmenter import PARTS


def apply_trainable(model: nn.Module, trainable: list[str]) -> None:
    """Sets ``requires_grad`` per part: True for the parts in ``trainable``, else False."""
    for part in PARTS:
        for param in getattr(model, part).parameters():
            param.requires_grad_(part in trainable)


def set_stage_modes(model: nn.Module, trainable: list[str]) -> None:
    """Train mode for the parts in ``trainable``, eval mode for every other part."""
    for part in PARTS:
        getattr(model, part).train(part in trainable)
