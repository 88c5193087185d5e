"""Inference-time folding of BatchNorm into the convolution before it: the same function in
fewer kernels (every 1x1 layer of the OoD decoder is a convolution followed by a BatchNorm)."""

from __future__ import annotations

import copy

from torch import nn
from torch.nn.utils.fusion import fuse_conv_bn_eval

from selseg.model.atrous import AtrousConv2d

# convolutions whose weight and bias are the whole layer (timm's Conv2dSame pads its own way)
_CONVS = (nn.Conv2d, AtrousConv2d)


def _fuse_sequential(seq: nn.Sequential) -> int:
    fused = 0
    names = list(seq._modules)
    for a, b in zip(names, names[1:]):
        conv, bn = seq._modules[a], seq._modules[b]
        if type(conv) in _CONVS and type(bn) is nn.BatchNorm2d:
            seq._modules[a] = fuse_conv_bn_eval(conv, bn)
            seq._modules[b] = nn.Identity()
            fused += 1
    return fused


def _fuse_named_pairs(module: nn.Module) -> int:
    """ResNet-style blocks: ``convN`` followed in ``forward`` by ``bnN``."""
    fused = 0
    for name, child in list(module._modules.items()):
        if type(child) in _CONVS and name.startswith("conv"):
            bn_name = "bn" + name[len("conv"):]
            bn = module._modules.get(bn_name)
            if type(bn) is nn.BatchNorm2d:
                module._modules[name] = fuse_conv_bn_eval(child, bn)
                module._modules[bn_name] = nn.Identity()
                fused += 1
    return fused


def fuse_for_inference(model: nn.Module) -> tuple[nn.Module, int]:
    """An eval-mode copy of ``model`` with every Conv2d -> BatchNorm2d pair folded (pairs
    adjacent in an ``nn.Sequential``, or ``convN`` / ``bnN`` attributes of one block as in
    timm's ResNets); returns the copy and the number of pairs fused. The copy is for
    inference only: its outputs equal the eval-mode outputs of ``model`` up to rounding."""
    fused_model = copy.deepcopy(model).eval()
    count = 0
    for module in list(fused_model.modules()):
        if isinstance(module, nn.Sequential):
            count += _fuse_sequential(module)
        else:
            count += _fuse_named_pairs(module)
    return fused_model, count
