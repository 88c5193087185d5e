"""Per-pixel OoD scores (higher = more OoD), all from the model's output dict.

Every scorer returns values in [0, 1], monotone in the quantity it is named after, so that
one binning serves every scorer in the streaming metrics (``streaming.py``); the metrics
depend on the ranking only, which the monotone maps keep.

A network evaluated in another class table (:class:`~selseg.model.class_mapped.ClassMappedModel`)
gives ``seg_logits`` as the log of its grouped probabilities and its own logits as
``native_seg_logits``: the softmax scores then rank by the grouped probabilities, the logit
scores (MaxLogit, energy) by the network's own logits (a grouped form has no logits), and the
``*_native`` scorers (:data:`NATIVE_SCORERS`, only for such a network) take the softmax scores
on its own classes.
"""

from __future__ import annotations

import math

import torch

# logits are divided by this before the sigmoid squash of the unbounded scores: a logit
# scale of about 4 puts typical logit ranges (-20..20) in the well-resolved part of [0, 1]
UNBOUNDED_SCALE = 4.0


def ood_decoder_score(outputs: dict[str, torch.Tensor]) -> torch.Tensor:
    """sigmoid of the OoD decoder's logit, [B, H, W]."""
    return torch.sigmoid(outputs["ood_logits"][:, 0].float())


def max_softmax_score(outputs: dict[str, torch.Tensor]) -> torch.Tensor:
    """1 - max softmax probability (Hendrycks & Gimpel), [B, H, W]."""
    return 1.0 - torch.softmax(outputs["seg_logits"].float(), dim=1).amax(dim=1)


def entropy_score(outputs: dict[str, torch.Tensor]) -> torch.Tensor:
    """Softmax entropy divided by log K (so in [0, 1]), [B, H, W]."""
    log_p = torch.log_softmax(outputs["seg_logits"].float(), dim=1)
    k = outputs["seg_logits"].shape[1]
    return (-(log_p.exp() * log_p).sum(dim=1) / math.log(k)).clamp(0, 1) if k > 1 else log_p[:, 0] * 0


def _network_logits(outputs: dict[str, torch.Tensor]) -> torch.Tensor:
    """The network's own segmentation logits: an ensemble's mean logits (``network_logits``),
    a class-mapped network's ``native_seg_logits``, else ``seg_logits``."""
    for key in ("network_logits", "native_seg_logits", "seg_logits"):
        if key in outputs:
            return outputs[key].float()
    raise KeyError("no segmentation logits in the outputs")


def max_logit_score(outputs: dict[str, torch.Tensor]) -> torch.Tensor:
    """sigmoid(-max logit / 4) (Hendrycks et al.'s MaxLogit, squashed), [B, H, W]."""
    return torch.sigmoid(-_network_logits(outputs).amax(dim=1) / UNBOUNDED_SCALE)


def energy_score(outputs: dict[str, torch.Tensor]) -> torch.Tensor:
    """sigmoid(-logsumexp(logits) / 4): the free energy of Liu et al. (T = 1), squashed."""
    return torch.sigmoid(-torch.logsumexp(_network_logits(outputs), dim=1) / UNBOUNDED_SCALE)


def combined_score(outputs: dict[str, torch.Tensor]) -> torch.Tensor:
    """Selective-segmentation score: 1 - P(in-distribution) x max softmax, with P(in-distribution)
    = 1 - sigmoid(OoD logit). A pixel is accepted when the OoD decoder calls it in-distribution
    *and* the segmenter is confident, so it rejects OoD regions and the segmenter's own likely
    errors; [B, H, W]."""
    p_in = torch.sigmoid(-outputs["ood_logits"][:, 0].float())
    return 1.0 - p_in * torch.softmax(outputs["seg_logits"].float(), dim=1).amax(dim=1)


def frame_max_softmax_score(outputs: dict[str, torch.Tensor]) -> torch.Tensor:
    """1 - max p x the frame's mean max p: max-softmax weighted by how confident the segmenter
    is over the whole frame, so that one threshold rejects more of a frame it segments with low
    confidence throughout (a corrupted or otherwise shifted frame) than of a familiar frame;
    within a frame it ranks pixels as max-softmax does. The mean is over each item of the batch,
    so the score needs the whole frame in one forward pass; [B, H, W]."""
    return frame_weighted(torch.softmax(outputs["seg_logits"].float(), dim=1).amax(dim=1))


def frame_weighted(p_max: torch.Tensor, gamma: float = 1.0) -> torch.Tensor:
    """``1 - p_max x mean(p_max) ** gamma`` of max-softmax maps [..., H, W], the mean taken over
    each frame's H x W (gamma 1: :func:`frame_max_softmax_score`; 0: max-softmax)."""
    return 1.0 - p_max * p_max.mean(dim=(-2, -1), keepdim=True) ** gamma


def _native(scorer):
    def native(outputs: dict[str, torch.Tensor]) -> torch.Tensor:
        if "native_seg_logits" not in outputs:
            raise KeyError("a *_native scorer needs a class-mapped network's native_seg_logits")
        return scorer({**outputs, "seg_logits": outputs["native_seg_logits"]})
    native.__doc__ = f"{scorer.__name__} on the network's own classes (before a class map groups them)."
    return native


SCORERS = {"ood_decoder": ood_decoder_score, "max_softmax": max_softmax_score, "entropy": entropy_score,
           "max_logit": max_logit_score, "energy": energy_score, "combined": combined_score,
           "frame_max_softmax": frame_max_softmax_score}

def mutual_information_score(outputs: dict[str, torch.Tensor]) -> torch.Tensor:
    """An ensemble's mutual information between prediction and member (entropy of the mean
    minus the mean entropy, / log K): where the members disagree, [B, H, W]."""
    if "mutual_information" not in outputs:
        raise KeyError("mutual_information is a score of an ensemble (several checkpoints)")
    return outputs["mutual_information"].float()


def ood_spread_score(outputs: dict[str, torch.Tensor]) -> torch.Tensor:
    """Twice the standard deviation of an ensemble's OoD-decoder probabilities, [B, H, W]."""
    if "ood_spread" not in outputs:
        raise KeyError("ood_decoder_spread is a score of an ensemble (several checkpoints)")
    return outputs["ood_spread"].float()


# only for a class-mapped network (``native_seg_logits`` in its outputs)
NATIVE_SCORERS = {"max_softmax_native": _native(max_softmax_score), "entropy_native": _native(entropy_score)}
# only for an ensemble (selseg.model.ensemble); its max_softmax and entropy are the mean
# max-softmax and the predictive entropy, its ood_decoder the members' mean OoD probability
ENSEMBLE_SCORERS = {"mutual_information": mutual_information_score, "ood_decoder_spread": ood_spread_score}
ALL_SCORERS = {**SCORERS, **NATIVE_SCORERS, **ENSEMBLE_SCORERS}


def scorer_names(class_mapped: bool = False, ensemble: bool = False) -> tuple[str, ...]:
    """The scorers an evaluation computes: every one of :data:`SCORERS`, the native ones for a
    class-mapped network, the disagreement scores for an ensemble."""
    return (*SCORERS, *(NATIVE_SCORERS if class_mapped else ()), *(ENSEMBLE_SCORERS if ensemble else ()))
