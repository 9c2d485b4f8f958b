"""Two-stage training: the training loop, losses and the on-disk feature cache."""
