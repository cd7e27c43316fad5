"""Process-wide settings IPOPT's linear algebra runs best and reproducibly under.

**Freed memory stays in the heap** (glibc), instead of going back to the OS. MUMPS allocates its factors and
workspace afresh for every factorization, tens of megabytes, and frees them after it. glibc serves blocks that
large with ``mmap`` and returns them with ``munmap``, so each iteration faults every page back in: on the G1
3.0 m/s cold start (93 iterations) 1.17 million page faults, 3.0 s of system time, 12% of the solve. With the
blocks served from the heap and the heap not trimmed, the next factorization reuses the same pages: 971 faults,
the solve 29.2 s -> 25.8 s, the same iterates bit for bit (malloc's choice of address does not touch the
arithmetic). The price is that the process keeps its peak heap until it exits.

**CasADi's BLAS runs on one thread.** MUMPS's dense kernels go through the OpenBLAS that CasADi bundles, which
starts one thread per core unless ``OPENBLAS_NUM_THREADS`` says otherwise. The fronts of a gait's KKT matrix are too
small to gain from threads (the G1 full problem: 14.4 s against 14.9 s for 40 iterations on two), the library's two
chains already use both cores, and the thread count changes the rounding, hence IPOPT's path: the G1 relaxed stage
on a coarse mesh took 57 iterations with two threads and 63 with one. One thread everywhere makes a library the same
on any machine, whatever its core count or environment.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import functools
from pathlib import Path

import casadi

# glibc's mallopt parameters (malloc.h)
_M_TRIM_THRESHOLD = -1
_M_MMAP_THRESHOLD = -3
# blocks below this come from the heap; MUMPS's largest on the G1 running NLP are well under it
_MMAP_THRESHOLD_BYTES = 1 << 30
# free memory at the heap's top is returned to the OS only beyond this
_TRIM_THRESHOLD_BYTES = (1 << 31) - 1  # the largest an int parameter holds


@functools.cache
def retain_freed_memory() -> bool:
    """Tell glibc's malloc to serve and keep large blocks in the heap; once per process (each worker process sets
    its own, on its NLP build). Returns False where there is no glibc (macOS, musl): nothing changes there but the
    speed."""
    name = ctypes.util.find_library("c")
    try:
        libc = ctypes.CDLL(name)
        mallopt = libc.mallopt
    except (OSError, AttributeError, TypeError):
        return False
    mallopt.argtypes = [ctypes.c_int, ctypes.c_int]
    mallopt.restype = ctypes.c_int
    return bool(mallopt(_M_MMAP_THRESHOLD, _MMAP_THRESHOLD_BYTES)) and bool(
        mallopt(_M_TRIM_THRESHOLD, _TRIM_THRESHOLD_BYTES)
    )


@functools.cache
def single_threaded_blas() -> bool:
    """Set CasADi's bundled OpenBLAS (the one MUMPS calls) to one thread; False where CasADi has none of its own."""
    candidates = sorted(Path(casadi.__file__).parent.glob("libcasadi-tp-openblas.so*"))
    if not candidates:
        return False
    try:
        library = ctypes.CDLL(str(candidates[0]))  # already loaded with casadi: this returns the same handle
        library.openblas_set_num_threads(1)
        return library.openblas_get_num_threads() == 1
    except (OSError, AttributeError):
        return False
