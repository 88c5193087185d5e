"""Exact OoDCon in memory linear in N: the N x N similarity matrix is never held.

The loss of :func:`selseg.losses.oodcon.oodcon_loss` splits into two parts:

* the positive term ``-1/|A| sum_a 1/(|A|-1) sum_{b in A, b != a} z_a.z_b / tau``, which is
  ``-1/|A| sum_a z_a.(S - z_a) / (tau (|A|-1))`` with ``S`` the sum of the in-distribution
  vectors: O(N D), left to autograd;
* the denominator term ``1/|A| sum_a LSE_a``, ``LSE_a = log sum_{c != a, kept} exp(z_a.z_c / tau)``:
  a custom autograd function that streams over blocks of anchors and of contrast vectors.
  Forward keeps only each anchor's log-sum-exp (computed block by block); backward
  recomputes each similarity block and accumulates ``P = exp(s - LSE)`` times the other side
  (the flash-attention pattern).

The label-noise mask is streamed the same way (running max over in-distribution blocks).
Everything is computed in float32 (float64 stays float64), whatever the input dtype.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F

from selseg.losses.pair_masks import rejected_count

DEFAULT_BUDGET_BYTES = 64 * 2**20


def block_size(num_columns: int, budget_bytes: int = DEFAULT_BUDGET_BYTES, bytes_per_entry: int = 8) -> int:
    """Rows per block so that a rows x num_columns block (the similarities and one
    temporary of log-sum-exp: about 8 bytes an entry in float32) fits ``budget_bytes``."""
    return max(1, min(num_columns, budget_bytes // max(1, bytes_per_entry * num_columns)))


def _column_blocks(n: int, size: int):
    for start in range(0, n, size):
        yield start, min(n, start + size)


@torch.no_grad()
def streamed_label_noise_keep(u: torch.Tensor, is_ood: torch.Tensor, rejection_ratio: float,
                              budget_bytes: int = DEFAULT_BUDGET_BYTES) -> torch.Tensor:
    """Same result as :func:`selseg.losses.pair_masks.label_noise_keep`, in O(N) memory."""
    keep = torch.ones_like(is_ood, dtype=torch.bool)
    ood_idx = is_ood.nonzero().squeeze(1)
    k = rejected_count(ood_idx.numel(), rejection_ratio)
    if k == 0 or bool(is_ood.all()):
        return keep
    ind = u[~is_ood]
    rows = block_size(ind.shape[0], budget_bytes, 8)
    scores = torch.empty(ood_idx.numel(), dtype=u.dtype, device=u.device)
    for s, e in _column_blocks(ood_idx.numel(), rows):
        scores[s:e] = (u[ood_idx[s:e]] @ ind.T).amax(dim=1)
    keep[ood_idx[scores.topk(k).indices]] = False
    return keep


class _StreamedLogSumExp(torch.autograd.Function):
    """sum over anchors a of log sum_{c in keep, c != a} exp(u_a . u_c / tau).

    The kept vectors are gathered once; each anchor's own column is set to -inf in its block
    (a scatter of one entry a row), so no N x N or block-sized mask is ever built.
    """

    @staticmethod
    def forward(ctx, u, anchors, keep, tau, budget_bytes):
        kept = keep.nonzero().squeeze(1)
        uk = u[kept]
        self_col = (torch.cumsum(keep.long(), 0) - 1)[anchors]  # anchors are always kept
        rows = block_size(kept.numel(), budget_bytes)
        lse = torch.empty(anchors.numel(), dtype=u.dtype, device=u.device)
        for s, e in _column_blocks(anchors.numel(), rows):
            logits = (u[anchors[s:e]] @ uk.T).div_(tau)
            logits[torch.arange(e - s, device=u.device), self_col[s:e]] = float("-inf")
            lse[s:e] = torch.logsumexp(logits, dim=1)
        ctx.save_for_backward(u, anchors, kept, self_col, lse)
        ctx.tau, ctx.budget_bytes = tau, budget_bytes
        return lse.sum()

    @staticmethod
    def backward(ctx, grad_out):
        u, anchors, kept, self_col, lse = ctx.saved_tensors
        tau = ctx.tau
        uk = u[kept]
        rows = block_size(kept.numel(), ctx.budget_bytes)
        grad = torch.zeros_like(u)
        grad_kept = torch.zeros_like(uk)
        for s, e in _column_blocks(anchors.numel(), rows):
            idx = anchors[s:e]
            ua = u[idx]
            p = (ua @ uk.T).div_(tau)
            p[torch.arange(e - s, device=u.device), self_col[s:e]] = float("-inf")
            p.sub_(lse[s:e, None]).exp_()  # each row's softmax over its denominator
            grad.index_add_(0, idx, p @ uk)  # d LSE_a / d u_a (times tau)
            grad_kept.addmm_(p.T, ua)  # d LSE_a / d u_c (times tau)
        grad.index_add_(0, kept, grad_kept)
        return grad * (grad_out / tau), None, None, None, None


def streamed_oodcon_loss(z: torch.Tensor, is_ood: torch.Tensor, temperature: float = 0.1,
                         rejection_ratio: float = 0.2, anchor_rows: torch.Tensor | None = None,
                         num_anchors: int | None = None, budget_bytes: int = DEFAULT_BUDGET_BYTES) -> torch.Tensor:
    """OoDCon with the same value and gradients as :func:`~selseg.losses.oodcon.oodcon_loss`,
    holding at most about ``budget_bytes`` of similarity blocks at a time.

    Args:
        z: [N, D] projections (any float dtype; computed in float32, float64 kept).
        is_ood: [N] bool.
        temperature, rejection_ratio, anchor_rows, num_anchors: as in ``oodcon_loss``.
        budget_bytes: memory for one block of similarities (sets the block size).
    """
    if z.ndim != 2 or is_ood.shape != z.shape[:1]:
        raise ValueError(f"expected z [N, D] and is_ood [N], got {tuple(z.shape)} and {tuple(is_ood.shape)}")
    if temperature <= 0:
        raise ValueError(f"temperature must be > 0, got {temperature}")
    is_ood = is_ood.to(device=z.device, dtype=torch.bool)
    n_id = int((~is_ood).sum())
    if n_id < 2:
        return z.sum() * 0.0
    with torch.autocast(device_type=z.device.type, enabled=False):
        u = F.normalize(z.to(torch.promote_types(z.dtype, torch.float32)), dim=1)
        keep = streamed_label_noise_keep(u.detach(), is_ood, rejection_ratio, budget_bytes)
        in_dist = (~is_ood).nonzero().squeeze(1)
        total = u[in_dist].sum(dim=0, keepdim=True)  # S: every in-distribution vector, anchor or not
        anchors = in_dist if anchor_rows is None else in_dist[anchor_rows.to(u.device)[in_dist]]
        ind = u[anchors]
        positive = (ind * (total - ind)).sum() / (temperature * (n_id - 1))
        lse_sum = (_StreamedLogSumExp.apply(u, anchors, keep, temperature, budget_bytes) if anchors.numel()
                   else u.sum() * 0.0)
        count = num_anchors if num_anchors is not None else anchors.numel()
        return (lse_sum - positive) / count + u.sum() * 0.0


def matmul_flops(num_vectors: int, num_anchors: int, dim: int) -> float:
    """FLOPs of the three N_a x N x D matrix products of one forward + backward."""
    return 3 * 2.0 * num_anchors * num_vectors * dim


__all__ = ["streamed_oodcon_loss", "streamed_label_noise_keep", "block_size", "matmul_flops"]
