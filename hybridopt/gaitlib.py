"""Gait library files (HDF5, schema 1): an atomic writer and a numpy-only reader.

The layout is a contract between the optimizer, `verify` and the RL consumer (see library/README.md).
Only numpy and h5py are imported, so anyone can read a library without CasADi or pinocchio.

Writers take an advisory lock on ``OUTPUT.lock`` (:func:`library_lock`): a second writer of the same file fails at
once with a message naming the first instead of silently replacing its work. Reading a damaged file is a
:class:`GaitLibraryError` whatever part of it is damaged.
"""

from __future__ import annotations

import contextlib
import itertools
import json
import math
import os
import re
import shlex
import socket
import sys
import tempfile
from collections.abc import Iterator
from dataclasses import dataclass, field, replace
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import h5py
import numpy as np

from hybridopt.bezier import bezier_derivative_eval, bezier_eval
from hybridopt.errors import HybridoptError  # pure stdlib: keeps the numpy + h5py-only boundary

try:
    import fcntl
except ImportError:  # not POSIX: writes are still atomic, but not locked
    fcntl = None  # type: ignore[assignment]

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


class LibraryWriteError(HybridoptError, OSError):
    """A library cannot be written at this path: a directory, a missing or read-only directory, or a file that
    another process is writing now (the message names it)."""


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


# ----------------------------------------------------------------------------- output: checks, lock, leftovers
def check_output_path(path: str | os.PathLike[str]) -> Path:
    """``path`` as a place a library can be written (:class:`LibraryWriteError` if it cannot): not a directory,
    in an existing directory. Whether that directory is writable shows when the lock file is made
    (:func:`library_lock`), before any work."""
    path = Path(path)
    if path.is_dir():
        raise LibraryWriteError(f"{path}: is a directory; give the library's file name, e.g. {path / 'gaits.h5'}")
    if not path.parent.is_dir():
        raise LibraryWriteError(f"{path}: directory {path.parent} does not exist")
    return path


def lock_path(path: str | os.PathLike[str]) -> Path:
    path = Path(path)
    return path.with_name(path.name + ".lock")


# locks this process holds: lock file -> [descriptor, depth] (a writer inside a solve that holds the lock)
_HELD: dict[str, list[int]] = {}


@contextlib.contextmanager
def library_lock(path: str | os.PathLike[str]) -> Iterator[Path]:
    """Hold the advisory lock (``flock``) on ``OUTPUT.lock`` for the block; re-entrant within this process.

    Another process that holds it is named in the :class:`LibraryWriteError` raised at once (what it runs,
    since when): two writers of one output would otherwise each replace the other's file. The lock file says who
    holds it and is removed on release; the kernel drops the lock of a process that dies, however it dies."""
    path = check_output_path(path)
    lock = lock_path(path)
    key = str(lock.resolve())
    if key in _HELD:
        _HELD[key][1] += 1
        try:
            yield path
        finally:
            _HELD[key][1] -= 1
        return
    fd = _acquire(lock, path)
    _HELD[key] = [fd, 1]
    try:
        yield path
    finally:
        del _HELD[key]
        with contextlib.suppress(FileNotFoundError):
            os.unlink(lock)  # still holding it: a process waiting on the old file finds it gone and retries
        os.close(fd)


def _acquire(lock: Path, path: Path) -> int:
    while True:
        try:
            fd = os.open(lock, os.O_RDWR | os.O_CREAT | getattr(os, "O_CLOEXEC", 0), 0o644)
        except OSError as e:
            raise LibraryWriteError(f"{path}: cannot write in {path.parent} ({e.strerror})") from None
        if fcntl is None:
            return fd
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            holder = ""
            with contextlib.suppress(OSError):
                holder = os.pread(fd, 4096, 0).decode("utf-8", "replace").strip()
            os.close(fd)
            raise LibraryWriteError(
                f"{path} is being written by another process ({holder or 'unknown'}); wait for it to finish, "
                "or write elsewhere (-o)"
            ) from None
        # the last holder removes the file on release: a lock taken on a file no longer at that name is no lock
        try:
            current = os.stat(lock).st_ino == os.fstat(fd).st_ino
        except FileNotFoundError:
            current = False
        if current:
            break
        os.close(fd)
    command = " ".join(shlex.quote(a) for a in [Path(sys.argv[0]).name, *sys.argv[1:]]) if sys.argv else "python"
    since = datetime.now().astimezone().isoformat(timespec="seconds")
    os.ftruncate(fd, 0)
    os.pwrite(fd, f"pid {os.getpid()} on {socket.gethostname()}, since {since}: {command}\n".encode(), 0)
    return fd


