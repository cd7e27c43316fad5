"""A gait library's reference sampled in time: what ``GET /libraries/{lib}/reference`` answers.

Only the reader API (:mod:`hybridopt.gaitlib`) and numpy are used, so the served numbers are the ones a consumer
reading the file would compute. The outputs and their time derivatives are the Bézier curves of the gait
(``Gait.desired``), which is what a tracking controller follows; the node arrays (q, v, τ, contact forces) are
linear interpolations between the stored nodes. The stored step is repeated ``periods`` times (one period is one
stored step, the left-stance one; mirroring it into the right-stance step is the consumer's business, see
library/README.md).

With ``interpolate``, the curves and durations are those of ``GaitLibrary.interpolate``; the node arrays, which an
interpolated gait lacks, are the same linear blend of the two neighbouring gaits, each sampled at the same domain
and domain phase, so a contact force never bleeds across a touchdown.
"""

from __future__ import annotations

import functools
import math
import weakref
from dataclasses import dataclass
from typing import Any

import numpy as np
import yaml

from hybridopt.bezier import bernstein_basis
from hybridopt.gaitlib import Gait, GaitLibrary

MAX_SAMPLES = 10_000  # a bound on one answer's size, whatever rate and periods ask for


class SamplingError(ValueError):
    """A reference that cannot be sampled as asked (speed outside the library, a rate or period count out of
    bounds); the message says which and what the bounds are."""


@dataclass(frozen=True)
class Neighbours:
    """The stored gaits a speed falls between, and the weight of the faster one (what ``interpolate`` blends)."""

    lower: str
    upper: str
    weight: float


def neighbours(lib: GaitLibrary, speed: float) -> Neighbours:
    """The pair ``GaitLibrary.interpolate`` blends at ``speed`` (the same search, so the same pair)."""
    speeds = lib.speeds
    names = lib.names
    i = int(np.clip(np.searchsorted(speeds, speed, side="right") - 1, 0, max(len(names) - 2, 0)))
    j = min(i + 1, len(names) - 1)
    a, b = speeds[i], speeds[j]
    return Neighbours(names[i], names[j], 0.0 if a == b else float((speed - a) / (b - a)))


def check_speed(lib: GaitLibrary, speed: float) -> None:
    lo, hi = float(lib.speeds[0]), float(lib.speeds[-1])
    if not (math.isfinite(speed) and lo <= speed <= hi):
        raise SamplingError(f"speed {speed} m/s outside the library's range [{lo}, {hi}] m/s")


def sample_times(step_duration: float, rate: float, periods: float) -> np.ndarray:
    """Sample times ``k / rate`` over ``periods`` steps (the end excluded, so repeated answers tile)."""
    if not (math.isfinite(rate) and rate > 0):
        raise SamplingError(f"rate {rate} Hz: expected a finite number > 0")
    if not (math.isfinite(periods) and periods > 0):
        raise SamplingError(f"periods {periods}: expected a finite number > 0")
    n = max(1, math.ceil(periods * step_duration * rate - 1e-9))
    if n > MAX_SAMPLES:
        raise SamplingError(
            f"{n} samples asked ({periods} periods of {step_duration:.4f} s at {rate} Hz); at most {MAX_SAMPLES}"
        )
    return np.arange(n, dtype=float) / rate


def domain_contacts(lib: GaitLibrary, contact_names: list[str]) -> np.ndarray:
    """Which contacts each domain holds [n_d, nc], from the problem text stored in the library."""
    return _held(lib.header.problem_yaml, tuple(contact_names))


@functools.lru_cache(maxsize=64)
def _held(problem_yaml: str, contact_names: tuple[str, ...]) -> np.ndarray:
    """(Parsing the problem text costs more than sampling a reference: once per library.)"""
    problem = yaml.safe_load(problem_yaml) or {}
    domains = problem.get("domains", [])
    held = np.array([[c in (d.get("contacts") or []) for c in contact_names] for d in domains], dtype=bool)
    held.flags.writeable = False
    return held


@dataclass(frozen=True)
class _NodeTable:
    """A stored gait's node arrays side by side in one matrix, so that sampling them is one gather and one blend
    rather than one per array (the answer is the same number for number: the same operations on each column)."""

    t: np.ndarray  # node times [n]
    starts: np.ndarray  # each domain's start time [n_d]
    durations: np.ndarray  # each domain's duration [n_d]
    values: np.ndarray  # q | v | tau | contact wrench (flattened), [n, k]
    columns: dict[str, tuple[slice, tuple[int, ...]]]  # each array's columns and its shape per node


_TABLES: weakref.WeakKeyDictionary[Gait, _NodeTable] = weakref.WeakKeyDictionary()


def _node_table(gait: Gait) -> _NodeTable:
    """The gait's table, made once per stored gait (a reloaded library has new gaits, so a new table)."""
    table = _TABLES.get(gait)
    if table is None:
        arrays = {key: np.asarray(getattr(gait.data, key), dtype=float) for key in _NODE_KEYS}
        columns, start = {}, 0
        for key, values in arrays.items():
            width = int(np.prod(values.shape[1:], dtype=int))
            columns[key] = (slice(start, start + width), values.shape[1:])
            start += width
        dd = np.asarray(gait.data.domain_durations, dtype=float)
        table = _NodeTable(
            t=np.asarray(gait.data.t, dtype=float),
            starts=np.concatenate([[0.0], np.cumsum(dd)[:-1]]),
            durations=dd,
            values=np.concatenate([v.reshape(len(v), -1) for v in arrays.values()], axis=1),
            columns=columns,
        )
        _TABLES[gait] = table
    return table


