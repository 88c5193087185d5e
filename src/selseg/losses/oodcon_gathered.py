"""OoDCon over every rank's vectors under DDP: an anchor on one GPU contrasts with the
positives and negatives of all of them, as on one GPU holding the global batch.

Per step: the vector labels of every rank are gathered; the ``max_vectors`` budget is drawn
over the global batch with a generator seeded alike on every rank; the chosen projections are
gathered by an all-gather whose backward sums every rank's gradients of each rank's rows back
into that rank (an all-reduce: every backend has one); the label-noise mask is computed over the gathered
set (identical on every rank); each rank's loss is its own anchors' terms against all vectors,
over the global anchor count, times the world size W:

    L_r = W / |A| * sum_{a in A_r} l_a,     mean_r L_r = (1 / |A|) sum_a l_a = L,

so that DDP's average of the ranks' parameter gradients is the gradient of L, the loss of one
process over the concatenated batch (``tests/losses/test_oodcon_gathered.py`` checks value and
gradients on 2 gloo ranks). Only OoDCon gathers; the SupCon ablation stays per rank.
"""

from __future__ import annotations

from typing import Callable

import torch
import torch.distributed as dist

from selseg.conventions import IGNORE_INDEX, IN_DIST, OOD
from selseg.losses.feature_labels import sample_balanced


def distributed_world() -> int:
    """The number of ranks of the initialised default process group (1 without one)."""
    return dist.get_world_size() if dist.is_available() and dist.is_initialized() else 1


def _gather_sizes(n: int, device) -> list[int]:
    mine = torch.tensor([n], dtype=torch.long, device=device)
    sizes = [torch.zeros_like(mine) for _ in range(dist.get_world_size())]
    dist.all_gather(sizes, mine)
    return [int(s) for s in sizes]


def _padded(x: torch.Tensor, size: int, fill) -> torch.Tensor:
    if x.shape[0] == size:
        return x
    pad = torch.full((size - x.shape[0], *x.shape[1:]), fill, dtype=x.dtype, device=x.device)
    return torch.cat([x, pad])


def gather_labels(labels: torch.Tensor) -> tuple[torch.Tensor, list[int]]:
    """Every rank's ``labels`` [N_r] concatenated in rank order, and the N_r."""
    sizes = _gather_sizes(labels.shape[0], labels.device)
    padded = _padded(labels, max(max(sizes), 1), IGNORE_INDEX)
    out = [torch.empty_like(padded) for _ in sizes]
    dist.all_gather(out, padded)
    return torch.cat([t[:n] for t, n in zip(out, sizes)]), sizes


class _AllGatherWithGrad(torch.autograd.Function):
    """[W, M, D] from each rank's [M, D]; backward: the sum over ranks of the gradient of this
    rank's slot (every rank's loss may depend on every rank's rows)."""

    @staticmethod
    def forward(ctx, x):
        parts = [torch.empty_like(x) for _ in range(dist.get_world_size())]
        dist.all_gather(parts, x.contiguous())
        return torch.stack(parts)

    @staticmethod
    def backward(ctx, grad):
        grad = grad.contiguous()
        dist.all_reduce(grad, op=dist.ReduceOp.SUM)
        return grad[dist.get_rank()]


def gather_rows(z: torch.Tensor) -> tuple[torch.Tensor, list[int]]:
    """Every rank's rows [N_r, D] concatenated in rank order (gradients flow back to each
    rank's own rows), and the N_r."""
    sizes = _gather_sizes(z.shape[0], z.device)
    parts = _AllGatherWithGrad.apply(_padded(z, max(max(sizes), 1), 0.0))
    return torch.cat([parts[r, :n] for r, n in enumerate(sizes)]), sizes


def shared_seed(device) -> int:
    """A random seed drawn on rank 0 and broadcast: the same on every rank."""
    seed = torch.randint(0, 2**62, (1,), dtype=torch.long).to(device)
    dist.broadcast(seed, src=0)
    return int(seed)


def cross_rank_oodcon(z: torch.Tensor, labels: torch.Tensor, loss_fn: Callable, temperature: float,
                      rejection_ratio: float, max_vectors: int | None, seed: int | None = None) -> torch.Tensor:
    """This rank's share of OoDCon over the global batch (see the module docstring).

    Args:
        z: [N_r, D] this rank's projections (every vector at feature resolution).
        labels: [N_r] their labels (0 in-distribution, 1 OoD, IGNORE_INDEX unlabelled).
        loss_fn: ``oodcon_loss`` or ``streamed_oodcon_loss`` (take ``anchor_rows``, ``num_anchors``).
        max_vectors: the budget of the global batch (None: every labelled vector).
        seed: of the budget's draw, equal on every rank (None: :func:`shared_seed`).
    """
    world, rank = dist.get_world_size(), dist.get_rank()
    all_labels, sizes = gather_labels(labels)
    generator = torch.Generator().manual_seed(shared_seed(z.device) if seed is None else seed)
    chosen = sample_balanced(all_labels, max_vectors, generator).sort().values  # rank order
    start = sum(sizes[:rank])
    mine = chosen[(chosen >= start) & (chosen < start + sizes[rank])] - start
    z_all, chosen_sizes = gather_rows(z[mine.to(z.device)])
    is_ood = (all_labels[chosen] == OOD).to(z.device)
    rows = torch.zeros(z_all.shape[0], dtype=torch.bool, device=z.device)
    offset = sum(chosen_sizes[:rank])
    rows[offset:offset + chosen_sizes[rank]] = True
    num_anchors = int((all_labels[chosen] == IN_DIST).sum())
    if num_anchors < 2:  # the same on every rank; the gathered graph is kept for the backward collective
        return z_all.sum() * 0.0
    return world * loss_fn(z_all, is_ood, temperature, rejection_ratio, anchor_rows=rows, num_anchors=num_anchors)
