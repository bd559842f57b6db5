"""Training code the node never loads: the dataset as tensors, training, the held-out metrics,
the candidate evaluation and the model benchmark."""
