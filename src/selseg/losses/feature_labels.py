"""Labels of feature vectors at the encoder's resolution, and the bounded sample the
contrastive loss sees."""

from __future__ import annotations

import torch
import torch.nn.functional as F

from selseg.conventions import IGNORE_INDEX, IN_DIST, OOD


def majority_downsample(ood_target: torch.Tensor, size: tuple[int, int]) -> torch.Tensor:
    """Label of each feature cell = the majority label (0, 1 or ignore) of its pixels.

    The image is split into cells of ``ceil(H / h) x ceil(W / w)`` pixels (8 x 8 at output
    stride 8); ties go to in-distribution, then OoD, then ignore.

    Args:
        ood_target: [B, H, W] with values 0, 1, IGNORE_INDEX.
        size: (h, w) of the feature map.

    Returns:
        [B, h, w] uint8.
    """
    b, height, width = ood_target.shape
    h, w = size
    kh, kw = -(-height // h), -(-width // w)
    codes = torch.tensor([IN_DIST, OOD, IGNORE_INDEX], device=ood_target.device)
    one_hot = (ood_target[:, None] == codes[None, :, None, None]).float()
    one_hot = F.pad(one_hot, (0, kw * w - width, 0, kh * h - height))
    counts = F.avg_pool2d(one_hot, kernel_size=(kh, kw), stride=(kh, kw))
    return codes[counts.argmax(dim=1)].to(torch.uint8)


def sample_balanced(labels: torch.Tensor, max_vectors: int | None,
                    generator: torch.Generator | None = None) -> torch.Tensor:
    """Indices of at most ``max_vectors`` labelled (0 or 1) vectors, half of each kind where
    both have enough, the rest filled from the other kind.

    Args:
        labels: [N] with values 0, 1, IGNORE_INDEX.
        max_vectors: the budget; None keeps every labelled vector.

    Returns:
        [M] int64 indices into ``labels``, M <= max_vectors.
    """
    ind = (labels == IN_DIST).nonzero().squeeze(1)
    ood = (labels == OOD).nonzero().squeeze(1)
    if max_vectors is None or ind.numel() + ood.numel() <= max_vectors:
        return torch.cat([ind, ood])
    n_ood = min(ood.numel(), max(max_vectors // 2, max_vectors - ind.numel()))
    n_ind = min(ind.numel(), max_vectors - n_ood)

    def pick(idx: torch.Tensor, n: int) -> torch.Tensor:
        perm = torch.randperm(idx.numel(), generator=generator, device="cpu")[:n]
        return idx[perm.to(idx.device)]

    return torch.cat([pick(ind, n_ind), pick(ood, n_ood)])
