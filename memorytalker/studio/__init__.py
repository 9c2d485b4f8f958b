"""Qt-free models behind MemoryTalker Studio: session, comparison, slot inspection, speaker map."""