def _clip(x: np.ndarray, lo: float, hi: float) -> np.ndarray:
    """``np.clip`` for arrays without NaN, as two ufuncs: the same values without np.clip's per-call checks,
    which cost more than the clipping of a reference's few hundred samples."""
    return np.minimum(np.maximum(x, lo), hi)


def _interp_weights(nodes: np.ndarray, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """For times ``t``: the node before each (index j) and the weight of the node after it, as ``np.interp``
    finds them (nodes[j] <= t < nodes[j + 1]; outside the nodes, the end values; at a repeated node time, the
    later node)."""
    n = len(nodes)
    if n == 1:
        return np.zeros(len(t), dtype=int), np.zeros(len(t))
    j = _clip(np.searchsorted(nodes, t, side="right") - 1, 0, n - 2)
    dt = nodes[j + 1] - nodes[j]
    f = np.divide(t - nodes[j], dt, out=np.zeros(len(t)), where=dt > 0)
    return j, _clip(f, 0.0, 1.0)


_NODE_KEYS = ("q", "v", "tau", "contact_wrench")


def _nodes_at(table: _NodeTable, domain: np.ndarray, s: np.ndarray) -> np.ndarray:
    """The table's rows linearly interpolated at the points (domain, domain phase s) of its gait, [len(s), k]."""
    j, f = _interp_weights(table.t, table.starts[domain] + s * table.durations[domain])
    values = table.values
    if len(values) == 1:
        return values[j]
    w = f[:, None]
    return (1.0 - w) * values[j] + w * values[j + 1]


def _desired(gait: Gait, domain: np.ndarray, s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``gait.desired`` at the points (domain, domain phase s): one matrix product per domain instead of a
    product and a sum over per-sample copies of the coefficients (equal up to the order of the sums)."""
    coeffs = np.asarray(gait.data.bezier, dtype=float)  # [n_d, n_out, M + 1]
    dd = np.asarray(gait.data.domain_durations, dtype=float)
    degree = coeffs.shape[-1] - 1
    basis = bernstein_basis(s, degree)
    lower = bernstein_basis(s, degree - 1) if degree > 0 else None
    y = np.zeros((len(s), coeffs.shape[1]))
    ydot = np.zeros_like(y)
    for d in np.unique(domain):
        rows = domain == d
        y[rows] = basis[rows] @ coeffs[d].T
        if lower is not None:
            ydot[rows] = (lower[rows] @ (degree * np.diff(coeffs[d], axis=-1)).T) / dd[d]
    return y, ydot


def sample_reference(
    lib: GaitLibrary, speed: float, rate: float = 200.0, periods: float = 2.0, interpolate: bool = False
) -> dict[str, Any]:
    """The reference at ``speed``, sampled at ``rate`` Hz over ``periods`` steps, as numpy arrays and plain values.

    ``interpolate``: the gait ``lib.interpolate(speed)`` (node arrays blended between its neighbours), else
    ``lib.nearest(speed)``. ``SamplingError`` for a speed outside the library or a sampling out of bounds."""
    check_speed(lib, speed)
    if interpolate:
        gait = lib.interpolate(speed)
        pair = neighbours(lib, speed)
        used = [pair.lower, pair.upper]
    else:
        gait = lib.nearest(speed)
        pair = None
        used = [gait.name]
    T = float(gait.data.step_duration)
    t = sample_times(T, rate, periods)
    step = np.floor(t / T + 1e-12)
    phase = _clip(t / T - step, 0.0, 1.0)
    domain, s = gait.domain_phase(phase)
    y, ydot = _desired(gait, domain, s)
    if pair is None:
        table = _node_table(gait)
        values = _nodes_at(table, domain, s)
    else:
        table, upper = _node_table(lib.gait(pair.lower)), _node_table(lib.gait(pair.upper))
        w = pair.weight
        values = (1.0 - w) * _nodes_at(table, domain, s) + w * _nodes_at(upper, domain, s)
    nodes = {key: values[:, columns].reshape((len(t), *shape)) for key, (columns, shape) in table.columns.items()}
    first = lib.gait(used[0]).data
    contact_names = list(first.contact_names or [])
    held = domain_contacts(lib, contact_names)
    contact = held[domain] if held.shape[0] == len(gait.data.domains) else np.any(nodes["contact_wrench"] != 0, -1)
    return {
        "speed": float(speed),
        "interpolated": bool(interpolate),
        "gait": gait.name,
        "gaits": used,
        "weight": None if pair is None else pair.weight,
        "rate": float(rate),
        "periods": float(periods),
        "step_duration": T,
        "step_length": float(gait.data.step_length),
        "domains": list(gait.data.domains),
        "domain_durations": np.asarray(gait.data.domain_durations, dtype=float),
        "joint_names": list(lib.header.joint_names),
        "output_names": list(lib.header.output_names),
        "contact_names": contact_names,
        "t": t,
        "phase": phase,
        "step": step.astype(int),
        "domain": domain.astype(int),
        "q": nodes["q"],
        "v": nodes["v"],
        "tau": nodes["tau"],
        "outputs": y,
        "outputs_dot": ydot,
        "contact": contact,
        "contact_force": nodes["contact_wrench"][..., :3],
    }
