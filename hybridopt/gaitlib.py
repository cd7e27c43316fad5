"""Gait library files (HDF5, schema 1): an atomic writer and a numpy-only reader.

The layout is a contract between the optimizer, `verify` and the RL consumer (see library/README.md).
Only numpy and h5py are imported, so anyone can read a library without CasADi or pinocchio.

Writers take the library's lock (:mod:`hybridopt.library_lock`): a second writer of the same file fails at once
with a message naming the first. Reading a damaged file is a :class:`GaitLibraryError` whatever part of it is
damaged. A gait's evaluation (domain phase, desired outputs) and the interpolation by speed are
:mod:`hybridopt.gait_curves`', which the HTTP client shares.
"""

from __future__ import annotations

import contextlib
import itertools
import json
import math
import os
import tempfile
from dataclasses import dataclass, field, replace
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import h5py
import numpy as np

from hybridopt.errors import HybridoptError  # pure stdlib: keeps the numpy + h5py-only boundary
from hybridopt.gait_curves import StepCurves, check_interpolable, lerp, speed_bracket
from hybridopt.library_lock import (  # noqa: F401  (re-exported: the writer's lock is part of this module's API)
    LibraryWriteError,
    _remove_stale_temporaries,
    check_output_path,
    library_lock,
    lock_path,
)

SCHEMA = "hybridopt.gaitlib"
SCHEMA_VERSION = 1
Q_CONVENTION = (
    "pinocchio: q = [p_world(3), quat x,y,z,w (4), joints]; "
    "v = [v_linear base frame (3), omega base frame (3), joint rates]"
)

_STR = h5py.string_dtype("utf-8")
# Node arrays of a gait group, in the order they are validated; an interpolated gait has none of them.
_NODE_ARRAYS = (
    "t",
    "domain_index",
    "q",
    "v",
    "a",
    "tau",
    "contact_wrench",
    "contact_point",
    "outputs",
    "outputs_dot",
)
_NODE_STRINGS = ("contact_names", "contact_bodies")
_RESERVED = {*_NODE_ARRAYS, *_NODE_STRINGS, "bezier"}
_FLOAT_ATTRS = (
    "speed",
    "step_length",
    "step_duration",
    "solve_time_s",
    "objective",
    "max_constraint_violation",
)
_HEADER_ATTRS = (
    "robot",
    "robot_model_sha256",
    "hybridopt_version",
    "created",
    "problem_yaml",
    "q_convention",
)


class GaitLibraryError(HybridoptError, ValueError):
    """A file that is not a readable gait library of this schema and version (the message names the file)."""


# Exceptions that reading a damaged file raises from inside h5py (a failed read is an OSError, a damaged object
# header can leave an object of the wrong kind, an attribute without a value, a string that is not UTF-8): each
# becomes a GaitLibraryError naming the file
_READ_ERRORS = (OSError, KeyError, ValueError, TypeError, AttributeError, IndexError, RuntimeError)


# ----------------------------------------------------------------------------- data classes
@dataclass(kw_only=True)
class GaitData:
    """Everything one gait group holds (units SI; see library/README.md for every field).

    Node arrays are None only for a gait made by `GaitLibrary.interpolate`; the writer requires all of them.
    `extra` holds additional named arrays stored in the gait group, so new data can be added without a new
    schema version (readers of version 1 that do not know a name simply carry it along).
    """

    speed: float
    step_length: float
    step_duration: float
    domains: list[str]
    domain_durations: np.ndarray
    bezier: np.ndarray
    converged: bool
    solver_status: str
    iterations: int
    solve_time_s: float
    objective: float
    max_constraint_violation: float
    t: np.ndarray | None = None
    domain_index: np.ndarray | None = None
    q: np.ndarray | None = None
    v: np.ndarray | None = None
    a: np.ndarray | None = None
    tau: np.ndarray | None = None
    contact_wrench: np.ndarray | None = None
    contact_point: np.ndarray | None = None
    contact_names: list[str] | None = None
    contact_bodies: list[str] | None = None
    outputs: np.ndarray | None = None
    outputs_dot: np.ndarray | None = None
    extra: dict[str, np.ndarray] = field(default_factory=dict)


@dataclass(kw_only=True)
class LibraryHeader:
    """File-level metadata: provenance (robot, model hash, version, time, problem text) and the index maps
    (joint order of tau, where each actuated joint sits in v, the names and kinds of the outputs)."""

    robot: str
    robot_model_sha256: str
    hybridopt_version: str
    problem_yaml: str
    joint_names: list[str]
    actuated_v_index: np.ndarray
    output_names: list[str]
    output_kinds: list[str]
    created: str = field(default_factory=lambda: datetime.now(UTC).isoformat(timespec="seconds"))
    q_convention: str = Q_CONVENTION
    # gait name -> why it is missing: only a library written with some gaits failed (``sweep --allow-partial``)
    failed_gaits: dict[str, str] = field(default_factory=dict)


