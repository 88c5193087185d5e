"""int8 static quantisation of an exported ONNX graph with onnxruntime's own tools: QDQ format,
int8 weights per output channel, uint8 activations with ranges calibrated on real frames."""

from __future__ import annotations

import tempfile
from pathlib import Path

import numpy as np
from selseg.data.image_io import read_rgb, resized


class FrameReader:
    """onnxruntime's CalibrationDataReader over image files: each as ``images`` [1, 3, H, W]
    float32 RGB in [0, 1] at ``size`` (H, W), the exported graph's input."""

    def __init__(self, files: list[Path], size: tuple[int, int]) -> None:
        self.files, self.size = list(files), size
        self._next = 0

    def get_next(self) -> dict | None:
        if self._next >= len(self.files):
            return None
        frame = read_rgb(self.files[self._next])
        self._next += 1
        frame = resized(frame, self.size)
        return {"images": (frame.astype(np.float32) / 255.0).transpose(2, 0, 1)[None].copy()}

    def rewind(self) -> None:
        self._next = 0


# inputs of these operators that are shapes, sizes, pads or indices, never activations
SHAPE_INPUTS = {"Pad": (1, 2), "Reshape": (1,), "Resize": (1, 2, 3), "Upsample": (1,), "Slice": (1, 2, 3, 4),
                "Expand": (1,), "ConstantOfShape": (0,), "Tile": (1,), "Range": (0, 1, 2), "Unsqueeze": (1,),
                "Squeeze": (1,), "Gather": (1,), "OneHot": (1,), "TopK": (1,)}


# the network's own computation: never part of the shape arithmetic, however it is reached
COMPUTE_OPS = frozenset({"Conv", "ConvTranspose", "MatMul", "Gemm", "BatchNormalization"})


def shape_arithmetic(model) -> list[str]:
    """Names of the nodes that compute shapes (pad sizes, resize targets, slice bounds) from
    ``Shape`` of activations: every node upstream of a shape input of :data:`SHAPE_INPUTS`,
    up to and including ``Shape`` / ``Size`` nodes, never a node of :data:`COMPUTE_OPS` (a
    walk that reached one stops there, so an odd graph cannot leave the network in float).
    Quantised, their values would be rounded to the scale calibrated at one frame size: a
    padded branch one pixel short at every other size (a ResNet-D average-pool shortcut,
    ceil-mode 'same' padding)."""
    producer = {out: node for node in model.graph.node for out in node.output}
    found: dict[str, None] = {}
    stack = [node.input[i] for node in model.graph.node for i in SHAPE_INPUTS.get(node.op_type, ())
             if i < len(node.input) and node.input[i]]
    while stack:
        node = producer.get(stack.pop())
        if node is None or node.name in found or node.op_type in COMPUTE_OPS:
            continue
        found[node.name] = None
        if node.op_type not in ("Shape", "Size"):
            stack.extend(i for i in node.input if i)
    return list(found)


def quantize_int8(fp32: str | Path, out: str | Path, calibration: list[Path], size: tuple[int, int],
                  method: str = "minmax") -> Path:
    """Writes the int8 graph of the fp32 graph ``fp32`` to ``out``, activation ranges from the
    frames ``calibration`` at ``size`` (``minmax``, or ``entropy`` / ``percentile``); the
    graph's shape arithmetic stays in float (:func:`shape_arithmetic`), so the int8 graph runs
    at every size the fp32 graph runs at."""
    from onnxruntime.quantization import CalibrationMethod, QuantFormat, QuantType, quantize_static
    from onnxruntime.quantization.shape_inference import quant_pre_process

    methods = {"minmax": CalibrationMethod.MinMax, "entropy": CalibrationMethod.Entropy,
               "percentile": CalibrationMethod.Percentile}
    if method not in methods:
        raise ValueError(f"calibration method {method!r} is not one of {sorted(methods)}")
    if not calibration:
        raise ValueError("int8 quantisation needs calibration frames")
    import onnx

    with tempfile.TemporaryDirectory() as tmp:
        prepared = Path(tmp) / "prepared.onnx"
        quant_pre_process(str(fp32), str(prepared), skip_symbolic_shape=True)  # shapes and graph clean-up
        quantize_static(str(prepared), str(out), FrameReader(calibration, size), quant_format=QuantFormat.QDQ,
                        activation_type=QuantType.QUInt8, weight_type=QuantType.QInt8, per_channel=True,
                        calibrate_method=methods[method],
                        nodes_to_exclude=shape_arithmetic(onnx.load(str(prepared))))
    return Path(out)
