"""The streamed OoDCon against the straightforward implementation."""

import pytest
import torch

from selseg.losses.oodcon import oodcon_loss
from selseg.losses.oodcon_streamed import block_size, streamed_label_noise_keep, streamed_oodcon_loss
from selseg.losses.pair_masks import label_noise_keep


def both(z, is_ood, tau, ratio, budget):
    z1 = z.detach().clone().requires_grad_()
    z2 = z.detach().clone().requires_grad_()
    a, b = oodcon_loss(z1, is_ood, tau, ratio), streamed_oodcon_loss(z2, is_ood, tau, ratio, budget_bytes=budget)
    a.backward()
    b.backward()
    return a, b, z1.grad, z2.grad


@pytest.mark.parametrize("seed", range(6))
def test_value_and_gradient_match_in_float32(seed):
    g = torch.Generator().manual_seed(seed)
    n = int(torch.randint(3, 700, (1,), generator=g))
    frac = float(torch.rand(1, generator=g))
    ratio = [0.0, 0.1, 0.2, 0.5][seed % 4]
    z = torch.randn(n, 32, generator=g)
    is_ood = torch.rand(n, generator=g) < frac
    budget = int(torch.randint(2_000, 200_000, (1,), generator=g))  # many blocks, uneven sizes
    a, b, ga, gb = both(z, is_ood, 0.1, ratio, budget)
    torch.testing.assert_close(b, a, rtol=1e-5, atol=1e-5)
    torch.testing.assert_close(gb, ga, rtol=1e-5, atol=1e-6)


@pytest.mark.parametrize("n_id", [0, 1, 2])
def test_degenerate_cases(n_id):
    z = torch.randn(7, 4)
    is_ood = torch.ones(7, dtype=torch.bool)
    is_ood[:n_id] = False
    a, b, ga, gb = both(z, is_ood, 0.2, 0.3, 1000)
    assert torch.isfinite(b)
    torch.testing.assert_close(b, a)
    torch.testing.assert_close(gb, ga)


def test_no_ood_and_all_kept():
    z = torch.randn(100, 8)
    a, b, ga, gb = both(z, torch.zeros(100, dtype=torch.bool), 0.07, 0.2, 3000)
    torch.testing.assert_close(b, a, rtol=1e-5, atol=1e-5)
    torch.testing.assert_close(gb, ga, rtol=1e-5, atol=1e-6)


def test_label_noise_mask_streamed_equals_dense():
    g = torch.Generator().manual_seed(1)
    u = torch.nn.functional.normalize(torch.randn(500, 16, generator=g), dim=1)
    is_ood = torch.rand(500, generator=g) < 0.3
    assert torch.equal(streamed_label_noise_keep(u, is_ood, 0.2, 5000), label_noise_keep(u, is_ood, 0.2))


@pytest.mark.parametrize("dtype", [torch.float16, torch.bfloat16])
def test_half_precision_inputs_accumulate_in_float32(dtype):
    g = torch.Generator().manual_seed(2)
    z = torch.randn(300, 16, generator=g)
    is_ood = torch.rand(300, generator=g) < 0.3
    ref = oodcon_loss(z, is_ood)
    got = streamed_oodcon_loss(z.to(dtype), is_ood)
    assert got.dtype == torch.float32
    assert got.item() == pytest.approx(ref.item(), rel=1e-2)
    zh = z.to(dtype).requires_grad_()
    streamed_oodcon_loss(zh, is_ood).backward()
    assert zh.grad.dtype == dtype and torch.isfinite(zh.grad.float()).all()


def test_block_size_respects_the_budget():
    assert block_size(1000, 8 * 1000 * 10) == 10
    assert block_size(10, 10**9) == 10
    assert block_size(10**6, 1) == 1
