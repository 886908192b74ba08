"""Process-wide settings for the penumbra command (not for library use).

Page faults on freshly mapped memory are expensive on virtual machines like the ones
penumbra runs on (measured here: filling a fresh 16 MB array takes ~10 ms, a reused one
~1 ms). glibc returns large freed blocks to the kernel, so every frame's buffers would
fault again; keeping them in the heap makes repeated renders reuse resident pages.
"""
from __future__ import annotations

import ctypes
import ctypes.util

M_TRIM_THRESHOLD = -1
M_MMAP_THRESHOLD = -3


def keep_freed_memory() -> bool:
    """Ask glibc to serve large blocks from the heap and never trim it. Returns whether
    the allocator accepted (False on other C libraries, where nothing changes)."""
    name = ctypes.util.find_library("c")
    if not name:
        return False
    try:
        libc = ctypes.CDLL(name)
        mallopt = libc.mallopt
    except (OSError, AttributeError):
        return False
    return bool(mallopt(M_MMAP_THRESHOLD, 1 << 30)) and bool(mallopt(M_TRIM_THRESHOLD, 2**31 - 1))
