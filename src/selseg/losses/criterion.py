"""The training criterion: named loss terms, weighted in one place."""

from __future__ import annotations

import torch
from torch import nn

from selseg.conventions import OOD
from selseg.losses.bce import ood_bce
from selseg.losses.failure_bce import failure_bce
from selseg.losses.feature_labels import majority_downsample, sample_balanced
from selseg.losses.kl_uniform import kl_to_uniform
from selseg.losses.oodcon import oodcon_loss
from selseg.losses.oodcon_gathered import cross_rank_oodcon, distributed_world
from selseg.losses.oodcon_streamed import streamed_oodcon_loss
from selseg.losses.supcon_two_class import supcon_two_class_loss
from selseg.losses.weighted_ce import weighted_cross_entropy

LOSS_TERMS = ("ce", "oodcon", "supcon", "bce", "failure", "kl_uniform")
# the network's logits each term reads (the contrastive terms read the projections)
TERM_HEADS = {"ce": ("seg_logits",), "oodcon": (), "supcon": (), "bce": ("ood_logits",),
              "failure": ("seg_logits", "ood_logits"), "kl_uniform": ("seg_logits",)}


class Criterion(nn.Module):
    """Computes the terms named in ``weights`` and their weighted sum.

    Args:
        weights: term name -> weight, terms from :data:`LOSS_TERMS`; weight 0 = term off.
        class_weights: [K] weights of the CE term (ENet weights), or None.
        temperature, rejection_ratio: of the OoDCon term.
        max_vectors: at most this many feature vectors per batch enter OoDCon, balanced
            between in-distribution and OoD (None: all).
        oodcon_implementation: ``dense`` (the N x N similarity matrix) or ``streamed``
            (same values and gradients, memory linear in N; see ``oodcon_streamed.py``).
        gather_across_ranks: OoDCon over every DDP rank's vectors (``oodcon_gathered.py``),
            ``max_vectors`` then being the global batch's budget; None: whenever a process
            group of more than one rank is running.
        label_groups: the groups of classes that targets ``K + g`` stand for (coarsely
            labelled datasets, :mod:`selseg.data.coarse_labels`); ``class_weights`` then has
            an entry for each group after the K classes.

    ``forward(outputs, seg_target, ood_target)`` returns ``{term: value, ..., "loss": total}``.
    """

    def __init__(self, weights: dict[str, float], class_weights: torch.Tensor | None = None,
                 temperature: float = 0.1, rejection_ratio: float = 0.2,
                 max_vectors: int | None = 4096, oodcon_implementation: str = "streamed",
                 gather_across_ranks: bool | None = None, label_groups: tuple[tuple[int, ...], ...] = ()) -> None:
        super().__init__()
        unknown = sorted(set(weights) - set(LOSS_TERMS))
        if unknown or not any(weights.values()):
            raise ValueError(f"loss terms must be a subset of {list(LOSS_TERMS)} with a non-zero weight, got {dict(weights)}")
        # a zero weight switches a term off (not computed), so an override can drop an inherited term
        self.weights = {name: w for name, w in weights.items() if w != 0}
        self.register_buffer("class_weights", None if class_weights is None else class_weights.float())
        self.temperature = temperature
        self.rejection_ratio = rejection_ratio
        self.max_vectors = max_vectors
        if oodcon_implementation not in ("dense", "streamed"):
            raise ValueError(f"oodcon_implementation must be 'dense' or 'streamed', got {oodcon_implementation!r}")
        self._oodcon_fn = oodcon_loss if oodcon_implementation == "dense" else streamed_oodcon_loss
        self.gather_across_ranks = gather_across_ranks
        self.label_groups = tuple(tuple(int(k) for k in g) for g in label_groups)
        if self.label_groups and "failure" in self.weights:
            raise ValueError("the failure term needs every pixel's class; coarsely labelled datasets (label groups) "
                             "give some only their group")

    def gathers(self) -> bool:
        """Whether OoDCon runs over every rank's vectors in this process now."""
        return distributed_world() > 1 and self.gather_across_ranks is not False

    @property
    def heads(self) -> tuple[str, ...]:
        """The logits the terms read, in the network's order (``seg_logits``, ``ood_logits``)."""
        wanted = {head for name in self.weights for head in TERM_HEADS[name]}
        return tuple(head for head in ("seg_logits", "ood_logits") if head in wanted)

    @property
    def needs_embeddings(self) -> bool:
        return "oodcon" in self.weights or "supcon" in self.weights

    def forward(self, outputs: dict[str, torch.Tensor], seg_target: torch.Tensor,
                ood_target: torch.Tensor) -> dict[str, torch.Tensor]:
        terms = {name: getattr(self, f"_{name}")(outputs, seg_target, ood_target) for name in self.weights}
        terms["loss"] = sum(self.weights[name] * value for name, value in terms.items())
        return terms

    def _ce(self, outputs, seg_target, ood_target) -> torch.Tensor:
        return weighted_cross_entropy(outputs["seg_logits"], seg_target, self.class_weights, self.label_groups)

    def _bce(self, outputs, seg_target, ood_target) -> torch.Tensor:
        return ood_bce(outputs["ood_logits"], ood_target)

    def _failure(self, outputs, seg_target, ood_target) -> torch.Tensor:
        return failure_bce(outputs["ood_logits"], outputs["seg_logits"], seg_target, ood_target)

    def _kl_uniform(self, outputs, seg_target, ood_target) -> torch.Tensor:
        return kl_to_uniform(outputs["seg_logits"], ood_target)

    def _vectors(self, outputs, ood_target) -> tuple[torch.Tensor, torch.Tensor]:
        """(z [N, D], labels [N]): every projection at feature resolution and its majority label."""
        if "projections" not in outputs:
            raise KeyError("contrastive terms need the model's projections (forward with return_embeddings=True)")
        proj = outputs["projections"]
        labels = majority_downsample(ood_target, tuple(proj.shape[-2:])).reshape(-1)
        return proj.permute(0, 2, 3, 1).reshape(-1, proj.shape[1]), labels

    def _contrastive_inputs(self, outputs, ood_target) -> tuple[torch.Tensor, torch.Tensor]:
        """(z [N, D], is_ood [N]): projections at feature resolution with majority OoD labels,
        balanced-sampled to ``max_vectors``."""
        z, labels = self._vectors(outputs, ood_target)
        idx = sample_balanced(labels, self.max_vectors)
        return z[idx], labels[idx] == OOD

    def _oodcon(self, outputs, seg_target, ood_target) -> torch.Tensor:
        if self.gathers():
            return cross_rank_oodcon(*self._vectors(outputs, ood_target), self._oodcon_fn, self.temperature,
                                     self.rejection_ratio, self.max_vectors)
        return self._oodcon_fn(*self._contrastive_inputs(outputs, ood_target), self.temperature, self.rejection_ratio)

    def _supcon(self, outputs, seg_target, ood_target) -> torch.Tensor:
        return supcon_two_class_loss(*self._contrastive_inputs(outputs, ood_target), self.temperature,
                                     oodcon_fn=self._oodcon_fn)