def _remove_stale_temporaries(path: Path) -> list[Path]:
    """The temporary files of ``path``'s earlier writes that were killed before they could remove them (a
    writer holds the lock, so none of them is being written now)."""
    pattern = re.compile(rf"\.{re.escape(path.name)}\.[a-z0-9_]{{8}}\.tmp")
    removed = []
    for entry in os.scandir(path.parent):
        if pattern.fullmatch(entry.name) and entry.is_file(follow_symlinks=False):
            with contextlib.suppress(FileNotFoundError):
                os.unlink(entry.path)
                removed.append(Path(entry.path))
    return removed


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


class Gait:
    """One gait plus the evaluation the RL consumer needs.

    `phase` is the phase over the whole step in [0, 1] (time t = phase * step_duration); values outside [0, 1]
    wrap modulo 1, and phase exactly 1.0 belongs to the last domain. Fields of the underlying `GaitData`
    (q, tau, bezier, speed, ...) are attributes too; an interpolated gait's node arrays are None.
    """

    def __init__(self, name: str, data: GaitData, interpolated: bool = False) -> None:
        self.name = name
        self.data = data
        self.interpolated = interpolated
        self._ends = np.cumsum(np.asarray(data.domain_durations, dtype=float))

    def __getattr__(self, key: str) -> Any:
        if key == "data":  # not yet set (e.g. during unpickling): avoid infinite recursion
            raise AttributeError(key)
        return getattr(self.data, key)

    def __repr__(self) -> str:
        kind = "interpolated " if self.interpolated else ""
        return f"<{kind}Gait {self.name!r} speed={self.data.speed:g} m/s domains={self.data.domains}>"

    def domain_phase(self, phase: np.ndarray | float) -> tuple[np.ndarray, np.ndarray]:
        """(domain index [len], domain phase s in [0, 1] [len]) of step phases; a boundary between domains
        belongs to the later one, phase 1.0 to the last."""
        p = np.atleast_1d(np.asarray(phase, dtype=float))
        p = np.where((p < 0.0) | (p > 1.0), np.mod(p, 1.0), p)
        t = p * self.data.step_duration
        dd = np.asarray(self.data.domain_durations, dtype=float)
        idx = np.minimum(np.searchsorted(self._ends, t, side="right"), len(dd) - 1)
        s = np.clip((t - (self._ends[idx] - dd[idx])) / dd[idx], 0.0, 1.0)
        return idx, s

    def domain_at(self, phase: np.ndarray | float) -> np.ndarray:
        """Domain index [len] of each step phase."""
        return self.domain_phase(phase)[0]

    def desired(self, phase: np.ndarray | float) -> tuple[np.ndarray, np.ndarray]:
        """Desired outputs y_d [len, n_out] and their TIME derivatives ydot_d = (dB/ds) / T_domain."""
        idx, s = self.domain_phase(phase)
        coeffs = np.asarray(self.data.bezier, dtype=float)[idx]
        T = np.asarray(self.data.domain_durations, dtype=float)[idx][:, None]
        return bezier_eval(coeffs, s), bezier_derivative_eval(coeffs, s) / T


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
        lo_s, hi_s = self._speeds[0], self._speeds[-1]
        if not lo_s <= speed <= hi_s:
            raise ValueError(f"speed {speed} m/s outside the library's range [{lo_s}, {hi_s}] m/s")
        i = int(np.clip(np.searchsorted(self._speeds, speed, side="right") - 1, 0, max(len(self) - 2, 0)))
        na, nb = self._names[i], self._names[min(i + 1, len(self) - 1)]
        a, b = self._gaits[na].data, self._gaits[nb].data
        if a.domains != b.domains or np.shape(a.bezier) != np.shape(b.bezier):
            raise ValueError(f"cannot interpolate gaits {na!r} and {nb!r}: domains or Bézier shapes differ")
        w = 0.0 if b.speed == a.speed else (speed - a.speed) / (b.speed - a.speed)

        def lerp(x: Any, y: Any) -> Any:
            return (1.0 - w) * np.asarray(x, dtype=float) + w * np.asarray(y, dtype=float)

        data = replace(
            a,
            speed=float(speed),
            step_length=float(lerp(a.step_length, b.step_length)),
            step_duration=float(lerp(a.step_duration, b.step_duration)),
            domains=list(a.domains),
            domain_durations=lerp(a.domain_durations, b.domain_durations),
            bezier=lerp(a.bezier, b.bezier),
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
