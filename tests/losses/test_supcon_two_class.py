"""Two-class SupCon (the ablation) against Khosla et al.'s reference formulation with labels."""

import pytest
import torch

from selseg.losses.oodcon import oodcon_loss
from selseg.losses.supcon_two_class import supcon_two_class_loss


def khosla_supcon(z, labels, tau):
    """SupCon of Khosla et al. (their reference code's formulation, base temperature = tau),
    anchors without positives left out of the mean."""
    f = torch.nn.functional.normalize(z.double(), dim=1)
    logits = f @ f.T / tau
    logits = logits - logits.max(dim=1, keepdim=True).values.detach()
    n = z.shape[0]
    logits_mask = 1 - torch.eye(n, dtype=torch.double)
    mask = (labels[:, None] == labels[None, :]).double() * logits_mask
    exp_logits = torch.exp(logits) * logits_mask
    log_prob = logits - torch.log(exp_logits.sum(1, keepdim=True))
    has_pos = mask.sum(1) > 0
    mean_log_prob_pos = (mask * log_prob).sum(1)[has_pos] / mask.sum(1)[has_pos]
    return -mean_log_prob_pos.mean()


@pytest.mark.parametrize("n_ood", [0, 1, 2, 7, 20])
@pytest.mark.parametrize("implementation", ["dense", "streamed"])
def test_value_and_gradient_match_khosla(n_ood, implementation):
    torch.manual_seed(n_ood)
    z = torch.randn(24, 6, dtype=torch.float64, requires_grad=True)
    is_ood = torch.zeros(24, dtype=torch.bool)
    is_ood[torch.randperm(24)[:n_ood]] = True
    kwargs = {"oodcon_fn": oodcon_loss} if implementation == "dense" else {}
    ours = supcon_two_class_loss(z, is_ood, 0.3, **kwargs)
    ref = khosla_supcon(z, is_ood.long(), 0.3)
    assert ours.item() == pytest.approx(ref.item(), rel=1e-9, abs=1e-9)
    g_ours, = torch.autograd.grad(ours, z)
    g_ref, = torch.autograd.grad(ref, z)
    torch.testing.assert_close(g_ours, g_ref, rtol=1e-7, atol=1e-9)


def test_differs_from_oodcon_when_ood_vectors_cluster():
    """OoD anchors pull OoD vectors together in SupCon; OoDCon has no OoD anchors."""
    torch.manual_seed(0)
    z = torch.randn(30, 4, dtype=torch.float64)
    is_ood = torch.arange(30) >= 15
    assert supcon_two_class_loss(z, is_ood, 0.2).item() != pytest.approx(oodcon_loss(z, is_ood, 0.2, 0.0).item())


def test_no_anchor_gives_zero_with_graph():
    z = torch.randn(2, 3, requires_grad=True)
    out = supcon_two_class_loss(z, torch.tensor([True, False]), 0.1)
    assert out.item() == 0.0 and out.requires_grad
