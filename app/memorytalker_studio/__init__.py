"""MemoryTalker Studio: the desktop visual debugger (PySide6 + PyVista)."""
