"""What a gait's curves say at a step phase, and how two gaits blend by speed: numpy alone.

The file reader (:class:`hybridopt.gaitlib.Gait`) and the HTTP client (:class:`hybridopt.client.RemoteGait`) both
evaluate gaits, from a file and from the server's numbers; this module is the one evaluation they share, so a
consumer gets the same answers whichever way it reads a library.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from hybridopt.bezier import bezier_derivative_eval, bezier_eval


class StepCurves:
    """The evaluation of one step's Bézier curves, for a class that has ``step_duration``, ``domain_durations``
    and ``bezier`` ([n_domains, n_out, degree + 1]) as attributes.

    `phase` is the phase over the whole step in [0, 1] (time t = phase * step_duration); values outside [0, 1]
    wrap modulo 1, a boundary between domains belongs to the later one, and phase 1.0 to the last domain."""

    step_duration: float
    domain_durations: Any
    bezier: Any

    def domain_phase(self, phase: np.ndarray | float) -> tuple[np.ndarray, np.ndarray]:
        """(domain index [len], domain phase s in [0, 1] [len]) of step phases."""
        p = np.atleast_1d(np.asarray(phase, dtype=float))
        p = np.where((p < 0.0) | (p > 1.0), np.mod(p, 1.0), p)
        t = p * float(self.step_duration)
        dd = np.asarray(self.domain_durations, dtype=float)
        ends = np.cumsum(dd)
        idx = np.minimum(np.searchsorted(ends, t, side="right"), len(dd) - 1)
        s = np.clip((t - (ends[idx] - dd[idx])) / dd[idx], 0.0, 1.0)
        return idx, s

    def domain_at(self, phase: np.ndarray | float) -> np.ndarray:
        """Domain index [len] of each step phase."""
        return self.domain_phase(phase)[0]

    def desired(self, phase: np.ndarray | float) -> tuple[np.ndarray, np.ndarray]:
        """Desired outputs y_d [len, n_out] and their TIME derivatives ydot_d = (dB/ds) / T_domain."""
        idx, s = self.domain_phase(phase)
        coeffs = np.asarray(self.bezier, dtype=float)[idx]
        T = np.asarray(self.domain_durations, dtype=float)[idx][:, None]
        return bezier_eval(coeffs, s), bezier_derivative_eval(coeffs, s) / T


def speed_bracket(speeds: np.ndarray, speed: float) -> tuple[int, int, float]:
    """The two neighbouring gaits of ``speed`` (indices into the ascending ``speeds``) and the weight of the
    second; ValueError outside the library's range."""
    lo, hi = speeds[0], speeds[-1]
    if not lo <= speed <= hi:
        raise ValueError(f"speed {speed} m/s outside the library's range [{lo}, {hi}] m/s")
    n = len(speeds)
    i = int(np.clip(np.searchsorted(speeds, speed, side="right") - 1, 0, max(n - 2, 0)))
    j = min(i + 1, n - 1)
    w = 0.0 if speeds[j] == speeds[i] else (speed - speeds[i]) / (speeds[j] - speeds[i])
    return i, j, float(w)


def check_interpolable(a: Any, b: Any) -> None:
    """ValueError unless gaits ``a`` and ``b`` (with ``name``, ``domains`` and ``bezier``) can be blended: the
    same domains and curve shapes."""
    if list(a.domains) != list(b.domains) or np.shape(a.bezier) != np.shape(b.bezier):
        raise ValueError(f"cannot interpolate gaits {a.name!r} and {b.name!r}: domains or Bézier shapes differ")


def lerp(w: float, x: Any, y: Any) -> np.ndarray:
    """(1 - w) x + w y, in float."""
    return (1.0 - w) * np.asarray(x, dtype=float) + w * np.asarray(y, dtype=float)
