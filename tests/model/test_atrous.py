"""The atrous rewrites against torch's own dilated convolution: values and gradients."""

import itertools

import pytest
import torch
import torch.nn.functional as F

from selseg import build_model
from selseg.model.atrous import (AtrousConv2d, atrous_conv2d, kept_taps, plain_convolutions, sub_grid_factor,
                                 use_atrous_convolutions)

CASES = list(itertools.product([3, 5], [2, 3, 4, 12, 36], [(5, 7), (16, 16), (17, 30), (23, 16)], ["dense", "depthwise"]))


@pytest.mark.parametrize("kernel,dilation,size,kind", CASES)
def test_equals_torch_dilated_convolution_in_values_and_gradients(kernel, dilation, size, kind):
    torch.manual_seed(0)
    channels = 6
    groups = channels if kind == "depthwise" else 1
    x = torch.randn(2, channels, *size, dtype=torch.float64, requires_grad=True)
    w = torch.randn(4 if groups == 1 else channels, channels // groups, kernel, kernel, dtype=torch.float64,
                    requires_grad=True)
    b = torch.randn(w.shape[0], dtype=torch.float64, requires_grad=True)
    reference = F.conv2d(x, w, b, padding=dilation * (kernel // 2), dilation=dilation, groups=groups)
    ours = atrous_conv2d(x, w, b, (dilation, dilation), groups)
    torch.testing.assert_close(ours, reference, rtol=0, atol=1e-10)
    grad = torch.randn_like(reference)
    for got, want in zip(torch.autograd.grad(ours, (x, w, b), grad), torch.autograd.grad(reference, (x, w, b), grad)):
        torch.testing.assert_close(got, want, rtol=0, atol=1e-10)


def test_unequal_dilations_and_a_kernel_taller_than_wide():
    torch.manual_seed(1)
    x = torch.randn(1, 3, 11, 9, dtype=torch.float64, requires_grad=True)
    w = torch.randn(3, 1, 5, 3, dtype=torch.float64, requires_grad=True)
    reference = F.conv2d(x, w, padding=(2 * 4, 1 * 2), dilation=(4, 2), groups=3)
    ours = atrous_conv2d(x, w, None, (4, 2), 3)
    torch.testing.assert_close(ours, reference, rtol=0, atol=1e-10)
    grad = torch.randn_like(reference)
    for got, want in zip(torch.autograd.grad(ours, (x, w), grad), torch.autograd.grad(reference, (x, w), grad)):
        torch.testing.assert_close(got, want, rtol=0, atol=1e-10)


def test_taps_that_read_only_padding_are_counted_by_hand():
    assert kept_taps(3, 36, 16) == 0  # every off-centre tap is 36 rows away: outside a 16-row input
    assert kept_taps(3, 12, 16) == 1  # 12 < 16: inside
    assert kept_taps(5, 4, 16) == 2
    assert kept_taps(5, 8, 16) == 1  # 8 inside, 16 outside
    assert kept_taps(5, 4, 5) == 1


def test_sub_grid_factor_keeps_the_padding_within_the_direct_kernel():
    assert sub_grid_factor(5, 4) == 2  # dilation 2 left: padding 4
    assert sub_grid_factor(5, 2) == 1
    assert sub_grid_factor(3, 4) == 1  # padding 4 already
    assert sub_grid_factor(5, 3) == 3
    assert sub_grid_factor(3, 8) == 2


@pytest.mark.parametrize("backbone,stride", [("tf_efficientnet_lite0", 8), ("resnet18", 8), ("tf_efficientnet_lite0", 16)])
def test_a_built_network_equals_its_plain_convolutions_forward_and_backward(backbone, stride):
    torch.manual_seed(0)
    model = build_model(4, backbone, output_stride=stride).double().train()
    rewritten = [name for name, m in model.named_modules() if isinstance(m, AtrousConv2d)]
    assert rewritten, "the network's dilated convolutions are rewritten"
    x = torch.rand(2, 3, 72, 88, dtype=torch.float64)

    def run():
        model.zero_grad(set_to_none=True)
        out = model(x, return_embeddings=True)
        (out["seg_logits"].square().mean() + out["ood_logits"].mean() + out["projections"].square().mean()).backward()
        return out, {n: p.grad.clone() for n, p in model.named_parameters() if p.grad is not None}

    torch.manual_seed(1)
    ours, ours_grads = run()
    with plain_convolutions():
        torch.manual_seed(1)
        reference, reference_grads = run()
    for key in ("seg_logits", "ood_logits", "projections"):
        torch.testing.assert_close(ours[key], reference[key], rtol=1e-9, atol=1e-9)
    assert ours_grads.keys() == reference_grads.keys()
    for name in ours_grads:
        torch.testing.assert_close(ours_grads[name], reference_grads[name], rtol=1e-7, atol=1e-9, msg=name)


def test_the_rewrite_keeps_parameters_and_state_dict_keys():
    torch.manual_seed(0)
    plain = torch.nn.Sequential(torch.nn.Conv2d(4, 4, 3, padding=2, dilation=2), torch.nn.Conv2d(4, 4, 3, padding=1),
                                torch.nn.Conv2d(4, 4, 3, padding=4, dilation=2), torch.nn.Conv2d(4, 4, 3, stride=2,
                                                                                                  padding=2, dilation=2))
    keys = list(plain.state_dict())
    assert use_atrous_convolutions(plain) == 1  # undilated, not "same" padded, strided: left alone
    assert isinstance(plain[0], AtrousConv2d) and type(plain[1]) is torch.nn.Conv2d
    assert type(plain[2]) is torch.nn.Conv2d and type(plain[3]) is torch.nn.Conv2d
    assert list(plain.state_dict()) == keys


def test_a_trace_records_the_plain_convolution():
    conv = torch.nn.Conv2d(2, 2, 3, padding=12, dilation=12)
    use_atrous_convolutions(conv)
    traced = torch.jit.trace(conv, torch.randn(1, 2, 8, 8))
    x = torch.randn(1, 2, 40, 40)  # taps the 8 x 8 trace would have dropped are inside this input
    torch.testing.assert_close(traced(x), F.conv2d(x, conv.weight, conv.bias, padding=12, dilation=12))