def _failed_gaits(attr: Any) -> dict[str, str]:
    """The ``failed_gaits`` attribute (JSON text: a mapping of gait name to reason), absent in a complete library."""
    if attr is None:
        return {}
    value = json.loads(_str(attr))
    if not isinstance(value, dict) or not all(isinstance(k, str) and isinstance(v, str) for k, v in value.items()):
        raise ValueError("attr failed_gaits: expected a JSON mapping of gait names to reasons")
    return value


# ----------------------------------------------------------------------------- validation
def _check(cond: bool, where: str, msg: str) -> None:
    if not cond:
        raise ValueError(f"{where}: {msg}")


def _validate_gait(name: str, g: GaitData, header: LibraryHeader, dims: dict[str, int]) -> None:
    """Shape, finiteness and consistency checks; `dims` carries nq/nv across gaits (one robot per file)."""
    where = f"gait {name!r}"
    _check(bool(name) and "/" not in name and name not in (".", ".."), where, "invalid group name")
    for attr in _FLOAT_ATTRS:
        _check(bool(np.isfinite(getattr(g, attr))), f"{where}, attr {attr}", "is NaN or inf")
    nd = len(g.domains)
    dd = np.asarray(g.domain_durations, dtype=float)
    _check(nd >= 1, where, "needs at least one domain")
    _check(dd.shape == (nd,), f"{where}, array domain_durations", f"shape {dd.shape}, expected ({nd},)")
    _check(
        bool(np.all(np.isfinite(dd)) and np.all(dd > 0)),
        f"{where}, array domain_durations",
        "must be finite and > 0",
    )
    _check(
        bool(np.isclose(dd.sum(), g.step_duration, rtol=1e-9, atol=1e-12)),
        where,
        f"step_duration {g.step_duration} != sum(domain_durations) {dd.sum()}",
    )
    n_out = len(header.output_names)
    b = np.asarray(g.bezier)
    _check(
        b.ndim == 3 and b.shape[:2] == (nd, n_out) and b.shape[2] >= 1,
        f"{where}, array bezier",
        f"shape {b.shape}, expected ({nd}, {n_out}, degree+1)",
    )
    missing = [k for k in (*_NODE_ARRAYS, *_NODE_STRINGS) if getattr(g, k) is None]
    _check(not missing, where, f"missing node arrays {missing}")
    t = np.asarray(g.t)
    N = len(t)
    nu = len(header.joint_names)
    nc = len(g.contact_names or [])
    _check(len(g.contact_bodies or []) == nc, f"{where}, array contact_bodies", f"length != {nc} (contacts)")
    nq = dims.setdefault("nq", np.shape(g.q)[-1] if np.ndim(g.q) == 2 else -1)
    nv = dims.setdefault("nv", np.shape(g.v)[-1] if np.ndim(g.v) == 2 else -1)
    expected = {
        "t": (N,),
        "domain_index": (N,),
        "q": (N, nq),
        "v": (N, nv),
        "a": (N, nv),
        "tau": (N, nu),
        "contact_wrench": (N, nc, 6),
        "contact_point": (N, nc, 3),
        "outputs": (N, n_out),
        "outputs_dot": (N, n_out),
    }
    for key, shape in expected.items():
        arr = np.asarray(getattr(g, key))
        _check(arr.shape == shape, f"{where}, array {key}", f"shape {arr.shape}, expected {shape}")
    _check(N >= 1, where, "needs at least one node")
    di = np.asarray(g.domain_index)
    _check(
        di.dtype.kind in "iu" and bool(np.all((di >= 0) & (di < nd))),
        f"{where}, array domain_index",
        f"must be integers in [0, {nd})",
    )
    tol = 1e-9 * g.step_duration
    _check(
        bool(np.all(np.diff(t) >= 0) and t[0] >= -tol and t[-1] <= g.step_duration + tol),
        f"{where}, array t",
        f"must be non-decreasing within [0, step_duration = {g.step_duration}]",
    )
    idx = np.asarray(header.actuated_v_index)
    _check(bool(np.all(idx < nv)), "header, array actuated_v_index", f"indices must be < nv = {nv}")
    for key, val in [*((k, getattr(g, k)) for k in _NODE_ARRAYS), ("bezier", b), *g.extra.items()]:
        arr = np.asarray(val)
        if arr.dtype.kind in "fc":
            _check(bool(np.all(np.isfinite(arr))), f"{where}, array {key}", "contains NaN or inf")
    for key in g.extra:
        _check(
            key not in _RESERVED and bool(key) and "/" not in key,
            f"{where}, extra {key!r}",
            "name clashes with a schema dataset or is not a valid HDF5 name",
        )


