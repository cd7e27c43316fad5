"""The MuJoCo twin describes the same robot as the Pinocchio model: inertias, order, state conversion."""

from __future__ import annotations

import math

import mujoco
import numpy as np
import pinocchio as pin
import pytest

from hybridopt.model import mujoco_model as mm
from hybridopt.model.robot import Robot
from hybridopt.model.selfcheck import mujoco_vs_pinocchio


@pytest.fixture(scope="module")
def mj(g1: Robot) -> mujoco.MjModel:
    return mm.build_mujoco_model(g1)


def test_joint_order_is_identical(g1: Robot, mj: mujoco.MjModel):
    assert [mj.joint(j).name for j in range(1, mj.njnt)] == g1.joint_names
    assert [mj.actuator(k).name for k in range(mj.nu)] == g1.joint_names
    assert mj.nq == g1.nq and mj.nv == g1.nv
    assert mj.jnt_type[0] == mujoco.mjtJoint.mjJNT_FREE


def test_mass_matrix_gravity_and_inverse_dynamics_agree(g1: Robot):
    rows = mujoco_vs_pinocchio(g1, samples=20)
    for row in rows:
        assert row.max_error < 1e-8, row


def test_total_mass_and_armature(g1: Robot, mj: mujoco.MjModel):
    assert mj.body_mass.sum() == pytest.approx(g1.mass, rel=1e-12)
    assert np.allclose(mj.dof_armature, g1.armature)


def test_state_conversion_round_trip_and_world_velocity(g1: Robot, mj: mujoco.MjModel):
    rng = np.random.default_rng(0)
    data = mujoco.MjData(mj)
    for _ in range(10):
        q, v = g1.random_configuration(rng), rng.normal(size=g1.nv)
        qpos, qvel = mm.pin_to_mujoco(g1, q, v)
        q2, v2 = mm.mujoco_to_pin(g1, qpos, qvel)
        assert np.allclose(q2, q, atol=1e-14) and np.allclose(v2, v, atol=1e-14)
        # the pelvis world velocity that MuJoCo reports equals Pinocchio's world-aligned base velocity
        data.qpos[:], data.qvel[:] = qpos, qvel
        mujoco.mj_forward(mj, data)
        pin.forwardKinematics(g1.model, g1.data, q, v)
        base = pin.getVelocity(g1.model, g1.data, 1, pin.LOCAL_WORLD_ALIGNED).vector
        assert np.allclose(data.qvel[0:3], base[0:3], atol=1e-12)
        assert np.allclose(
            data.xpos[mj.body("left_ankle_roll_link").id],
            g1.frame_placement(q, "left_ankle_roll_link").translation,
            atol=1e-12,
        )


def test_position_actuators_use_the_g1_gains(g1: Robot, mj: mujoco.MjModel):
    omega = 2 * math.pi * 10.0
    knee = g1.joint_names.index("left_knee_joint")
    actuator = mj.actuator("left_knee_joint")
    assert actuator.gainprm[0] == pytest.approx(0.0251019 * omega**2)
    assert actuator.biasprm[2] == pytest.approx(-2 * 2.0 * 0.0251019 * omega)
    assert list(actuator.forcerange) == [-139.0, 139.0]
    assert mm.pd_gains(g1).kp[knee] == pytest.approx(actuator.gainprm[0])


def test_feet_rest_on_the_floor_at_the_sole_height(g1: Robot, mj: mujoco.MjModel):
    """Put the soles at z = 0 and the foot spheres touch the floor without penetrating it."""
    q = g1.neutral()
    q[2] = -g1.frame_placement(q, "left_sole").translation[2]
    qpos, qvel = mm.pin_to_mujoco(g1, q, np.zeros(g1.nv))
    data = mujoco.MjData(mj)
    data.qpos[:], data.qvel[:] = qpos, qvel
    mujoco.mj_forward(mj, data)
    floor = mj.geom("floor").id
    foot_contacts = [c for c in data.contact[: data.ncon] if floor in (c.geom1, c.geom2)]
    assert len(foot_contacts) == 8  # four spheres per foot
    assert max(abs(c.dist) for c in foot_contacts) < 1e-9


def test_contact_sites_sit_on_the_contact_frames(g1: Robot, mj: mujoco.MjModel):
    rng = np.random.default_rng(5)
    data = mujoco.MjData(mj)
    for _ in range(5):
        q = g1.random_configuration(rng)
        data.qpos[:], _ = mm.pin_to_mujoco(g1, q, np.zeros(g1.nv))
        mujoco.mj_kinematics(mj, data)
        for contact in g1.contacts:
            placement = g1.frame_placement(q, contact.frame)
            site = mj.site(contact.frame).id
            assert np.allclose(data.site_xpos[site], placement.translation, atol=1e-12)
            assert np.allclose(data.site_xmat[site].reshape(3, 3), placement.rotation, atol=1e-12)
