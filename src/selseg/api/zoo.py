"""The shipped networks as a user calls them: list them, and write a checkpoint's network as
a weights file (what the zoo ships, :mod:`selseg.model.zoo`)."""

from __future__ import annotations

from pathlib import Path

from selseg.api.network import checkpoint_file
from selseg.api.paths import check_not_an_input, check_output_file
from selseg.model.checkpoint import write_weights_file
from selseg.model.zoo import ShippedNetwork, file_sha256, shipped_networks


def list_models() -> list[ShippedNetwork]:
    """The shipped networks, in the registry's order."""
    return list(shipped_networks().values())


def export_weights(checkpoint, out: str | Path, *, half: bool = True, overwrite: bool = False) -> tuple[Path, str]:
    """Writes the network of ``checkpoint`` (a path or a shipped name) as a safetensors weights
    file ``out`` (weights and metadata only; floating tensors fp16 with ``half``); returns
    (``out``, its sha256). An existing ``out`` is refused without ``overwrite``."""
    source = checkpoint_file(checkpoint)
    out = Path(out)
    if out.suffix != ".safetensors":
        from selseg.api.arguments import ArgumentError

        raise ArgumentError(f"out={out}: a weights file is named NAME.safetensors")
    check_output_file(out)
    check_not_an_input([out], [source])
    if out.exists() and not overwrite:
        from selseg.api.arguments import ArgumentError

        raise ArgumentError(f"out={out} exists; give overwrite (--overwrite) to replace it")
    write_weights_file(source, out, half=half)
    return out, file_sha256(out)


REFERENCE_FRAMES = ("0001TP_008550.jpg", "0001TP_010020.jpg", "Seq05VD_f02610.jpg")  # in CamVid test


def reference_outputs(checkpoint: str | Path, frames: list[Path]) -> list[dict]:
    """What a network makes of ``frames`` through :class:`~selseg.deployment.predictor.Predictor`
    at their own size (pre- and post-processing included): per frame the pixels of each
    predicted class and the mean OoD probability. Recorded when a network is shipped
    (:func:`~selseg.model.zoo.reference_file`), compared in CI: a change of weights or of pre-processing shows."""
    import numpy as np

    from selseg.data.image_io import read_rgb
    from selseg.deployment.predictor import Predictor

    predictor = Predictor(checkpoint)
    out = []
    for frame in frames:
        p = predictor(read_rgb(frame))
        counts = np.bincount(p.seg_ids.ravel(), minlength=predictor.class_table.num_classes)
        out.append({"frame": frame.name, "pixels": int(p.seg_ids.size), "class_pixels": counts.tolist(),
                    "mean_ood_probability": float(p.ood_probability.mean())})
    return out
