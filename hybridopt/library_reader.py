"""The numpy-only reader of gait library files: :class:`GaitLibrary` reads a whole file into memory and closes
it, and :class:`Gait` is one of its gaits with the evaluation the RL consumer needs.

Reading a damaged file is a :class:`GaitLibraryError` naming the file, whatever part of it is damaged. A gait's
evaluation (domain phase, desired outputs) and the interpolation by speed are :mod:`hybridopt.gait_curves`', which
the HTTP client shares.
"""

from __future__ import annotations

import json
import math
import os
from dataclasses import replace
from typing import Any

import h5py
import numpy as np

from hybridopt.errors import HybridoptError  # pure stdlib: keeps the numpy + h5py-only boundary
from hybridopt.gait_curves import StepCurves, check_interpolable, lerp, speed_bracket
from hybridopt.library_records import (
    FLOAT_ATTRS,
    HEADER_ATTRS,
    NODE_ARRAYS,
    NODE_STRINGS,
    RESERVED,
    SCHEMA,
    SCHEMA_VERSION,
    GaitData,
    LibraryHeader,
)
from hybridopt.library_validation import validate_library


class GaitLibraryError(HybridoptError, ValueError):
    """A file that is not a readable gait library of this schema and version (the message names the file)."""


# Exceptions that reading a damaged file raises from inside h5py (a failed read is an OSError, a damaged object
# header can leave an object of the wrong kind, an attribute without a value, a string that is not UTF-8): each
# becomes a GaitLibraryError naming the file
_READ_ERRORS = (OSError, KeyError, ValueError, TypeError, AttributeError, IndexError, RuntimeError)


def _failed_gaits(attr: Any) -> dict[str, str]:
    """The ``failed_gaits`` attribute (JSON text: a mapping of gait name to reason), absent in a complete library."""
    if attr is None:
        return {}
    value = json.loads(_str(attr))
    if not isinstance(value, dict) or not all(isinstance(k, str) and isinstance(v, str) for k, v in value.items()):
        raise ValueError("attr failed_gaits: expected a JSON mapping of gait names to reasons")
    return value


def _str(x: Any) -> str:
    return x.decode("utf-8") if isinstance(x, bytes) else str(x)


def _read_gait(group: h5py.Group) -> GaitData:
    a = group.attrs
    node = {k: group[k][()] for k in NODE_ARRAYS}
    names = {k: [_str(x) for x in group[k].asstr()[()]] for k in NODE_STRINGS}
    extra = {}
    for key in group:
        if key not in RESERVED:
            ds = group[key]
            extra[key] = ds.asstr()[()] if h5py.check_string_dtype(ds.dtype) else ds[()]
    return GaitData(
        **{k: float(a[k]) for k in FLOAT_ATTRS},
        domains=[_str(x) for x in a["domains"]],
        domain_durations=np.asarray(a["domain_durations"], dtype=float),
        bezier=group["bezier"][()],
        converged=bool(a["converged"]),
        solver_status=_str(a["solver_status"]),
        iterations=int(a["iterations"]),
        **node,
        **names,
        extra=extra,
    )


class Gait(StepCurves):
    """One gait plus the evaluation the RL consumer needs.

    `phase` is the phase over the whole step in [0, 1] (time t = phase * step_duration); values outside [0, 1]
    wrap modulo 1, and phase exactly 1.0 belongs to the last domain. Fields of the underlying `GaitData`
    (q, tau, bezier, speed, ...) are attributes too; an interpolated gait's node arrays are None.
    """

    def __init__(self, name: str, data: GaitData, interpolated: bool = False) -> None:
        self.name = name
        self.data = data
        self.interpolated = interpolated

    def __getattr__(self, key: str) -> Any:
        if key == "data":  # not yet set (e.g. during unpickling): avoid infinite recursion
            raise AttributeError(key)
        return getattr(self.data, key)

    def __repr__(self) -> str:
        kind = "interpolated " if self.interpolated else ""
        return f"<{kind}Gait {self.name!r} speed={self.data.speed:g} m/s domains={self.data.domains}>"


