"""Rigid-body spatial algebra on CasADi SX expressions, in Pinocchio's conventions.

Pinocchio orders motions as (linear, angular) and forces as (force, torque); a placement ``aMb`` maps coordinates
of frame b into frame a. Everything here works on plain ``casadi.SX`` so that the symbolic algorithms in
:mod:`hybridopt.model.symbolic` read like the textbook recursions and expand into small graphs.
"""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np

SMALL_ANGLE_SQ = 1e-8  # below this squared angle the Taylor series are exact to double precision


def skew(w: ca.SX) -> ca.SX:
    return ca.vertcat(
        ca.horzcat(0, -w[2], w[1]),
        ca.horzcat(w[2], 0, -w[0]),
        ca.horzcat(-w[1], w[0], 0),
    )


def cross(a: ca.SX, b: ca.SX) -> ca.SX:
    return ca.vertcat(a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0])


def _safe_sqrt(x: ca.SX) -> ca.SX:
    """sqrt that never sees 0, so the unused branch of an if_else cannot inject NaN derivatives."""
    return ca.sqrt(ca.if_else(x < SMALL_ANGLE_SQ, 1.0, x))


def _series(theta_sq: ca.SX, exact: ca.SX, taylor: ca.SX) -> ca.SX:
    return ca.if_else(theta_sq < SMALL_ANGLE_SQ, taylor, exact)


def axis_angle_rotation(axis: np.ndarray, angle: ca.SX) -> ca.SX:
    """Rodrigues' formula for a constant unit axis: the joint transform of a revolute joint."""
    K = ca.DM(skew_np(axis))
    return ca.DM.eye(3) + ca.sin(angle) * K + (1 - ca.cos(angle)) * (K @ K)


def skew_np(w: np.ndarray) -> np.ndarray:
    return np.array([[0.0, -w[2], w[1]], [w[2], 0.0, -w[0]], [-w[1], w[0], 0.0]])


def quat_to_rotation(quat: ca.SX) -> ca.SX:
    """Rotation of a unit quaternion stored (x, y, z, w), as Pinocchio stores it in q."""
    x, y, z, w = quat[0], quat[1], quat[2], quat[3]
    return ca.vertcat(
        ca.horzcat(1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)),
        ca.horzcat(2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)),
        ca.horzcat(2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)),
    )


def quat_multiply(a: ca.SX, b: ca.SX) -> ca.SX:
    """Hamilton product a ⊗ b of (x, y, z, w) quaternions."""
    av, aw = a[0:3], a[3]
    bv, bw = b[0:3], b[3]
    vec = aw * bv + bw * av + cross(av, bv)
    return ca.vertcat(vec, aw * bw - ca.dot(av, bv))


def quat_conjugate(a: ca.SX) -> ca.SX:
    return ca.vertcat(-a[0:3], a[3])


def exp3_quat(w: ca.SX) -> ca.SX:
    """Quaternion of the rotation exp([w]x)."""
    theta_sq = ca.dot(w, w)
    theta = _safe_sqrt(theta_sq)
    half_sinc = _series(theta_sq, ca.sin(theta / 2) / theta, 0.5 - theta_sq / 48)
    cos_half = _series(theta_sq, ca.cos(theta / 2), 1 - theta_sq / 8)
    return ca.vertcat(half_sinc * w, cos_half)


def log3_quat(quat: ca.SX) -> ca.SX:
    """Rotation vector of a unit quaternion, taking the shorter of the two equivalent rotations."""
    sign = ca.if_else(quat[3] < 0, -1.0, 1.0)
    vec, w = sign * quat[0:3], sign * quat[3]
    n_sq = ca.dot(vec, vec)
    n = _safe_sqrt(n_sq)
    # theta / n with theta = 2 atan2(n, w); for small n: 2/w (1 - n²/(3 w²))
    ratio = _series(n_sq, 2 * ca.atan2(n, w) / n, 2 / w * (1 - n_sq / (3 * w * w)))
    return ratio * vec


