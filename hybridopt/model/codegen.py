"""Compile CasADi functions to C shared objects, cached on disk by the hash of the generated source.

The SX virtual machine evaluates the dynamics about 3-6x slower than generated C; compiling costs seconds, so the
result is cached: the same model and function produce the same C text, hence the same cache entry across runs.
``-O1`` is the default because for generated derivative code it runs as fast as ``-O3`` and compiles far faster.
"""

from __future__ import annotations

import hashlib
import os
import shutil
import subprocess
import tempfile
from pathlib import Path

import casadi as ca

DEFAULT_FLAGS = ("-O1", "-fPIC", "-shared")


def cache_directory() -> Path:
    root = os.environ.get("HYBRIDOPT_CACHE") or os.path.join(
        os.environ.get("XDG_CACHE_HOME", os.path.expanduser("~/.cache")), "hybridopt"
    )
    path = Path(root) / "codegen"
    path.mkdir(parents=True, exist_ok=True)
    return path


def compiler() -> str:
    for candidate in (os.environ.get("CC"), "gcc", "cc", "clang"):
        if candidate and shutil.which(candidate):
            return candidate
    raise RuntimeError("no C compiler found (set CC); generated-code evaluation needs one")


def compile_functions(functions: list[ca.Function], flags: tuple[str, ...] = DEFAULT_FLAGS) -> dict[str, ca.Function]:
    """Generate C for ``functions`` into one shared object and load each back as a ``casadi.external``."""
    names = [f.name() for f in functions]
    with tempfile.TemporaryDirectory() as tmp:
        gen = ca.CodeGenerator("hybridopt_gen.c", {"with_header": False})
        for f in functions:
            gen.add(f)
        source_path = Path(gen.generate(tmp + os.sep))
        source = source_path.read_text()
        digest = hashlib.sha256((source + " ".join(flags) + ca.__version__).encode()).hexdigest()[:20]
        library = cache_directory() / f"{'_'.join(names)[:60]}_{digest}.so"
        if not library.exists():
            partial = library.with_suffix(f".{os.getpid()}.tmp")
            subprocess.run([compiler(), *flags, str(source_path), "-o", str(partial), "-lm"], check=True)
            os.replace(partial, library)  # atomic: a concurrent run never loads a half-written object
    return {name: ca.external(name, str(library)) for name in names}
