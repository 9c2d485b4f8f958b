"""Data: phone inventory, speech synthesis, the synthetic corpus and dataset loaders."""
