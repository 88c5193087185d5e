"""OoDCon against a brute-force loop written from the paper's Eqs. 3-5."""

import math

import pytest
import torch

from selseg import oodcon_loss
from selseg.losses.pair_masks import label_noise_keep, rejected_count


def brute_force_oodcon(z, is_ood, tau, ratio):
    """Independent reference: explicit loops over anchors, positives and denominators."""
    z = [[x / math.sqrt(sum(y * y for y in v)) for x in v] for v in z.tolist()]
    ood = is_ood.tolist()
    n = len(z)
    dot = lambda a, b: sum(x * y for x, y in zip(z[a], z[b]))
    ind = [i for i in range(n) if not ood[i]]
    ood_idx = [i for i in range(n) if ood[i]]
    k = math.floor(ratio * len(ood_idx) + 1e-9)
    score = {i: max(dot(i, j) for j in ind) for i in ood_idx} if ind else {}
    dropped = set(sorted(ood_idx, key=lambda i: -score[i])[:k])
    total, anchors = 0.0, 0
    for a in ind:
        denom = sum(math.exp(dot(a, c) / tau) for c in range(n) if c != a and c not in dropped)
        pos = [b for b in ind if b != a]
        if not pos:
            continue
        total += sum(-math.log(math.exp(dot(a, b) / tau) / denom) for b in pos) / len(pos)
        anchors += 1
    return total / anchors if anchors else 0.0


def khosla_supcon_one_class(z, tau):
    """SupCon of Khosla et al. (their reference formulation) with every label equal."""
    f = torch.nn.functional.normalize(z.double(), dim=1)
    logits = f @ f.T / tau
    logits = logits - logits.max(dim=1, keepdim=True).values.detach()
    n = z.shape[0]
    logits_mask = 1 - torch.eye(n, dtype=torch.double)
    mask = torch.ones(n, n, dtype=torch.double) * logits_mask
    exp_logits = torch.exp(logits) * logits_mask
    log_prob = logits - torch.log(exp_logits.sum(1, keepdim=True))
    mean_log_prob_pos = (mask * log_prob).sum(1) / mask.sum(1)
    return (-(tau / tau) * mean_log_prob_pos).mean()


@pytest.mark.parametrize("ratio", [0.0, 0.2, 0.5])
@pytest.mark.parametrize("seed", range(4))
def test_value_matches_brute_force(seed, ratio):
    g = torch.Generator().manual_seed(seed)
    n = int(torch.randint(4, 30, (1,), generator=g))
    z = torch.randn(n, 5, generator=g, dtype=torch.float64)
    is_ood = torch.rand(n, generator=g) < 0.4
    is_ood[:2] = False
    got = oodcon_loss(z, is_ood, temperature=0.3, rejection_ratio=ratio)
    assert got.item() == pytest.approx(brute_force_oodcon(z, is_ood, 0.3, ratio), rel=1e-5)


def test_label_noise_mask_changes_the_value():
    g = torch.Generator().manual_seed(3)
    z = torch.randn(20, 4, generator=g, dtype=torch.float64)
    is_ood = torch.arange(20) >= 8
    assert oodcon_loss(z, is_ood, 0.2, 0.0).item() != pytest.approx(oodcon_loss(z, is_ood, 0.2, 0.5).item())


@pytest.mark.parametrize("ratio", [0.0, 0.25])
def test_gradient_matches_brute_force_finite_differences(ratio):
    g = torch.Generator().manual_seed(11)
    z = torch.randn(9, 3, generator=g, dtype=torch.float64, requires_grad=True)
    is_ood = torch.tensor([0, 0, 1, 0, 1, 1, 0, 1, 0], dtype=torch.bool)
    oodcon_loss(z, is_ood, 0.5, ratio).backward()
    eps = 1e-6
    numeric = torch.zeros_like(z)
    for i in range(z.shape[0]):
        for j in range(z.shape[1]):
            zp, zm = z.detach().clone(), z.detach().clone()
            zp[i, j] += eps
            zm[i, j] -= eps
            numeric[i, j] = (brute_force_oodcon(zp, is_ood, 0.5, ratio)
                             - brute_force_oodcon(zm, is_ood, 0.5, ratio)) / (2 * eps)
    torch.testing.assert_close(z.grad, numeric, rtol=1e-4, atol=1e-6)


def test_dropped_ood_vectors_receive_no_gradient():
    g = torch.Generator().manual_seed(5)
    z = torch.randn(12, 4, generator=g, requires_grad=True)
    is_ood = torch.arange(12) >= 6
    oodcon_loss(z, is_ood, 0.1, 0.5).backward()
    keep = label_noise_keep(torch.nn.functional.normalize(z.detach(), dim=1), is_ood, 0.5)
    assert (~keep).sum() == 3
    assert torch.all(z.grad[~keep] == 0)
    assert torch.all(z.grad[keep].abs().sum(1) > 0)


def test_no_ood_vectors_equals_supcon_of_khosla():
    z = torch.randn(16, 8, dtype=torch.float64)
    got = oodcon_loss(z, torch.zeros(16, dtype=torch.bool), temperature=0.07, rejection_ratio=0.2)
    assert got.item() == pytest.approx(khosla_supcon_one_class(z, 0.07).item(), rel=1e-10)


def test_ratio_floor():
    assert rejected_count(9, 0.2) == 1
    assert rejected_count(10, 0.2) == 2
    assert rejected_count(4, 0.2) == 0
    with pytest.raises(ValueError):
        rejected_count(4, 1.0)


@pytest.mark.parametrize("n_id", [0, 1])
def test_fewer_than_two_in_distribution_vectors_gives_zero_with_graph(n_id):
    z = torch.randn(6, 4, requires_grad=True)
    is_ood = torch.ones(6, dtype=torch.bool)
    is_ood[:n_id] = False
    loss = oodcon_loss(z, is_ood)
    assert loss.item() == 0.0 and loss.requires_grad
    loss.backward()
    assert torch.all(z.grad == 0)


def test_empty_input_is_zero_not_nan():
    z = torch.zeros(0, 4, requires_grad=True)
    loss = oodcon_loss(z, torch.zeros(0, dtype=torch.bool))
    assert loss.item() == 0.0


def test_stable_for_tiny_temperature_and_large_values():
    z = torch.randn(64, 16) * 1e4
    is_ood = torch.arange(64) % 3 == 0
    loss = oodcon_loss(z, is_ood, temperature=1e-3)
    assert torch.isfinite(loss)
    ref = oodcon_loss(z.double(), is_ood, temperature=1e-3)
    assert loss.item() == pytest.approx(ref.item(), rel=1e-4)


def test_under_autocast_matches_float32():
    z = torch.randn(40, 16, requires_grad=True)
    is_ood = torch.arange(40) % 4 == 0
    ref = oodcon_loss(z, is_ood)
    with torch.autocast("cpu", dtype=torch.bfloat16):
        got = oodcon_loss(z.to(torch.bfloat16), is_ood)
    assert got.dtype == torch.float32
    assert got.item() == pytest.approx(ref.item(), rel=2e-2)


def test_bad_shapes_are_refused():
    with pytest.raises(ValueError, match="expected z"):
        oodcon_loss(torch.randn(5, 3), torch.zeros(4, dtype=torch.bool))
    with pytest.raises(ValueError, match="temperature"):
        oodcon_loss(torch.randn(5, 3), torch.zeros(5, dtype=torch.bool), temperature=0.0)
