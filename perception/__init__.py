"""perception: camera capture, ONNX inference of the BEV fields (structure, target, observability),
the depth-based baseline front end; `perception/training/` (PyTorch, the `train` extra) holds the model,
losses, dataset, training, evaluation and export. Nothing outside `training/` imports torch."""
