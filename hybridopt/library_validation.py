"""The checks a gait library passes before it is written and after it is read: shapes, finiteness and the
consistency between a gait's parts and the file's header.

Each failure is a ValueError naming the gait, the array or attribute, and what was expected, so a writer refuses
bad input before any file exists and a reader names what a damaged file breaks.
"""

from __future__ import annotations

import itertools
from collections import Counter

import numpy as np

from hybridopt.library_records import FLOAT_ATTRS, NODE_ARRAYS, NODE_STRINGS, RESERVED, GaitData, LibraryHeader


def _check(cond: bool, where: str, msg: str) -> None:
    if not cond:
        raise ValueError(f"{where}: {msg}")


def _validate_gait(name: str, g: GaitData, header: LibraryHeader, dims: dict[str, int]) -> None:
    """Shape, finiteness and consistency checks; `dims` carries nq/nv across gaits (one robot per file)."""
    where = f"gait {name!r}"
    _check(bool(name) and "/" not in name and name not in (".", ".."), where, "invalid group name")
    for attr in FLOAT_ATTRS:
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
    missing = [k for k in (*NODE_ARRAYS, *NODE_STRINGS) if getattr(g, k) is None]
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
    for key, val in [*((k, getattr(g, k)) for k in NODE_ARRAYS), ("bezier", b), *g.extra.items()]:
        arr = np.asarray(val)
        if arr.dtype.kind in "fc":
            _check(bool(np.all(np.isfinite(arr))), f"{where}, array {key}", "contains NaN or inf")
    for key in g.extra:
        _check(
            key not in RESERVED and bool(key) and "/" not in key,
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


def _common_widths(gaits: list[GaitData]) -> dict[str, int]:
    """The widths of q and v that most gaits have: the header does not record them, and a gait that differs is
    the one to name (taking the first gait's would blame every healthy gait after a damaged first one)."""
    dims: dict[str, int] = {}
    for key in ("q", "v"):
        widths = Counter(np.shape(g_arr)[-1] for g in gaits if np.ndim(g_arr := getattr(g, key)) == 2)
        if widths:
            dims[f"n{key}"] = widths.most_common(1)[0][0]
    return dims


def validate_library(header: LibraryHeader, gaits: dict[str, GaitData], standing: GaitData | None) -> None:
    _validate_header(header)
    _check(len(gaits) >= 1, "library", "needs at least one gait")
    dims = _common_widths([*gaits.values(), *([standing] if standing is not None else [])])
    for name, g in gaits.items():
        _validate_gait(name, g, header, dims)
    if standing is not None:
        _validate_gait("standing", standing, header, dims)
    by_speed = sorted(gaits, key=lambda n: gaits[n].speed)
    for lo, hi in itertools.pairwise(by_speed):
        _check(gaits[lo].speed != gaits[hi].speed, "library", f"gaits {lo!r} and {hi!r} have the same speed")
