"""Numeric self-check of a robot's symbolic twin against Pinocchio (and its MuJoCo twin, where it has one).

``hybridopt model ROBOT.yaml`` runs this before anyone spends minutes on a solve: a wrong URDF, a joint type the
symbolic layer does not support, or a MuJoCo model that disagrees shows up as a number, not as a bad gait later.
"""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np
import pinocchio as pin

from hybridopt.model.robot import Robot
from hybridopt.model.symbolic import Reference


@dataclass(frozen=True)
class CheckRow:
    quantity: str
    max_error: float
    tolerance: float

    @property
    def ok(self) -> bool:
        return bool(self.max_error <= self.tolerance)


def symbolic_vs_pinocchio(robot: Robot, samples: int = 20, seed: int = 0) -> list[CheckRow]:
    sym, model, data = robot.symbolic, robot.model, robot.data
    q, v, a = ca.SX.sym("q", robot.nq), ca.SX.sym("v", robot.nv), ca.SX.sym("a", robot.nv)
    kin = sym.kinematics(q, v, a)
    frame = robot.contacts[0].frame
    fid = model.getFrameId(frame)
    outputs = {
        "rnea": sym.rnea(q, v, a, kin=kin),
        "com": sym.com(kin),
        f"placement({frame})": sym.frame_placement(kin, frame).p,
        f"velocity({frame}, world-aligned)": sym.frame_velocity(kin, frame, Reference.LOCAL_WORLD_ALIGNED),
        f"acceleration({frame}, local)": sym.frame_acceleration(kin, frame, Reference.LOCAL),
    }
    fn = ca.Function("check", [q, v, a], list(outputs.values()))
    errors = dict.fromkeys(outputs, 0.0)
    rng = np.random.default_rng(seed)
    for _ in range(samples):
        qn, vn, an = robot.random_configuration(rng), rng.normal(size=robot.nv), rng.normal(size=robot.nv)
        pin.forwardKinematics(model, data, qn, vn, an)
        pin.updateFramePlacements(model, data)
        reference = [
            pin.rnea(model, data, qn, vn, an),
            pin.centerOfMass(model, data, qn),
            data.oMf[fid].translation,
            pin.getFrameVelocity(model, data, fid, pin.LOCAL_WORLD_ALIGNED).vector,
            pin.getFrameAcceleration(model, data, fid, pin.LOCAL).vector,
        ]
        pin.forwardKinematics(model, data, qn, vn, an)
        for key, ours, ref in zip(outputs, fn(qn, vn, an), reference, strict=True):
            scale = max(1.0, float(np.abs(ref).max()))
            errors[key] = max(errors[key], float(np.abs(np.array(ours).ravel() - ref).max()) / scale)
    return [CheckRow(k, e, 1e-9) for k, e in errors.items()]


def mujoco_vs_pinocchio(robot: Robot, samples: int = 20, seed: int = 0) -> list[CheckRow]:
    import mujoco

    from hybridopt.model import mujoco_model as mm

    model = mm.build_mujoco_model(robot)
    model.opt.disableflags |= mujoco.mjtDisableBit.mjDSBL_CONSTRAINT  # compare rigid-body dynamics only
    data = mujoco.MjData(model)
    rng = np.random.default_rng(seed)
    err_m = err_g = err_inv = 0.0
    for _ in range(samples):
        q, v, acc = robot.random_configuration(rng), rng.normal(size=robot.nv), rng.normal(size=robot.nv)
        qpos, qvel = mm.pin_to_mujoco(robot, q, v)
        data.qpos[:], data.qvel[:] = qpos, 0.0
        mujoco.mj_forward(model, data)
        M = np.zeros((model.nv, model.nv))
        mujoco.mj_fullM(model, data, M)
        T = mm.velocity_map(robot, q)
        M_pin = pin.crba(robot.model, robot.data, q)
        M_pin = np.triu(M_pin) + np.triu(M_pin, 1).T
        err_m = max(err_m, float(np.abs(T.T @ M @ T - M_pin).max() / np.abs(M_pin).max()))
        g_pin = pin.computeGeneralizedGravity(robot.model, robot.data, q)
        g_mj = mm.mujoco_to_pin_force(robot, q, data.qfrc_bias)
        err_g = max(err_g, float(np.abs(g_mj - g_pin).max() / np.abs(g_pin).max()))
        data.qvel[:] = qvel
        data.qacc[:] = mm.pin_to_mujoco_acceleration(robot, q, v, acc)
        mujoco.mj_inverse(model, data)
        tau_pin = pin.rnea(robot.model, robot.data, q, v, acc)
        tau_mj = mm.mujoco_to_pin_force(robot, q, data.qfrc_inverse)
        err_inv = max(err_inv, float(np.abs(tau_mj - tau_pin).max() / np.abs(tau_pin).max()))
    return [
        CheckRow("MuJoCo mass matrix (relative)", err_m, 1e-8),
        CheckRow("MuJoCo gravity forces (relative)", err_g, 1e-8),
        CheckRow("MuJoCo mj_inverse vs pin.rnea (relative)", err_inv, 1e-8),
    ]


def format_rows(rows: list[CheckRow]) -> str:
    width = max(len(r.quantity) for r in rows)
    lines = [f"  {'quantity':<{width}}  {'max error':>10}  {'tolerance':>9}  result"]
    lines += [
        f"  {r.quantity:<{width}}  {r.max_error:10.2e}  {r.tolerance:9.0e}  {'ok' if r.ok else 'FAIL'}" for r in rows
    ]
    return "\n".join(lines)
