"""Dilated ("atrous") convolutions computed faster on CPUs, with the same result.

A stride-1 convolution with dilation ``d`` and "same" padding ``d * (k // 2)`` is computed in
two exact rewrites (docs/performance.md, "Training throughput"):

* **taps that only see padding are dropped.** A tap ``i`` of a kernel of size ``k`` reads the
  input ``(i - k // 2) * d`` rows away: when that is at least the input's height, every read is
  padding (zero) and the tap adds nothing. DeepLabV3's ASPP rates 24 and 36 on the 16 x 16
  features of a 128 x 128 training crop at output stride 8 are such convolutions: only the
  centre tap is left, a 1 x 1 convolution (the degenerate rates of the DeepLabV3 paper, Sec. 3.3).
* **space to batch** (how TensorFlow computes ``atrous_conv2d``): the input, zero-padded to
  multiples of ``d``, is split into its ``d x d`` interleaved sub-grids, stacked along the batch;
  an undilated convolution of the sub-grids, interleaved back, is the dilated convolution.
  oneDNN's dilated depthwise kernels (EfficientNet's, at output stride 8) are several times
  slower than its undilated ones, forward and above all backward, on CPUs without AVX-512.

:class:`AtrousConv2d` is an ``nn.Conv2d`` with the same parameters and state dict that computes
its forward this way; :func:`use_atrous_convolutions` swaps it in for every eligible convolution
of a model. The ONNX export keeps the plain convolution (its graph has no input-size-dependent
rewrite baked in).
"""

from __future__ import annotations

import contextlib
import threading

import torch
import torch.nn.functional as F
from torch import nn

__all__ = ["AtrousConv2d", "atrous_conv2d", "kept_taps", "plain_convolutions", "use_atrous_convolutions"]

_plain = threading.local()


@contextlib.contextmanager
def plain_convolutions():
    """Inside it, every :class:`AtrousConv2d` is computed by torch's own convolution (FLOP
    counts of the network as written, reference values in tests)."""
    before = getattr(_plain, "on", False)
    _plain.on = True
    try:
        yield
    finally:
        _plain.on = before


