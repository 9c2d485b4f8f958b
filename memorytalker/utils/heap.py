"""Process memory policy for long clips: large freed buffers go back to the OS.

glibc's malloc raises its mmap threshold after each large free (up to 32 MiB), so the
transient arrays of a long clip's encode and decode (whisper activations per 30 s window,
decode windows of a few thousand frames) are then carved from the heap and stay resident after
they are freed: opening a 10-minute clip left the studio ~300 MB larger than the data it
keeps. :func:`return_large_frees_to_os` fixes the threshold at 1 MiB (``mallopt``), so every
block from 1 MiB up is its own mapping, unmapped on free. A no-op where the C library is not
glibc.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import logging

log = logging.getLogger(__name__)

__all__ = ["return_large_frees_to_os", "MMAP_THRESHOLD"]

MMAP_THRESHOLD = 1 << 20
"""Bytes from which an allocation gets its own mapping (glibc's default starts at 128 KiB and
grows with each large free)."""
_M_MMAP_THRESHOLD = -3      # glibc's mallopt parameter number


def return_large_frees_to_os(threshold: int = MMAP_THRESHOLD) -> bool:
    """Fix glibc's mmap threshold at ``threshold`` bytes for this process (see the module
    docstring). Returns True when it was applied, False without glibc."""
    name = ctypes.util.find_library("c")
    try:
        libc = ctypes.CDLL(name or "libc.so.6")
        mallopt = libc.mallopt
    except (OSError, AttributeError):
        return False
    mallopt.argtypes = (ctypes.c_int, ctypes.c_int)
    mallopt.restype = ctypes.c_int
    ok = bool(mallopt(_M_MMAP_THRESHOLD, int(threshold)))
    log.debug("mmap threshold %d bytes: %s", threshold, "set" if ok else "refused")
    return ok