def so3_left_jacobian(w: ca.SX) -> ca.SX:
    """V(w) with exp6((v, w)).translation = V(w) v."""
    theta_sq = ca.dot(w, w)
    theta = _safe_sqrt(theta_sq)
    W = skew(w)
    c1 = _series(theta_sq, (1 - ca.cos(theta)) / theta_sq, 0.5 - theta_sq / 24)
    c2 = _series(theta_sq, (theta - ca.sin(theta)) / (theta_sq * theta), 1.0 / 6 - theta_sq / 120)
    return ca.SX.eye(3) + c1 * W + c2 * (W @ W)


def so3_left_jacobian_inverse(w: ca.SX) -> ca.SX:
    theta_sq = ca.dot(w, w)
    theta = _safe_sqrt(theta_sq)
    W = skew(w)
    exact = (1 - theta * ca.sin(theta) / (2 * (1 - ca.cos(theta)))) / theta_sq
    c2 = _series(theta_sq, exact, 1.0 / 12 + theta_sq / 720)
    return ca.SX.eye(3) - 0.5 * W + c2 * (W @ W)


@dataclass(frozen=True)
class Transform:
    """A placement aMb: rotation R and translation p of frame b expressed in frame a."""

    R: ca.SX
    p: ca.SX

    @staticmethod
    def from_pin(se3) -> Transform:
        return Transform(ca.SX(ca.DM(se3.rotation)), ca.SX(ca.DM(se3.translation)))

    def __mul__(self, other: Transform) -> Transform:
        return Transform(self.R @ other.R, self.R @ other.p + self.p)

    def inverse(self) -> Transform:
        return Transform(self.R.T, -(self.R.T @ self.p))

    def act_point(self, x: ca.SX) -> ca.SX:
        return self.R @ x + self.p

    def act_motion(self, m: ca.SX) -> ca.SX:
        """Motion given in frame b, expressed in frame a."""
        w = self.R @ m[3:6]
        return ca.vertcat(self.R @ m[0:3] + cross(self.p, w), w)

    def act_inv_motion(self, m: ca.SX) -> ca.SX:
        """Motion given in frame a, expressed in frame b."""
        w = m[3:6]
        return ca.vertcat(self.R.T @ (m[0:3] - cross(self.p, w)), self.R.T @ w)

    def act_force(self, f: ca.SX) -> ca.SX:
        """Force given in frame b, expressed in frame a (dual of act_motion)."""
        lin = self.R @ f[0:3]
        return ca.vertcat(lin, self.R @ f[3:6] + cross(self.p, lin))


def motion_cross_motion(v: ca.SX, m: ca.SX) -> ca.SX:
    """v × m for spatial motions."""
    return ca.vertcat(cross(v[3:6], m[0:3]) + cross(v[0:3], m[3:6]), cross(v[3:6], m[3:6]))


def motion_cross_force(v: ca.SX, f: ca.SX) -> ca.SX:
    """v ×* f: the rate of change of a force carried by motion v."""
    return ca.vertcat(cross(v[3:6], f[0:3]), cross(v[3:6], f[3:6]) + cross(v[0:3], f[0:3]))


@dataclass(frozen=True)
class Inertia:
    """Spatial inertia of a body: mass, centre of mass c and rotational inertia about c, in the body frame."""

    mass: float
    com: np.ndarray
    inertia: np.ndarray

    @staticmethod
    def from_pin(inertia) -> Inertia:
        return Inertia(float(inertia.mass), np.array(inertia.lever), np.array(inertia.inertia))

    def momentum(self, v: ca.SX) -> ca.SX:
        """I·v: (m (v − c × ω), I_c ω + c × f)."""
        c = ca.DM(self.com)
        f = self.mass * (v[0:3] - cross(c, v[3:6]))
        return ca.vertcat(f, ca.DM(self.inertia) @ v[3:6] + cross(c, f))