def kept_taps(kernel: int, dilation: int, size: int) -> int:
    """How many taps either side of the centre can read the input: a tap ``j`` away from the
    centre reads ``j * dilation`` away, inside an input of ``size`` only if that is < size."""
    return min(kernel // 2, (size - 1) // dilation)


# oneDNN's direct depthwise kernel (jit_dw) takes "same" paddings of at most this many pixels;
# beyond it (a 5 x 5 kernel at dilation 3 or 4) it falls back to an im2col GEMM that is 10-100x
# slower (measured with ONEDNN_VERBOSE=1 on AVX2, torch 2.14.1: docs/performance.md)
DIRECT_DEPTHWISE_MAX_PADDING = 4


def sub_grid_factor(kernel: int, dilation: int) -> int:
    """The smallest divisor ``f`` of ``dilation`` such that a convolution at dilation
    ``dilation / f`` pads at most :data:`DIRECT_DEPTHWISE_MAX_PADDING` (1: none needed)."""
    return next(f for f in range(1, dilation + 1)
                if dilation % f == 0 and dilation // f * (kernel // 2) <= DIRECT_DEPTHWISE_MAX_PADDING
                or f == dilation)


def _space_to_batch(x: torch.Tensor, fh: int, fw: int) -> tuple[torch.Tensor, tuple[int, int]]:
    """[B, C, H, W] -> [fh * fw * B, C, ceil(H / fh), ceil(W / fw)], zero-padded at the bottom
    and right to multiples of (fh, fw); sub-grid (p, q) holds rows p, p + fh, ... and columns
    q, q + fw, ...."""
    b, c, h, w = x.shape
    hp, wp = -(-h // fh), -(-w // fw)
    if (hp * fh, wp * fw) != (h, w):
        x = F.pad(x, (0, wp * fw - w, 0, hp * fh - h))
    return x.reshape(b, c, hp, fh, wp, fw).permute(3, 5, 0, 1, 2, 4).reshape(fh * fw * b, c, hp, wp), (h, w)


def _batch_to_space(y: torch.Tensor, fh: int, fw: int, size: tuple[int, int]) -> torch.Tensor:
    """The inverse of :func:`_space_to_batch` (the padding cropped)."""
    n, c, hp, wp = y.shape
    b = n // (fh * fw)
    y = y.reshape(fh, fw, b, c, hp, wp).permute(2, 3, 4, 0, 5, 1).reshape(b, c, hp * fh, wp * fw)
    return y if (hp * fh, wp * fw) == tuple(size) else y[:, :, : size[0], : size[1]].contiguous()


def _depthwise_same(x: torch.Tensor, weight: torch.Tensor, dilation: tuple[int, int]) -> torch.Tensor:
    """The depthwise "same" convolution at ``dilation``, through sub-grids where the dilation's
    padding is beyond oneDNN's direct kernel."""
    kh, kw = weight.shape[-2:]
    fh, fw = sub_grid_factor(kh, dilation[0]), sub_grid_factor(kw, dilation[1])
    dh, dw = dilation[0] // fh, dilation[1] // fw
    padding = (dh * (kh // 2), dw * (kw // 2))
    if (fh, fw) == (1, 1):
        return F.conv2d(x, weight, padding=padding, dilation=(dh, dw), groups=weight.shape[0])
    grids, size = _space_to_batch(x, fh, fw)
    y = F.conv2d(grids, weight, padding=padding, dilation=(dh, dw), groups=weight.shape[0])
    return _batch_to_space(y, fh, fw, size)


class _DepthwiseAtrous(torch.autograd.Function):
    """A depthwise dilated "same" convolution (no bias) whose forward and input gradient go
    through :func:`_depthwise_same` (the input gradient of a stride-1 "same" convolution is the
    same convolution of the output gradient with the kernel flipped); the weight gradient is
    torch's."""

    @staticmethod
    def forward(ctx, x: torch.Tensor, weight: torch.Tensor, dilation: tuple[int, int]) -> torch.Tensor:
        ctx.save_for_backward(x, weight)
        ctx.dilation = dilation
        return _depthwise_same(x, weight, dilation)

    @staticmethod
    @torch.autograd.function.once_differentiable
    def backward(ctx, grad: torch.Tensor):
        x, weight = ctx.saved_tensors
        dilation = ctx.dilation
        grad = grad.contiguous()
        grad_x = _depthwise_same(grad, weight.flip(-2, -1), dilation) if ctx.needs_input_grad[0] else None
        grad_w = None
        if ctx.needs_input_grad[1]:
            kh, kw = weight.shape[-2:]
            padding = [dilation[0] * (kh // 2), dilation[1] * (kw // 2)]
            grad_w = torch.ops.aten.convolution_backward(grad, x, weight, None, [1, 1], padding, list(dilation),
                                                         False, [0, 0], weight.shape[0], [False, True, False])[1]
        return grad_x, grad_w, None


def atrous_conv2d(x: torch.Tensor, weight: torch.Tensor, bias: torch.Tensor | None, dilation: tuple[int, int],
                  groups: int = 1) -> torch.Tensor:
    """``F.conv2d(x, weight, bias, stride=1, padding=dilation * (k // 2), dilation=dilation,
    groups=groups)`` for odd kernels, through the rewrites of this module's docstring: taps
    that read only padding dropped; a depthwise convolution (``groups`` = channels) through its
    sub-grids (space to batch); a dense one by torch with its remaining taps."""
    kh, kw = weight.shape[-2:]
    th, tw = (kept_taps(kh, dilation[0], x.shape[-2]), kept_taps(kw, dilation[1], x.shape[-1]))
    if (th, tw) != (kh // 2, kw // 2):
        weight = weight[:, :, kh // 2 - th: kh // 2 + th + 1, kw // 2 - tw: kw // 2 + tw + 1]
    dh, dw = (dilation[0] if th else 1), (dilation[1] if tw else 1)
    depthwise = groups > 1 and groups == x.shape[1] == weight.shape[0]
    if (dh, dw) == (1, 1) or not depthwise:
        return F.conv2d(x, weight, bias, padding=(th * dh, tw * dw), dilation=(dh, dw), groups=groups)
    y = _DepthwiseAtrous.apply(x, weight, (dh, dw))
    return y if bias is None else y + bias[:, None, None]


class AtrousConv2d(nn.Conv2d):
    """An ``nn.Conv2d`` (stride 1, odd kernel, dilation > 1, padding ``dilation * (k // 2)``,
    zero padding) computed by :func:`atrous_conv2d`; the plain convolution while an ONNX graph,
    a TorchScript trace or a ``torch.compile`` graph is recorded (their graphs must not depend
    on the size they were recorded at), and inside :func:`plain_convolutions`."""

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        if (getattr(_plain, "on", False) or torch.onnx.is_in_onnx_export() or torch.jit.is_tracing()
                or torch.compiler.is_compiling()):
            return super().forward(x)
        return atrous_conv2d(x, self.weight, self.bias, self.dilation, self.groups)


def is_atrous(conv: nn.Module) -> bool:
    """Whether ``conv`` is a plain ``nn.Conv2d`` that :class:`AtrousConv2d` computes exactly."""
    if type(conv) is not nn.Conv2d:  # subclasses (timm's Conv2dSame) pad their own way
        return False
    k, d = conv.kernel_size, conv.dilation
    return (conv.stride == (1, 1) and conv.padding_mode == "zeros" and d != (1, 1)
            and all(n % 2 == 1 for n in k) and conv.padding == (d[0] * (k[0] // 2), d[1] * (k[1] // 2)))


def use_atrous_convolutions(model: nn.Module) -> int:
    """Makes every eligible convolution of ``model`` an :class:`AtrousConv2d`, in place (same
    parameters, same state dict keys); returns how many."""
    count = 0
    for module in model.modules():
        if is_atrous(module):
            module.__class__ = AtrousConv2d
            count += 1
    return count
