"""Keep the memory IPOPT's factorizations free inside the process (glibc), instead of handing it back to the OS.

MUMPS allocates its factors and workspace afresh for every factorization, tens of megabytes, and frees them after
it. glibc serves blocks that large with ``mmap`` and returns them with ``munmap``, so each iteration faults every
page back in: on the G1 3.0 m/s cold start (93 iterations) 1.17 million page faults, 3.0 s of system time, 12% of
the solve. With the blocks served from the heap and the heap not trimmed, the next factorization reuses the same
pages: 971 faults, the solve 29.2 s -> 25.8 s, the same iterates bit for bit (malloc's choice of address does not
touch the arithmetic). The price is that the process keeps its peak heap until it exits.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import functools

# glibc's mallopt parameters (malloc.h)
_M_TRIM_THRESHOLD = -1
_M_MMAP_THRESHOLD = -3
# blocks below this come from the heap; MUMPS's largest on the G1 running NLP are well under it
_MMAP_THRESHOLD_BYTES = 1 << 30
# free memory at the heap's top is returned to the OS only beyond this
_TRIM_THRESHOLD_BYTES = 1 << 31


@functools.cache
def retain_freed_memory() -> bool:
    """Tell glibc's malloc to serve and keep large blocks in the heap; once per process (a forked worker inherits
    the setting). Returns False where there is no glibc (macOS, musl): nothing changes there but the speed."""
    name = ctypes.util.find_library("c")
    try:
        libc = ctypes.CDLL(name)
        mallopt = libc.mallopt
    except (OSError, AttributeError, TypeError):
        return False
    mallopt.argtypes = [ctypes.c_int, ctypes.c_int]
    mallopt.restype = ctypes.c_int
    return bool(mallopt(_M_MMAP_THRESHOLD, _MMAP_THRESHOLD_BYTES)) and bool(
        mallopt(_M_TRIM_THRESHOLD, _TRIM_THRESHOLD_BYTES - 1)
    )
