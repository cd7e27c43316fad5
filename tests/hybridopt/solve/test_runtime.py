"""The process-wide settings of the solves do what they claim."""

import os
import resource
import subprocess
import sys
import textwrap

import pytest

from hybridopt.solve.runtime import retain_freed_memory

# allocate, touch and free a 64 MB block ten times; count the page faults of the last nine
_PROBE = textwrap.dedent(
    """
    import ctypes, resource, sys
    from hybridopt.solve.runtime import retain_freed_memory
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
    pages = 9 * (64 << 20) // resource.getpagesize()  # the nine blocks' pages
    # faulted in every time by default (each page once per block), reused from the heap once retained
    assert default >= 0.9 * pages, (default, pages)
    assert retained < 0.01 * pages, (retained, pages)


def test_casadi_blas_is_held_to_one_thread_whatever_the_environment():
    """Asked for four threads by the environment, MUMPS's BLAS still runs on one once a solver exists: the thread
    count changes the rounding, so it must not depend on the machine."""
    probe = textwrap.dedent(
        """
        import ctypes
        from pathlib import Path
        import casadi
        from hybridopt.solve.nlp import NLPSolver
        from hybridopt.transcription.nlp_builder import NLPBuilder
        blas = ctypes.CDLL(str(sorted(Path(casadi.__file__).parent.glob("libcasadi-tp-openblas.so*"))[0]))
        before = blas.openblas_get_num_threads()
        nlp = NLPBuilder()
        x = nlp.variable("x", 1)
        nlp.minimize("square", (x - 1) ** 2)
        nlp.constrain("positive", "x", x, lb=0.0, ub=10.0)
        NLPSolver(nlp)
        print(before, blas.openblas_get_num_threads())
        """
    )
    env = {**os.environ, "OPENBLAS_NUM_THREADS": "4"}
    out = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True, check=True, env=env)
    before, after = map(int, out.stdout.split())
    assert after == 1
    if (os.cpu_count() or 1) > 1:
        assert before > 1  # the environment's request reached OpenBLAS (up to the cores it sees)
