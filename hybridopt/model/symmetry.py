"""Left/right mirror maps of configurations, velocities and torques.

A running half-gait is made periodic by relabelling: the state after impact, mirrored about the sagittal (x-z)
plane with the legs swapped, must equal the initial state. The map is a joint permutation with sign flips plus a
reflection of the free-flyer; it is an involution, which ``tests/hybridopt/model/test_robot.py`` checks together
with the mirrored foot placements.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from hybridopt.errors import ConfigError
from hybridopt.model.robot_config import SymmetrySpec

# Reflection about the x-z plane: diag(1, -1, 1). Points map as (x, -y, z); a rotation R maps to S R S, which for
# a quaternion (x, y, z, w) is (-x, y, -z, w); a body twist maps its linear part like a point and its angular part
# (a pseudo-vector) as (-wx, wy, -wz).
_POINT = np.array([1.0, -1.0, 1.0])
_QUAT = np.array([-1.0, 1.0, -1.0, 1.0])
_ANGULAR = np.array([-1.0, 1.0, -1.0])


@dataclass(frozen=True)
class MirrorMap:
    """Index and sign maps in q and v space: ``mirror(x)[i] = sign[i] * x[perm[i]]``."""

    q_perm: np.ndarray
    q_sign: np.ndarray
    v_perm: np.ndarray
    v_sign: np.ndarray
    tau_perm: np.ndarray
    tau_sign: np.ndarray

    def q(self, q: np.ndarray) -> np.ndarray:
        return self.q_sign * np.asarray(q)[..., self.q_perm]

    def v(self, v: np.ndarray) -> np.ndarray:
        return self.v_sign * np.asarray(v)[..., self.v_perm]

    def tau(self, tau: np.ndarray) -> np.ndarray:
        return self.tau_sign * np.asarray(tau)[..., self.tau_perm]


def mirrored_name(name: str, swap: tuple[str, str]) -> str:
    a, b = swap
    if a in name:
        return name.replace(a, b)
    if b in name:
        return name.replace(b, a)
    return name


def build_mirror_map(
    spec: SymmetrySpec,
    file: object,
    joint_names: list[str],
    joint_idx_q: list[int],
    joint_idx_v: list[int],
    free_flyer: bool,
    nq: int,
    nv: int,
    actuated_v_index: np.ndarray,
) -> MirrorMap:
    """Build the maps for the 1-dof joints named ``joint_names`` (plus a free-flyer in q[0:7], v[0:6])."""
    q_perm, q_sign = np.arange(nq), np.ones(nq)
    v_perm, v_sign = np.arange(nv), np.ones(nv)
    if free_flyer and spec.base == "sagittal":
        q_sign[0:3], q_sign[3:7] = _POINT, _QUAT
        v_sign[0:3], v_sign[3:6] = _POINT, _ANGULAR
    index = {name: k for k, name in enumerate(joint_names)}
    for k, name in enumerate(joint_names):
        partner = mirrored_name(name, spec.swap)
        if partner not in index:
            raise ConfigError(file, "symmetry.swap", f"joint {name!r} has no mirror joint {partner!r}")
        sign = -1.0 if any(fragment in name for fragment in spec.flip_sign) else 1.0
        p = index[partner]
        q_perm[joint_idx_q[k]], q_sign[joint_idx_q[k]] = joint_idx_q[p], sign
        v_perm[joint_idx_v[k]], v_sign[joint_idx_v[k]] = joint_idx_v[p], sign
    for fragment in spec.flip_sign:
        if not any(fragment in name for name in joint_names):
            raise ConfigError(file, "symmetry.flip_sign", f"fragment {fragment!r} matches no joint")
    position_of_v = {int(iv): k for k, iv in enumerate(actuated_v_index)}
    tau_perm = np.array([position_of_v[int(v_perm[iv])] for iv in actuated_v_index])
    tau_sign = v_sign[actuated_v_index]
    return MirrorMap(q_perm, q_sign, v_perm, v_sign, tau_perm, tau_sign)
