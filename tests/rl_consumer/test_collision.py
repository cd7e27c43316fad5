"""The simulated G1 collides through capsules fitted to its link meshes: a small model with the same dynamics, no
contact on any stored gait's state, a fall still detected, and the meshes still used for pictures."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from hybridopt.model.mujoco_model import build_mujoco_spec
from rl_consumer.config import DEFAULT_LIBRARY, EnvConfig
from rl_consumer.env import G1RunEnv
from rl_consumer.task import load_task

pytestmark = pytest.mark.skipif(not DEFAULT_LIBRARY.is_file(), reason="needs the shipped library/g1_run.h5")
DYNAMICS_FIELDS = (
    *("body_mass", "body_inertia", "body_ipos", "body_iquat", "body_pos", "body_quat", "dof_armature", "jnt_range"),
    *("actuator_gainprm", "actuator_biasprm", "actuator_forcerange", "sensor_type", "sensor_adr"),
)


@pytest.fixture(scope="module")
def tasks():
    return load_task(DEFAULT_LIBRARY), load_task(DEFAULT_LIBRARY, body_collision="meshes")


def test_capsule_model_is_small_with_the_dynamics_unchanged(tasks):
    lean, full = (t.model for t in tasks)
    assert lean.nmesh == 0 and full.nmesh > 0
    assert lean.nbuffer < 0.01 * full.nbuffer  # 75 kB against 34 MB
    for field in DYNAMICS_FIELDS:
        np.testing.assert_array_equal(getattr(lean, field), getattr(full, field), err_msg=field)
    capsule, mesh = mujoco.mjtGeom.mjGEOM_CAPSULE, mujoco.mjtGeom.mjGEOM_MESH
    was_mesh = full.geom_type == mesh
    assert was_mesh.sum() == 24 and (lean.geom_type[was_mesh] == capsule).all()
    np.testing.assert_array_equal(lean.geom_type[~was_mesh], full.geom_type[~was_mesh])  # feet spheres, floor
    np.testing.assert_array_equal(lean.geom_size[~was_mesh], full.geom_size[~was_mesh])
    np.testing.assert_array_equal(lean.geom_contype, full.geom_contype)
    np.testing.assert_array_equal(lean.geom_conaffinity, full.geom_conaffinity)
    np.testing.assert_array_equal(lean.geom_bodyid, full.geom_bodyid)


def test_capsules_are_the_ones_mujoco_fits_to_the_meshes(tasks):
    """Written out explicitly (the meshes gone), each capsule keeps the size and pose MuJoCo fitted to its mesh,
    also on links the compiler fuses into their parent (the torso's logo and head)."""
    spec = build_mujoco_spec(tasks[0].robot)
    for geom in spec.geoms:
        if geom.type == mujoco.mjtGeom.mjGEOM_MESH:
            geom.type = mujoco.mjtGeom.mjGEOM_CAPSULE  # naming its mesh: fitted by the compiler
    fitted, lean = spec.compile(), tasks[0].model
    for field in ("geom_size", "geom_pos", "geom_quat"):
        np.testing.assert_allclose(getattr(lean, field), getattr(fitted, field), atol=1e-12, err_msg=field)
    assert not [lean.site(i).name for i in range(lean.nsite) if lean.site(i).name.startswith("_capsule_fit")]


def _link_geoms(model: mujoco.MjModel, task) -> np.ndarray:
    return np.flatnonzero(~np.isin(model.geom_bodyid, [0, *task.foot_bodies]))  # neither the floor nor the feet


def _floor_distances(model: mujoco.MjModel, task) -> np.ndarray:
    """Least distance of each link geom to the floor over every node of every stored gait, both stances."""
    data = mujoco.MjData(model)
    floor, links = model.geom("floor").id, _link_geoms(model, task)
    least = np.full(len(links), np.inf)
    for states in task.reference_states:
        for qpos in states.qpos.reshape(-1, model.nq):
            data.qpos[:] = qpos
            mujoco.mj_kinematics(model, data)
            least = np.minimum(least, [mujoco.mj_geomDistance(model, data, g, floor, 1.0, None) for g in links])
    return least


def test_capsules_stay_off_the_floor_like_the_meshes_on_every_gait(tasks):
    lean, full = tasks
    capsules, meshes = _floor_distances(lean.model, lean), _floor_distances(full.model, full)
    assert (capsules > 0.015).all()  # the closest, an ankle-pitch link, 2.3 cm: no contact while running
    knees = [full.model.body(f"{side}_knee_link").id for side in ("left", "right")]
    knee = np.isin(full.model.geom_bodyid[_link_geoms(full.model, full)], knees)
    assert knee.sum() == 2
    # the capsules have the meshes' size: the same clearance to 2 cm wherever a link comes near the floor (within
    # 15 cm), except where the knee mesh reaches down the shin; higher up a capsule's ends may differ from the mesh
    near = meshes < 0.15
    assert near.sum() >= 4  # the ankle and shin links of both legs
    np.testing.assert_allclose(capsules[near & ~knee], meshes[near & ~knee], atol=0.02)
    assert (capsules[knee] - meshes[knee] < 0.06).all()


def test_a_fallen_robot_touches_the_ground_through_its_capsules(tasks):
    lean = tasks[0]
    cfg = EnvConfig(num_envs=2, library=str(DEFAULT_LIBRARY))
    cfg.sim.num_threads = 1
    env = G1RunEnv(cfg, task=lean)
    try:
        qpos = lean.default_qpos.copy()  # robot 1 lies on its back
        qpos[2], qpos[3:7] = 0.05, [np.sqrt(0.5), 0.0, -np.sqrt(0.5), 0.0]
        env.backend.reset(np.array([1]), qpos[None], np.zeros((1, lean.model.nv)))
        assert env.backend.state().illegal_contact.tolist() == [False, True]
    finally:
        env.close()


def test_the_render_model_has_the_meshes_and_the_same_state_layout(tasks):
    lean = tasks[0]
    render = lean.render_model()
    assert render.nmesh == 24
    assert (render.nq, render.nv, render.nu, render.nsite, render.nsensordata) == (
        lean.model.nq, lean.model.nv, lean.model.nu, lean.model.nsite, lean.model.nsensordata)  # fmt: skip


def test_env_refuses_a_task_with_other_collision_geometry(tasks):
    cfg = EnvConfig(num_envs=1, library=str(DEFAULT_LIBRARY))
    with pytest.raises(ValueError, match="meshes body collision"):
        G1RunEnv(cfg, task=tasks[1])
    with pytest.raises(ValueError, match="body_collision must be one of"):
        load_task(DEFAULT_LIBRARY, body_collision="boxes")
