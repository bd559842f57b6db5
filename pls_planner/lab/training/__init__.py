"""Training (the node never loads it): the dataset as tensors, training, the held-out metrics,
the candidate evaluation, the ONNX export and the geometry model's training."""
