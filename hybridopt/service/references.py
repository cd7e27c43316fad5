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
from dataclasses import dataclass
from typing import Any

import numpy as np
import yaml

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


def _node_times(gait: Gait, domain: np.ndarray, s: np.ndarray) -> np.ndarray:
    """The times in ``gait`` of the points at domain phase ``s`` of domains ``domain``."""
    dd = np.asarray(gait.data.domain_durations, dtype=float)
    starts = np.concatenate([[0.0], np.cumsum(dd)[:-1]])
    return starts[domain] + s * dd[domain]


def _interp_weights(nodes: np.ndarray, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """For times ``t``: the node before each (index j) and the weight of the node after it, as ``np.interp``
    finds them (nodes[j] <= t < nodes[j + 1]; outside the nodes, the end values; at a repeated node time, the
    later node)."""
    n = len(nodes)
    if n == 1:
        return np.zeros(len(t), dtype=int), np.zeros(len(t))
    j = np.clip(np.searchsorted(nodes, t, side="right") - 1, 0, n - 2)
    dt = nodes[j + 1] - nodes[j]
    f = np.divide(t - nodes[j], dt, out=np.zeros(len(t)), where=dt > 0)
    return j, np.clip(f, 0.0, 1.0)


_NODE_KEYS = ("q", "v", "tau", "contact_wrench")


def _nodes_at(gait: Gait, domain: np.ndarray, s: np.ndarray) -> dict[str, np.ndarray]:
    """The node arrays linearly interpolated at the points (domain, domain phase s): every array at once."""
    j, f = _interp_weights(np.asarray(gait.data.t, dtype=float), _node_times(gait, domain, s))
    out = {}
    for key in _NODE_KEYS:
        values = np.asarray(getattr(gait.data, key), dtype=float)
        w = f.reshape((-1,) + (1,) * (values.ndim - 1))
        out[key] = (1.0 - w) * values[j] + w * values[j + 1] if len(values) > 1 else values[j]
    return out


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
    phase = np.clip(t / T - step, 0.0, 1.0)
    domain, s = gait.domain_phase(phase)
    y, ydot = gait.desired(phase)
    if pair is None:
        nodes = _nodes_at(gait, domain, s)
    else:
        lower, upper = _nodes_at(lib.gait(pair.lower), domain, s), _nodes_at(lib.gait(pair.upper), domain, s)
        w = pair.weight
        nodes = {key: (1.0 - w) * lower[key] + w * upper[key] for key in _NODE_KEYS}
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
