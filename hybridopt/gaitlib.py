"""Gait library files (HDF5, schema 1): the atomic writer, and the one place the format is imported from.

The layout is a contract between the optimizer, `verify` and the RL consumer (see library/README.md).
Only numpy and h5py are imported, so anyone can read a library without CasADi or pinocchio. The records and the
schema's names are in :mod:`hybridopt.library_records`, their checks in :mod:`hybridopt.library_validation` and the
reader in :mod:`hybridopt.library_reader`; every public name of the format is importable from here.

Writers take the library's lock (:mod:`hybridopt.library_lock`): a second writer of the same file fails at once
with a message naming the first.
"""

from __future__ import annotations

import contextlib
import json
import os
import tempfile
from pathlib import Path

import h5py
import numpy as np

from hybridopt.library_lock import (
    LibraryWriteError,
    _remove_stale_temporaries,
    check_output_path,
    library_lock,
    lock_path,
)
from hybridopt.library_reader import Gait, GaitLibrary, GaitLibraryError
from hybridopt.library_records import (
    FLOAT_ATTRS,
    HEADER_ATTRS,
    NODE_ARRAYS,
    NODE_STRINGS,
    Q_CONVENTION,
    SCHEMA,
    SCHEMA_VERSION,
    STRING_DTYPE,
    GaitData,
    LibraryHeader,
)
from hybridopt.library_validation import validate_library

__all__ = [
    "Q_CONVENTION",
    "SCHEMA",
    "SCHEMA_VERSION",
    "Gait",
    "GaitData",
    "GaitLibrary",
    "GaitLibraryError",
    "LibraryHeader",
    "LibraryWriteError",
    "check_output_path",
    "library_lock",
    "lock_path",
    "write_library",
]


def _strings(group: h5py.Group, key: str, values: list[str]) -> None:
    group.create_dataset(key, data=np.array(list(values), dtype=object), dtype=STRING_DTYPE)


def _write_gait(group: h5py.Group, g: GaitData) -> None:
    for attr in FLOAT_ATTRS:
        group.attrs[attr] = float(getattr(g, attr))
    group.attrs.create("domains", np.array(g.domains, dtype=object), dtype=STRING_DTYPE)
    group.attrs["domain_durations"] = np.asarray(g.domain_durations, dtype=float)
    group.attrs["converged"] = bool(g.converged)
    group.attrs.create("solver_status", str(g.solver_status), dtype=STRING_DTYPE)
    group.attrs["iterations"] = int(g.iterations)
    for key in (*NODE_ARRAYS, "bezier"):
        group.create_dataset(key, data=np.asarray(getattr(g, key)))
    for key in NODE_STRINGS:
        _strings(group, key, getattr(g, key))
    for key, val in g.extra.items():
        arr = np.asarray(val)
        if arr.dtype.kind in "USO":
            group.create_dataset(key, data=arr.astype(object), dtype=STRING_DTYPE)
        else:
            group.create_dataset(key, data=arr)


def write_library(
    path: str | os.PathLike[str],
    header: LibraryHeader,
    gaits: dict[str, GaitData],
    standing: GaitData | None = None,
) -> None:
    """Validate and write a library atomically: a temporary file in the same directory is filled, flushed to
    disk and `os.replace`d onto `path`, so readers never see a half-written library and a failure (ValueError
    for bad input, or anything during writing) leaves no new file and any old file at `path` untouched.
    The write holds :func:`library_lock` and first removes what killed writes of `path` left behind."""
    validate_library(header, gaits, standing)
    with library_lock(path) as path:
        _remove_stale_temporaries(path)
        _write_atomically(path, header, gaits, standing)


def _write_atomically(path: Path, header: LibraryHeader, gaits: dict[str, GaitData], standing: GaitData | None):
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    os.close(fd)
    try:
        with h5py.File(tmp, "w") as f:
            f.attrs["schema"] = SCHEMA
            f.attrs["schema_version"] = SCHEMA_VERSION
            for key in HEADER_ATTRS:
                f.attrs.create(key, str(getattr(header, key)), dtype=STRING_DTYPE)
            if header.failed_gaits:
                f.attrs.create("failed_gaits", json.dumps(header.failed_gaits), dtype=STRING_DTYPE)
            _strings(f, "joint_names", header.joint_names)
            f.create_dataset("actuated_v_index", data=np.asarray(header.actuated_v_index))
            _strings(f.create_group("outputs"), "names", header.output_names)
            _strings(f["outputs"], "kinds", header.output_kinds)
            root = f.create_group("gaits")
            for name, g in gaits.items():
                _write_gait(root.create_group(name), g)
            if standing is not None:
                _write_gait(f.create_group("standing"), standing)
        with open(tmp, "rb") as fh:
            os.fsync(fh.fileno())
        os.chmod(tmp, 0o644)  # mkstemp makes 0600; a shipped library should be world-readable
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        raise
