"""A network's identity for the files made for it: the sha256 of its weights."""

from __future__ import annotations

import hashlib

from torch import nn


def weights_sha256(model: nn.Module) -> str:
    """SHA-256 (hex) of ``model``'s state: every entry's name, shape and values in order, floating
    point ones as float32 (so a checkpoint and the fp32 weights file exported from it agree),
    others as they are. A calibration records it (``Calibration.network_sha256``) and is refused
    for a network of other weights."""
    digest = hashlib.sha256()
    for name, tensor in model.state_dict().items():
        t = tensor.detach().cpu()
        t = t.float() if t.is_floating_point() else t
        digest.update(f"{name}:{tuple(t.shape)}:{t.dtype}\n".encode())
        digest.update(t.contiguous().numpy().tobytes())
    return digest.hexdigest()
