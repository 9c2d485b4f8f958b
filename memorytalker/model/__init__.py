"""The MemoryTalker network (torch modules), its checkpoints and the inference engine.

``memorytalker.model.memorytalker`` holds the ``nn.Module``; ``checkpoint`` reads and writes
safetensors checkpoints; ``inference`` turns audio into an :class:`InferenceResult`. The torch
modules are imported lazily so that importing the engine's data types stays cheap.
"""

from typing import TYPE_CHECKING

if TYPE_CHECKING:  # pragma: no cover
    from memorytalker.model.memorytalker import ContentOutput, MemoryTalker, StyleOutput

__all__ = ["MemoryTalker", "ContentOutput", "StyleOutput"]


def __getattr__(name: str) -> type:
    if name in __all__:
        from memorytalker.model import memorytalker as _m

        return getattr(_m, name)
    raise AttributeError(f"module 'memorytalker.model' has no attribute {name!r}")
