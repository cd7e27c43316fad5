"""Bézier curves in Bernstein form, vectorized with numpy: the shape of every virtual constraint.

Shared by the optimizer (which needs the basis at fixed node phases, so curves stay linear in their
coefficients), the gait-library reader and ``verify``. numpy only.
"""

from __future__ import annotations

import math

import numpy as np


def bernstein_basis(s: np.ndarray | float, degree: int) -> np.ndarray:
    """Bernstein basis [len(s), degree + 1]; `0**0 == 1` in numpy makes the end points exact."""
    s = np.atleast_1d(np.asarray(s, dtype=float))[:, None]
    k = np.arange(degree + 1)
    binom = np.array([math.comb(degree, i) for i in k], dtype=float)
    return binom * s**k * (1.0 - s) ** (degree - k)


def bernstein_derivative_basis(s: np.ndarray | float, degree: int) -> np.ndarray:
    """d/ds of the Bernstein basis [len(s), degree + 1], so that dB/ds = coeffs @ basis.T stays linear."""
    s_arr = np.atleast_1d(np.asarray(s, dtype=float))
    if degree == 0:
        return np.zeros((len(s_arr), 1))
    lower = bernstein_basis(s_arr, degree - 1)
    out = np.zeros((len(s_arr), degree + 1))
    out[:, 1:] += degree * lower
    out[:, :-1] -= degree * lower
    return out


def bezier_eval(coeffs: np.ndarray, s: np.ndarray | float) -> np.ndarray:
    """Evaluate Bézier curves at phases `s`.

    coeffs [..., n_out, M+1]; leading dimensions broadcast against len(s), so per-sample coefficients
    [len(s), n_out, M+1] (e.g. each sample in its own domain) work as well as one set [n_out, M+1].
    Returns [len(s), n_out]. `s` is not clipped: outside [0, 1] the polynomial extrapolates.
    """
    c = np.asarray(coeffs, dtype=float)
    return np.sum(c * bernstein_basis(s, c.shape[-1] - 1)[:, None, :], axis=-1)


def bezier_derivative_eval(coeffs: np.ndarray, s: np.ndarray | float) -> np.ndarray:
    """d/ds of `bezier_eval(coeffs, s)`, [len(s), n_out]: a degree-M curve's derivative is the degree-(M-1)
    curve with coefficients M (c_{k+1} - c_k). Divide by the domain duration for a time derivative."""
    c = np.asarray(coeffs, dtype=float)
    degree = c.shape[-1] - 1
    if degree == 0:
        return np.zeros_like(bezier_eval(c, s))
    return bezier_eval(degree * np.diff(c, axis=-1), s)


def bezier_fit(s: np.ndarray, y: np.ndarray, degree: int) -> np.ndarray:
    """Least-squares Bézier coefficients [n_out, degree+1] of samples y [N, n_out] (or [N]) at phases s [N].

    Used to store the optimizer's curves and by `verify` to measure how well the stored curve reproduces the
    stored trajectory (the fit error).
    """
    s = np.asarray(s, dtype=float).ravel()
    y = np.asarray(y, dtype=float)
    y2 = y.reshape(len(y), -1)
    if len(s) != len(y2):
        raise ValueError(f"bezier_fit: {len(s)} phases but {len(y2)} samples")
    if degree < 0 or len(s) < degree + 1:
        raise ValueError(f"bezier_fit: degree {degree} needs at least {degree + 1} samples, got {len(s)}")
    sol, *_ = np.linalg.lstsq(bernstein_basis(s, degree), y2, rcond=None)
    return sol.T
