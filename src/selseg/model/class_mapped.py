"""A network evaluated in another class table: its segmentation probabilities summed per
group of a :class:`~selseg.data.class_map.ClassMap` (a CamVid network scored in IDD's classes)."""

from __future__ import annotations

import torch
from torch import nn

from selseg.data.class_map import ClassMap

# the smallest probability kept when the grouped probabilities become log-probabilities
_FLOOR = 1e-12


class ClassMappedModel(nn.Module):
    """Wraps a network whose outputs hold ``seg_logits`` [B, K, H, W] in the map's source table.

    Its outputs are the network's, with ``seg_logits`` replaced by the log of the grouped
    probabilities [B, T, H, W] (so ``softmax(seg_logits)`` is the grouped probabilities: the
    argmax, max-softmax, entropy and every softmax score are in the target table) and the
    network's own logits kept as ``native_seg_logits`` (for the logit scores, which have no
    grouped form, and the softmax scores on the native classes). The OoD decoder's logits pass
    through unchanged.
    """

    def __init__(self, model: nn.Module, class_map: ClassMap) -> None:
        super().__init__()
        self.model, self.class_map = model, class_map

    def forward(self, images: torch.Tensor, *args, **kwargs) -> dict[str, torch.Tensor]:
        return mapped_outputs(self.model(images, *args, **kwargs), self.class_map)


def mapped_outputs(outputs: dict[str, torch.Tensor], class_map: ClassMap) -> dict[str, torch.Tensor]:
    """A network's outputs in ``class_map``'s target table (see :class:`ClassMappedModel`)."""
    out = dict(outputs)
    logits = out["seg_logits"]
    if logits.shape[1] != class_map.source.num_classes:
        raise ValueError(f"class map {class_map.name} takes {class_map.source.num_classes} classes, "
                         f"the network gives {logits.shape[1]}")
    grouped = class_map.map_probabilities(torch.softmax(logits.float(), dim=1))
    out["native_seg_logits"] = logits
    out["seg_logits"] = grouped.clamp_min(_FLOOR).log()
    return out
