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


def quantize_int8(fp32: str | Path, out: str | Path, calibration: list[Path], size: tuple[int, int],
                  method: str = "minmax") -> Path:
    """Writes the int8 graph of the fp32 graph ``fp32`` to ``out``, activation ranges from the
    frames ``calibration`` at ``size`` (``minmax``, or ``entropy`` / ``percentile``)."""
    from onnxruntime.quantization import CalibrationMethod, QuantFormat, QuantType, quantize_static
    from onnxruntime.quantization.shape_inference import quant_pre_process

    methods = {"minmax": CalibrationMethod.MinMax, "entropy": CalibrationMethod.Entropy,
               "percentile": CalibrationMethod.Percentile}
    if method not in methods:
        raise ValueError(f"calibration method {method!r} is not one of {sorted(methods)}")
    if not calibration:
        raise ValueError("int8 quantisation needs calibration frames")
    with tempfile.TemporaryDirectory() as tmp:
        prepared = Path(tmp) / "prepared.onnx"
        quant_pre_process(str(fp32), str(prepared), skip_symbolic_shape=True)  # shapes and graph clean-up
        quantize_static(str(prepared), str(out), FrameReader(calibration, size), quant_format=QuantFormat.QDQ,
                        activation_type=QuantType.QUInt8, weight_type=QuantType.QInt8, per_channel=True,
                        calibrate_method=methods[method])
    return Path(out)
