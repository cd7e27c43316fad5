"""The heap setting that spares MUMPS's workspace its page faults does what it claims (glibc only)."""

import subprocess
import sys
import textwrap

import pytest

from hybridopt.solve.heap import retain_freed_memory

# allocate, touch and free a 64 MB block ten times; count the page faults of the last nine
_PROBE = textwrap.dedent(
    """
    import ctypes, resource, sys
    from hybridopt.solve.heap import retain_freed_memory
    libc = ctypes.CDLL(None)
    libc.malloc.restype, libc.malloc.argtypes = ctypes.c_void_p, [ctypes.c_size_t]
    libc.free.argtypes = [ctypes.c_void_p]
    if sys.argv[1] == "retain":
        assert retain_freed_memory()

    def cycle():  # as a Fortran ALLOCATE / DEALLOCATE of MUMPS's workspace does
        block = libc.malloc(64 << 20)
        ctypes.memset(block, 1, 64 << 20)
        libc.free(block)

    cycle()
    before = resource.getrusage(resource.RUSAGE_SELF).ru_minflt
    for _ in range(9):
        cycle()
    print(resource.getrusage(resource.RUSAGE_SELF).ru_minflt - before)
    """
)


def _faults(mode: str) -> int:
    out = subprocess.run([sys.executable, "-c", _PROBE, mode], capture_output=True, text=True, check=True)
    return int(out.stdout.strip())


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="glibc's malloc")
def test_freed_blocks_are_reused_without_page_faults():
    assert retain_freed_memory()  # idempotent: already set by any solve in this process
    default, retained = _faults("default"), _faults("retain")
    # 9 × 64 MB is 147 000 pages: faulted in every time by default, reused from the heap once retained
    assert default > 100_000
    assert retained < 1_000
