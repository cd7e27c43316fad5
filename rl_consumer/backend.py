"""The physics behind the environment, kept behind one small interface: reset, step, read state, set params.

Rewards, observations and the reference only ever see a :class:`SimState` of batched torch tensors, so a batched
GPU engine (mujoco-warp) can replace :class:`MujocoCpuBackend` without touching them. The CPU backend keeps one
MjData (and, when physics is randomized, one MjModel) per environment and steps them on a thread pool: MuJoCo
releases the GIL inside its C calls, so the threads run the physics in parallel.

Everything the task reads comes from MuJoCo sensors (sites' pose and velocity, the whole-robot COM, contact
sensors on the feet), so one copy of ``sensordata`` per environment replaces dozens of Python-level reads. A policy
step ends with ``mj_step1`` and the next one begins with the matching ``mj_step2``: the same work as ``mj_step``,
but it leaves positions, velocities and their sensors evaluated at the new state; contact forces are those of the
last step's solve.
"""

from __future__ import annotations

import copy
import os
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, fields
from typing import Protocol

import mujoco
import numpy as np
import torch

from rl_consumer.spatial import quat_wxyz_to_matrix_numpy

_W = mujoco.mjtWarning
_BAD = [int(w) for w in (_W.mjWARN_BADQACC, _W.mjWARN_BADQPOS, _W.mjWARN_BADQVEL)]
_S = mujoco.mjtSensor
_FRAME_SENSORS = (_S.mjSENS_FRAMEPOS, _S.mjSENS_FRAMEQUAT, _S.mjSENS_FRAMEANGVEL, _S.mjSENS_FRAMELINVEL)


@dataclass
class SimState:
    """Batched simulator state after a step; world frame unless said otherwise (MuJoCo coordinates).

    Some tensors share memory with the backend's buffers: they hold until the next step or reset (clone to keep).
    """

    qpos: torch.Tensor  # [N, nq]: p, quat (w, x, y, z), joints
    qvel: torch.Tensor  # [N, nv]: world linear velocity, base-frame angular velocity, joint rates
    base_rot: torch.Tensor  # [N, 3, 3] floating-base orientation
    site_pos: torch.Tensor  # [N, ns, 3]
    site_rot: torch.Tensor  # [N, ns, 3, 3]
    site_vel: torch.Tensor  # [N, ns, 6]: (angular, linear) velocity of the site, world frame
    com_pos: torch.Tensor  # [N, 3] whole-robot centre of mass
    com_vel: torch.Tensor  # [N, 3]
    foot_force: torch.Tensor  # [N, 2] magnitude of the ground force on each foot (stance-contact order)
    actuator_force: torch.Tensor  # [N, nu] applied joint torques (after the actuators' force limits)
    illegal_contact: torch.Tensor  # [N] bool: a body other than the feet touches the ground
    unstable: torch.Tensor  # [N] bool: NaN/inf, a MuJoCo bad-state warning, or an absurd speed

    def rows(self, ids: torch.Tensor) -> SimState:
        return SimState(**{f.name: getattr(self, f.name)[ids] for f in fields(self)})


@dataclass
class PhysicsParams:
    """Per-environment physical parameters (randomization), rows aligned with the env ids they are set for."""

    kp_scale: np.ndarray  # [k, nu]
    kd_scale: np.ndarray  # [k, nu]
    torso_com_offset: np.ndarray  # [k, 3] m
    torso_added_mass: np.ndarray  # [k] kg
    contact_solref: np.ndarray  # [k, 2] (timeconst, dampratio) of floor and foot geoms
    joint_friction: np.ndarray  # [k, nu] N m
    armature_scale: np.ndarray  # [k, nu]
    ground_friction: np.ndarray  # [k] sliding friction of floor and feet


class PhysicsBackend(Protocol):
    num_envs: int

    def reset(self, env_ids: np.ndarray, qpos: np.ndarray, qvel: np.ndarray) -> None: ...

    def step(self, ctrl: np.ndarray) -> None:
        """Hold joint targets `ctrl` [N, nu] for one policy step (`decimation` physics steps)."""

    def state(self) -> SimState: ...

    def set_params(self, env_ids: np.ndarray, params: PhysicsParams) -> None: ...

    def add_base_velocity(self, env_ids: np.ndarray, dv: np.ndarray) -> None: ...


