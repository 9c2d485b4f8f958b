"""MemoryTalker: personalised speech-driven 3D facial animation (Qt-free core)."""

__version__ = "0.1.0"