def _validate_header(h: LibraryHeader) -> None:
    _check(len(h.output_names) == len(h.output_kinds), "header", "output_names, output_kinds lengths differ")
    idx = np.asarray(h.actuated_v_index)
    _check(
        idx.shape == (len(h.joint_names),),
        "header, array actuated_v_index",
        f"shape {idx.shape}, expected ({len(h.joint_names)},) like joint_names",
    )
    _check(
        idx.dtype.kind in "iu" and bool(np.all(idx >= 0)) and len(set(idx.tolist())) == len(idx),
        "header, array actuated_v_index",
        "must be distinct non-negative integers",
    )


def _validate(header: LibraryHeader, gaits: dict[str, GaitData], standing: GaitData | None) -> None:
    _validate_header(header)
    _check(len(gaits) >= 1, "library", "needs at least one gait")
    dims: dict[str, int] = {}
    for name, g in gaits.items():
        _validate_gait(name, g, header, dims)
    if standing is not None:
        _validate_gait("standing", standing, header, dims)
    by_speed = sorted(gaits, key=lambda n: gaits[n].speed)
    for lo, hi in itertools.pairwise(by_speed):
        _check(gaits[lo].speed != gaits[hi].speed, "library", f"gaits {lo!r} and {hi!r} have the same speed")


# ----------------------------------------------------------------------------- writer
def _strings(group: h5py.Group, key: str, values: list[str]) -> None:
    group.create_dataset(key, data=np.array(list(values), dtype=object), dtype=_STR)


def _write_gait(group: h5py.Group, g: GaitData) -> None:
    for attr in _FLOAT_ATTRS:
        group.attrs[attr] = float(getattr(g, attr))
    group.attrs.create("domains", np.array(g.domains, dtype=object), dtype=_STR)
    group.attrs["domain_durations"] = np.asarray(g.domain_durations, dtype=float)
    group.attrs["converged"] = bool(g.converged)
    group.attrs.create("solver_status", str(g.solver_status), dtype=_STR)
    group.attrs["iterations"] = int(g.iterations)
    for key in (*_NODE_ARRAYS, "bezier"):
        group.create_dataset(key, data=np.asarray(getattr(g, key)))
    for key in _NODE_STRINGS:
        _strings(group, key, getattr(g, key))
    for key, val in g.extra.items():
        arr = np.asarray(val)
        if arr.dtype.kind in "USO":
            group.create_dataset(key, data=arr.astype(object), dtype=_STR)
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
    _validate(header, gaits, standing)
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
            for key in _HEADER_ATTRS:
                f.attrs.create(key, str(getattr(header, key)), dtype=_STR)
            if header.failed_gaits:
                f.attrs.create("failed_gaits", json.dumps(header.failed_gaits), dtype=_STR)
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


# ----------------------------------------------------------------------------- reader
def _str(x: Any) -> str:
    return x.decode("utf-8") if isinstance(x, bytes) else str(x)


def _read_gait(group: h5py.Group) -> GaitData:
    a = group.attrs
    node = {k: group[k][()] for k in _NODE_ARRAYS}
    names = {k: [_str(x) for x in group[k].asstr()[()]] for k in _NODE_STRINGS}
    extra = {}
    for key in group:
        if key not in _RESERVED:
            ds = group[key]
            extra[key] = ds.asstr()[()] if h5py.check_string_dtype(ds.dtype) else ds[()]
    return GaitData(
        **{k: float(a[k]) for k in _FLOAT_ATTRS},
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
                **{k: _str(a[k]) for k in _HEADER_ATTRS},
                joint_names=[_str(x) for x in f["joint_names"].asstr()[()]],
                actuated_v_index=f["actuated_v_index"][()],
                output_names=[_str(x) for x in f["outputs/names"].asstr()[()]],
                output_kinds=[_str(x) for x in f["outputs/kinds"].asstr()[()]],
                failed_gaits=_failed_gaits(a.get("failed_gaits")),
            )
            gaits = {name: _read_gait(g) for name, g in f["gaits"].items()}
            standing = _read_gait(f["standing"]) if "standing" in f else None
            _validate(header, gaits, standing)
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
            **dict.fromkeys((*_NODE_ARRAYS, *_NODE_STRINGS)),
            extra={},
        )
        return Gait(f"interpolated_{speed:g}", data, interpolated=True)