def add_state_sensors(spec: mujoco.MjSpec, root_body: str, feet: tuple[str, str], floor: str = "floor") -> None:
    """The sensors SimState is read from: pose and velocity of every site, COM of the robot, and contact
    sensors (count and net force) between the floor and each foot and between the floor and the whole robot."""
    for site in spec.sites:
        for kind in _FRAME_SENSORS:
            name = f"{site.name}:{int(kind)}"
            spec.add_sensor(name=name, type=kind, objtype=mujoco.mjtObj.mjOBJ_SITE, objname=site.name)
    spec.add_sensor(name="com", type=_S.mjSENS_SUBTREECOM, objtype=mujoco.mjtObj.mjOBJ_BODY, objname=root_body)
    spec.add_sensor(name="com_vel", type=_S.mjSENS_SUBTREELINVEL, objtype=mujoco.mjtObj.mjOBJ_BODY, objname=root_body)
    field = mujoco.mjtConDataField
    found_force = (1 << int(field.mjCONDATA_FOUND)) | (1 << int(field.mjCONDATA_FORCE))
    netforce = 3
    for i, body in enumerate(feet):
        spec.add_sensor(name=f"foot{i}", type=_S.mjSENS_CONTACT, objtype=mujoco.mjtObj.mjOBJ_BODY, objname=body,
                        reftype=mujoco.mjtObj.mjOBJ_GEOM, refname=floor, intprm=[found_force, netforce, 1])  # fmt: skip
    # with the force too, so it is evaluated at the same stage as the feet's (the last constraint solve)
    spec.add_sensor(name="robot_contacts", type=_S.mjSENS_CONTACT, objtype=mujoco.mjtObj.mjOBJ_XBODY,
                    objname=root_body, reftype=mujoco.mjtObj.mjOBJ_GEOM, refname=floor,
                    intprm=[found_force, netforce, 1])  # fmt: skip


class _SensorIndex:
    """Columns of `sensordata` for each SimState field (needs the sensors of `add_state_sensors`)."""

    def __init__(self, model: mujoco.MjModel) -> None:
        def cols(name: str) -> np.ndarray:
            s = model.sensor(name)
            return np.arange(s.adr[0], s.adr[0] + s.dim[0])

        sites = [model.site(i).name for i in range(model.nsite)]
        k = [int(t) for t in _FRAME_SENSORS]
        self.pos = np.stack([cols(f"{s}:{k[0]}") for s in sites])
        self.quat = np.stack([cols(f"{s}:{k[1]}") for s in sites])
        self.vel = np.stack([np.r_[cols(f"{s}:{k[2]}"), cols(f"{s}:{k[3]}")] for s in sites])
        self.com, self.com_vel = cols("com"), cols("com_vel")
        self.foot_force = np.stack([cols(f"foot{i}")[1:4] for i in range(2)])
        self.foot_found = np.array([cols(f"foot{i}")[0] for i in range(2)])
        self.robot_found = int(cols("robot_contacts")[0])


