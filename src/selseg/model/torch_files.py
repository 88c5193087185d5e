"""Why ``torch.load(weights_only=True)`` failed on a file, in selseg's words."""

from __future__ import annotations

import zipfile
from pathlib import Path


def load_failure(path: Path, err: Exception) -> str:
    """Why torch.load failed, in words that fit selseg (never torch's advice to load with
    ``weights_only=False``, which would run whatever code the file holds)."""
    with open(path, "rb") as f:
        head = f.read(2)
    if not head:
        return "the file is empty"
    if not zipfile.is_zipfile(path) and head[:1] != b"\x80":  # a zip archive, or a legacy pickle
        return "neither a zip archive nor a pickle: not a PyTorch checkpoint file"
    if "weights_only" in str(err) or "Unsupported global" in str(err):
        return ("it holds Python objects besides tensors and plain containers; selseg loads only weights "
                "(weights_only=True), so it does not load this file")
    reason = str(err).strip().splitlines()[0] if str(err).strip() else type(err).__name__
    return reason[:200]
