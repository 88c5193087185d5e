"""Running a trained network on a robot: ONNX graphs (fp32, int8) and a frame-by-frame predictor."""