class MujocoCpuBackend:
    """C MuJoCo, one MjData per environment, a thread pool over them."""

    def __init__(
        self,
        model: mujoco.MjModel,
        num_envs: int,
        decimation: int,
        torso_body: int,
        per_env_models: bool = True,
        num_threads: int = 0,
        max_speed: float = 1e3,
    ) -> None:
        self.num_envs, self.decimation, self.max_speed = num_envs, decimation, max_speed
        self.base = model
        self.models = [copy.deepcopy(model) for _ in range(num_envs)] if per_env_models else [model] * num_envs
        self.datas = [mujoco.MjData(m) for m in self.models]
        self.torso_body = torso_body
        self.index = _SensorIndex(model)
        feet = [int(model.sensor(f"foot{i}").objid[0]) for i in range(2)]
        self._contact_geoms = np.flatnonzero((model.geom_bodyid == 0) | np.isin(model.geom_bodyid, feet))
        self._nominal = {  # floor and feet: contact parameters are randomized together (MuJoCo mixes a pair's)
            "gain": model.actuator_gainprm[:, 0].copy(),
            "kd": -model.actuator_biasprm[:, 2].copy(),
            "ipos": model.body_ipos[torso_body].copy(),
            "mass": float(model.body_mass[torso_body]),
            "armature": model.dof_armature.copy(),
        }
        self._dofs = np.array([model.jnt_dofadr[model.actuator_trnid[a, 0]] for a in range(model.nu)])
        n = num_envs
        self._qpos, self._qvel = np.zeros((n, model.nq)), np.zeros((n, model.nv))
        self._sensors, self._force = np.zeros((n, model.nsensordata)), np.zeros((n, model.nu))
        self._bad = np.zeros(n, dtype=bool)
        self._invalid = np.zeros(n, dtype=bool)
        self._warnings = np.zeros(n, dtype=np.int64)
        threads = num_threads or os.cpu_count() or 1
        self._chunks = [c for c in np.array_split(np.arange(n), min(threads, n)) if len(c)]
        self._pool = ThreadPoolExecutor(len(self._chunks)) if len(self._chunks) > 1 else None
        self._ctrl = np.zeros((n, model.nu))
        # MjData's arrays are numpy views of its C buffers, which live as long as the MjData: the whole batch is
        # read with one concatenation per field into the (flat) batch array after a step, no Python per
        # environment inside the threads (np.stack costs 2-4x as much: it reshapes every view in Python first)
        self._counts = np.zeros((n, len(self.datas[0].warning.number)), dtype=self.datas[0].warning.number.dtype)
        self._views = [
            (self._qpos, [d.qpos for d in self.datas]),
            (self._qvel, [d.qvel for d in self.datas]),
            (self._sensors, [d.sensordata for d in self.datas]),
            (self._force, [d.actuator_force for d in self.datas]),
            (self._counts, [d.warning.number for d in self.datas]),
        ]
        self._state: SimState | None = None

    # ------------------------------------------------------------------------------------------ interface
    def reset(self, env_ids: np.ndarray, qpos: np.ndarray, qvel: np.ndarray) -> None:
        for row, i in enumerate(np.asarray(env_ids)):
            m, d = self.models[i], self.datas[i]
            mujoco.mj_resetData(m, d)
            d.qpos[:], d.qvel[:] = qpos[row], qvel[row]
            d.ctrl[:] = qpos[row][7:]  # hold the reset pose until the first action
            mujoco.mj_forward(m, d)
        self._read(env_ids)  # mj_resetData cleared their warning counts: their new state is not a divergence
        self._check()

    def step(self, ctrl: np.ndarray) -> None:
        self._ctrl[:] = ctrl
        if self._pool is None:
            self._work(self._chunks[0])
        else:
            list(self._pool.map(self._work, self._chunks))
        self._read()
        self._check()

    def state(self) -> SimState:
        """Assembled in numpy (the data's own library, and a fraction of torch's cost per call on one step's
        small arrays), handed over as tensors sharing its memory; once per step, reset or push."""
        if self._state is None:
            ix, sensors = self.index, self._sensors
            rots = quat_wxyz_to_matrix_numpy(np.concatenate((self._qpos[:, None, 3:7], sensors[:, ix.quat]), axis=1))
            found = sensors[:, ix.foot_found].sum(1)
            t = torch.from_numpy
            self._state = SimState(
                qpos=t(self._qpos),
                qvel=t(self._qvel),
                base_rot=t(rots[:, 0]),
                site_pos=t(sensors[:, ix.pos]),
                site_rot=t(rots[:, 1:]),
                site_vel=t(sensors[:, ix.vel]),
                com_pos=t(sensors[:, ix.com]),
                com_vel=t(sensors[:, ix.com_vel]),
                foot_force=t(np.linalg.norm(sensors[:, ix.foot_force], axis=-1)),
                actuator_force=t(self._force),
                illegal_contact=t(sensors[:, ix.robot_found] > found),
                unstable=t(self._bad | self._invalid),
            )
        return self._state

    def set_params(self, env_ids: np.ndarray, params: PhysicsParams) -> None:
        nominal = self._nominal
        for row, i in enumerate(np.asarray(env_ids)):
            m = self.models[i]
            if m is self.base:
                raise RuntimeError("physics parameters need per-environment models (per_env_models=True)")
            kp = nominal["gain"] * params.kp_scale[row]
            m.actuator_gainprm[:, 0] = kp
            m.actuator_biasprm[:, 1] = -kp
            m.actuator_biasprm[:, 2] = -nominal["kd"] * params.kd_scale[row]
            m.body_ipos[self.torso_body] = nominal["ipos"] + params.torso_com_offset[row]
            m.body_mass[self.torso_body] = max(0.1, nominal["mass"] + float(params.torso_added_mass[row]))
            m.geom_solref[self._contact_geoms] = params.contact_solref[row]
            m.geom_friction[self._contact_geoms, 0] = params.ground_friction[row]
            m.dof_frictionloss[self._dofs] = params.joint_friction[row]
            m.dof_armature[self._dofs] = nominal["armature"][self._dofs] * params.armature_scale[row]
            mujoco.mj_setConst(m, self.datas[i])

    def add_base_velocity(self, env_ids: np.ndarray, dv: np.ndarray) -> None:
        for row, i in enumerate(np.asarray(env_ids)):
            d = self.datas[i]
            d.qvel[0:3] += dv[row]
            mujoco.mj_forward(self.models[i], d)  # the next mj_step2 needs velocity terms of the pushed state
        self._read(env_ids)
        self._check()

    def close(self) -> None:
        if self._pool is not None:
            self._pool.shutdown()
            self._pool = None

    # ------------------------------------------------------------------------------------------ internals
    def _check(self) -> None:
        with np.errstate(invalid="ignore"):
            speed = np.abs(self._qvel).max(axis=1)
        self._invalid = ~(np.isfinite(self._qpos).all(axis=1) & (speed <= self.max_speed))  # NaN fails both

    def _work(self, chunk: np.ndarray) -> None:
        for i in chunk:
            m, d = self.models[i], self.datas[i]
            d.ctrl[:] = self._ctrl[i]
            # = (mj_step2, mj_step1) per physics step, bit for bit, in 3 calls instead of 2 per step: 11% less
            # time at 64 envs on 2 threads (each call from Python takes and gives back the GIL)
            mujoco.mj_step2(m, d)  # finishes the step the last mj_step1 began
            if self.decimation > 1:
                mujoco.mj_step(m, d, self.decimation - 1)
            mujoco.mj_step1(m, d)

    def _read(self, env_ids: np.ndarray | None = None) -> None:
        """Copy the batch out of the MjData (only rows `env_ids` where only those changed)."""
        self._state = None
        for out, views in self._views:
            if env_ids is None:
                np.concatenate(views, out=out.reshape(-1))
            else:
                for i in env_ids:
                    out[i] = views[i]
        count = self._counts[:, _BAD].sum(1)  # MuJoCo resets a diverging state, counts a warning
        self._bad = count > self._warnings
        self._warnings = count
