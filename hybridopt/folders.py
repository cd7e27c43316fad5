"""A folder written whole or not at all: filled in a staging folder beside its destination, then renamed into
place, an earlier folder there moved aside first and removed only once the new one is in.

A sweep's folder of libraries and a shipped policy folder are written this way, so that a Ctrl-C, a crash or a
failed check leaves the old folder as it was and no half-written one.
"""

from __future__ import annotations

import contextlib
import os
import shutil
import tempfile
import uuid
from collections.abc import Iterator
from pathlib import Path


@contextlib.contextmanager
def staged_folder(out: Path) -> Iterator[Path]:
    """A staging folder beside ``out`` (the mode the umask gives any folder, not mkdtemp's private one), which
    becomes ``out`` when the block ends without an error and is removed otherwise."""
    staging = Path(tempfile.mkdtemp(dir=out.parent, prefix=f".{out.name}.", suffix=".tmp"))
    umask = os.umask(0)
    os.umask(umask)
    staging.chmod(0o777 & ~umask)
    try:
        yield staging
        _publish(staging, out)
    except BaseException:
        shutil.rmtree(staging, ignore_errors=True)
        raise


def _publish(staging: Path, out: Path) -> None:
    old = None
    if out.exists():
        old = out.parent / f".{out.name}.{uuid.uuid4().hex[:8]}.old"
        os.rename(out, old)
    try:
        os.rename(staging, out)
    except BaseException:
        if old is not None:
            os.rename(old, out)
        raise
    if old is not None:
        shutil.rmtree(old, ignore_errors=True)
