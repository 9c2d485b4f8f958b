"""The MemoryTalker network: motion memory, encoders, decoder (torch)."""

from memorytalker.model.memorytalker import ContentOutput, MemoryTalker, StyleOutput

__all__ = ["MemoryTalker", "ContentOutput", "StyleOutput"]