class GaitLibrary:
    """An in-memory gait library. `GaitLibrary.open(path)` reads a file completely and closes it, so every
    object is plain numpy and no file handle outlives the call (a context manager too, for `with` habits)."""

    def __init__(
        self,
        header: LibraryHeader,
        gaits: dict[str, GaitData],
        standing: GaitData | None = None,
        path: str | None = None,
    ) -> None:
        self.path = path
        self._header = header
        self._names = sorted(gaits, key=lambda n: (gaits[n].speed, n))
        self._gaits = {n: Gait(n, gaits[n]) for n in self._names}
        self._standing = None if standing is None else Gait("standing", standing)
        self._speeds = np.array([gaits[n].speed for n in self._names], dtype=float)

    @classmethod
    def open(cls, path: str | os.PathLike[str]) -> GaitLibrary:
        """Read a library file; GaitLibraryError (naming the file) for a missing, non-HDF5 or foreign file,
        another schema version, or content that breaks the schema."""
        p = str(path)
        if not os.path.isfile(p):
            raise GaitLibraryError(f"{p}: no such gait library file")
        try:
            f = h5py.File(p, "r")
        except _READ_ERRORS as e:
            raise GaitLibraryError(f"{p}: not an HDF5 file ({e})") from e
        try:
            with f:
                return cls._read(f, p)
        except GaitLibraryError:
            raise
        except _READ_ERRORS as e:  # damaged bytes inside the file
            raise GaitLibraryError(f"{p}: damaged or unreadable gait library ({type(e).__name__}: {e})") from e

    @classmethod
    def _read(cls, f: h5py.File, p: str) -> GaitLibrary:
        """The library in an open file (errors name ``p``)."""
        schema = f.attrs.get("schema")
        if schema is None or _str(schema) != SCHEMA:
            raise GaitLibraryError(f"{p}: not a gait library (schema {schema!r}, expected {SCHEMA!r})")
        version = f.attrs.get("schema_version")
        try:
            supported = version is not None and int(version) == SCHEMA_VERSION
        except (TypeError, ValueError):
            supported = False
        if not supported:
            raise GaitLibraryError(
                f"{p}: schema_version {version} found, but this reader supports only schema_version {SCHEMA_VERSION}"
            )
        try:
            a = f.attrs
            header = LibraryHeader(
                **{k: _str(a[k]) for k in HEADER_ATTRS},
                joint_names=[_str(x) for x in f["joint_names"].asstr()[()]],
                actuated_v_index=f["actuated_v_index"][()],
                output_names=[_str(x) for x in f["outputs/names"].asstr()[()]],
                output_kinds=[_str(x) for x in f["outputs/kinds"].asstr()[()]],
                failed_gaits=_failed_gaits(a.get("failed_gaits")),
            )
            gaits = {name: _read_gait(g) for name, g in f["gaits"].items()}
            standing = _read_gait(f["standing"]) if "standing" in f else None
            validate_library(header, gaits, standing)
        except (KeyError, ValueError, TypeError) as e:
            raise GaitLibraryError(f"{p}: invalid gait library: {e}") from e
        return cls(header, gaits, standing, path=p)

    def __enter__(self) -> GaitLibrary:
        return self

    def __exit__(self, *exc: object) -> None:
        return None

    def __len__(self) -> int:
        return len(self._names)

    def __contains__(self, name: object) -> bool:
        return name in self._gaits

    @property
    def header(self) -> LibraryHeader:
        return self._header

    @property
    def names(self) -> list[str]:
        """Gait names sorted by speed (ascending)."""
        return list(self._names)

    @property
    def speeds(self) -> np.ndarray:
        """Gait speeds in m/s, ascending, aligned with `names`."""
        return self._speeds.copy()

    @property
    def standing(self) -> Gait | None:
        return self._standing

    def gait(self, name: str) -> Gait:
        if name not in self._gaits:
            raise KeyError(f"no gait {name!r} in {self.path or 'library'}; gaits: {self._names}")
        return self._gaits[name]

    def nearest(self, speed: float) -> Gait:
        """The stored gait whose speed is closest (ties go to the slower gait)."""
        return self._gaits[self._names[int(np.argmin(np.abs(self._speeds - speed)))]]

    def interpolate(self, speed: float) -> Gait:
        """Linear interpolation by speed between the two neighbouring gaits.

        Interpolation defines only curves and durations: bezier coefficients, domain_durations, step_length,
        step_duration (and speed). The returned Gait has no node data (t, q, v, a, tau, contacts, outputs are
        None), objective and max_constraint_violation are NaN, and solver_status is "interpolated".
        """
        i, j, w = speed_bracket(self._speeds, speed)
        a, b = self._gaits[self._names[i]], self._gaits[self._names[j]]
        check_interpolable(a, b)
        data = replace(
            a.data,
            speed=float(speed),
            step_length=float(lerp(w, a.step_length, b.step_length)),
            step_duration=float(lerp(w, a.step_duration, b.step_duration)),
            domains=list(a.domains),
            domain_durations=lerp(w, a.domain_durations, b.domain_durations),
            bezier=lerp(w, a.bezier, b.bezier),
            converged=a.converged and b.converged,
            solver_status="interpolated",
            iterations=0,
            solve_time_s=0.0,
            objective=math.nan,
            max_constraint_violation=math.nan,
            **dict.fromkeys((*NODE_ARRAYS, *NODE_STRINGS)),
            extra={},
        )
        return Gait(f"interpolated_{speed:g}", data, interpolated=True)
