"""Process-wide settings for the penumbra command and its worker processes.

Page faults on freshly mapped memory are expensive on virtual machines like the ones
penumbra runs on (measured here: filling a fresh 16 MB array takes ~10 ms, a reused one
~1 ms). glibc returns large freed blocks to the kernel, so every frame's buffers would
fault again; keeping them in the heap makes repeated renders reuse resident pages.
"""
from __future__ import annotations

import ctypes
import ctypes.util
import os

M_TRIM_THRESHOLD = -1
M_MMAP_THRESHOLD = -3


def keep_freed_memory() -> bool:
    """Ask glibc to serve large blocks from the heap and never trim it. Returns whether
    the allocator accepted (False on other C libraries, where nothing changes)."""
    try:  # the symbols this process already links (glibc's malloc among them): no search
        mallopt = ctypes.CDLL(None).mallopt
    except (OSError, AttributeError):
        name = ctypes.util.find_library("c")  # runs ldconfig/gcc: tens of ms, so only as a fallback
        if not name:
            return False
        try:
            mallopt = ctypes.CDLL(name).mallopt
        except (OSError, AttributeError):
            return False
    return bool(mallopt(M_MMAP_THRESHOLD, 1 << 30)) and bool(mallopt(M_TRIM_THRESHOLD, 2**31 - 1))


def worker_threads(workers: int) -> int:
    """Threads for numba and OpenMP (FLIP) in each of `workers` processes on this
    machine: its share of the cores, at least 1 (workers × threads ≤ cores:
    oversubscribed spinning threads stall each other — FLIP at 2 × 2 threads on 2 cores
    is slower than one process)."""
    return max(1, (os.cpu_count() or 1) // workers)


def thread_environment(threads: int) -> dict:
    """The environment that gives a process `threads` numba and OpenMP threads (set
    before numba is imported)."""
    return {"NUMBA_NUM_THREADS": str(threads), "OMP_NUM_THREADS": str(threads)}
