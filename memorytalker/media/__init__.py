"""Media I/O: audio loading and mel, the face asset and templates, offscreen rendering, export."""
