"""Deployment: exported models (ONNX, TorchScript) and the streaming predictor. These read
checkpoints and never train."""
