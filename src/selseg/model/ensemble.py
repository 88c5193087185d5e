"""Several networks of one class table as one (a deep ensemble, Lakshminarayanan et al. 2017):
the members' softmax probabilities averaged, and the disagreement between them as scores."""

from __future__ import annotations

import math

import torch
import torch.nn.functional as F
from torch import nn

_FLOOR = 1e-12


class Ensemble(nn.Module):
    """``forward(images)`` runs every member and returns:

    * ``seg_logits``: the log of the mean probabilities (so ``softmax(seg_logits)`` is the
      ensemble's prediction, and max-softmax and entropy are the mean max-softmax and the
      predictive entropy);
    * ``network_logits``: the members' mean logits (for the logit scores, MaxLogit and energy);
    * ``ood_logits``: the logit of the members' mean OoD probability;
    * ``mutual_information`` [B, H, W]: entropy of the mean minus the mean of the members'
      entropies (the expected KL divergence of a member from the mean), divided by log K;
    * ``ood_spread`` [B, H, W]: twice the standard deviation of the members' OoD probabilities.
    """

    def __init__(self, members: list[nn.Module]) -> None:
        super().__init__()
        if len(members) < 2:
            raise ValueError(f"an ensemble needs two members or more, got {len(members)}")
        self.members = nn.ModuleList(members)

    def forward(self, images: torch.Tensor, return_embeddings: bool | None = False) -> dict[str, torch.Tensor]:
        return combine([m(images, return_embeddings=False) for m in self.members])


def combine(outs: list[dict[str, torch.Tensor]]) -> dict[str, torch.Tensor]:
    """The outputs of several networks (or of one network on several views of the frames) as
    one: mean probabilities and the disagreement scores (see :class:`Ensemble`)."""
    if not torch.jit.is_tracing() and len({tuple(o["seg_logits"].shape) for o in outs}) != 1:  # (an ONNX export traces)
        raise ValueError(f"ensemble members disagree on their outputs: {[tuple(o['seg_logits'].shape) for o in outs]}")
    logits = torch.stack([o["seg_logits"].float() for o in outs])  # [M, B, K, H, W]
    log_p = torch.log_softmax(logits, dim=2)
    p = log_p.exp()
    mean_p = p.mean(0)
    k = logits.shape[2]
    entropy_of_mean = -(mean_p * mean_p.clamp_min(_FLOOR).log()).sum(1)
    mean_entropy = -(p * log_p).sum(2).mean(0)
    ood = torch.sigmoid(torch.stack([o["ood_logits"][:, 0].float() for o in outs]))  # [M, B, H, W]
    return {"seg_logits": mean_p.clamp_min(_FLOOR).log(),
            "network_logits": torch.stack([o.get("network_logits", o["seg_logits"]).float() for o in outs]).mean(0),
            "ood_logits": torch.logit(ood.mean(0), eps=1e-7)[:, None],
            "mutual_information": ((entropy_of_mean - mean_entropy) / math.log(k)).clamp(0, 1) if k > 1
            else entropy_of_mean * 0,
            "ood_spread": (2 * ood.std(0, unbiased=False)).clamp(0, 1)}


class TestTimeAugmentation(nn.Module):
    """A network run on views of each frame (the frame, its horizontal mirror, each at several
    ``scales``), each view's outputs brought back to the frame (resized bilinear, mirrored
    back), and combined as an ensemble's members are (:func:`combine`): mean probabilities,
    ``mutual_information`` and ``ood_spread`` across the views. ``model`` may be an
    :class:`Ensemble`: its members' mean is each view's output."""

    def __init__(self, model: nn.Module, scales: tuple[float, ...] = (1.0,), flip: bool = True) -> None:
        super().__init__()
        if not scales or any(not 0 < s <= 4 for s in scales):
            raise ValueError(f"scales {list(scales)} must be in (0, 4]")
        if len(scales) == 1 and not flip:
            raise ValueError("test-time augmentation needs a flip or two scales or more (else it is the network)")
        self.model, self.scales, self.flip = model, tuple(scales), flip

    def forward(self, images: torch.Tensor, return_embeddings: bool | None = False) -> dict[str, torch.Tensor]:
        size = images.shape[-2:]
        outs = []
        for scale in self.scales:
            x = images if scale == 1.0 else F.interpolate(
                images.float(), scale_factor=scale, mode="bilinear", align_corners=False).round().clamp(0, 255).to(images.dtype)
            for mirrored in ((False, True) if self.flip else (False,)):
                out = self.model(x.flip(-1) if mirrored else x, return_embeddings=False)
                view = {}
                for key in ("seg_logits", "network_logits", "ood_logits"):  # (an ensemble's mean logits)
                    if key not in out:
                        continue
                    v = out[key].float().flip(-1) if mirrored else out[key].float()
                    view[key] = v if v.shape[-2:] == size else F.interpolate(v, size=size, mode="bilinear",
                                                                             align_corners=False)
                outs.append(view)
        return combine(outs)
