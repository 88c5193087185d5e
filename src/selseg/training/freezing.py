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


def set_frozen_eval(model: nn.Module, trainable: list[str]) -> None:
    """Puts every part not in ``trainable`` in eval mode (after a ``model.train()``)."""
    for part in PARTS:
        if part not in trainable:
            getattr(model, part).eval()
