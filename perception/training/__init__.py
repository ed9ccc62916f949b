"""AquaBEV-Nav training (PyTorch): model, objectives, dataset, training, evaluation, ONNX export."""
