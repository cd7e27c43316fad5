"""The physics behind the environment, kept behind one small interface: reset, step, read state, set params.

Rewards, observations and the reference only ever see a :class:`SimState` of batched torch tensors, so a batched
GPU engine (mujoco-warp) can replace :class:`MujocoCpuBackend` without touching them. The CPU backend is MuJoCo's
own batched simulation (``mujoco.batch``): one persistent MjData per environment, stepped on MuJoCo's thread pool
in one call per policy step, with no Python (and no GIL) per environment; randomized parameters are the batch's
per-simulation model fields, so one model serves every environment.

Everything the task reads comes from MuJoCo sensors (sites' pose and velocity, the whole-robot COM, contact
sensors on the feet), copied out by the batch after every call. A policy step is ``decimation`` calls to
``mj_step`` and then the position and velocity stages at the new state (what ``mj_step1`` computes), which the
next step continues from instead of recomputing: positions, velocities and their sensors describe the new state;
contact forces are those of the last step's solve.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

import mujoco
import numpy as np
import torch
from mujoco.batch import Batch, SimulationError

from hybridopt.batched_spatial import quat_wxyz_to_matrix

_W = mujoco.mjtWarning
_BAD = [int(w) for w in (_W.mjWARN_BADQACC, _W.mjWARN_BADQPOS, _W.mjWARN_BADQVEL)]
_S = mujoco.mjtSensor
_FRAME_SENSORS = (_S.mjSENS_FRAMEPOS, _S.mjSENS_FRAMEQUAT, _S.mjSENS_FRAMEANGVEL, _S.mjSENS_FRAMELINVEL)


@dataclass
class SimState:
    """Batched simulator state after a step; world frame unless said otherwise (MuJoCo coordinates).

    qpos, qvel and actuator_force share memory with the backend's buffers: they hold until the next step, reset
    or push (clone to keep).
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
    unstable: torch.Tensor  # [N] bool: NaN/inf, a MuJoCo bad-state warning or error, or an absurd speed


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


@dataclass
class RawState:
    """What a backend reads out of its engine after a step, as tensors over the engine's buffers or its own
    (valid until the next step, reset or push). :func:`assemble_state` turns it into a :class:`SimState`: pure
    torch, so the env's compiled step does that inside its graph."""

    qpos: torch.Tensor  # [N, nq]
    qvel: torch.Tensor  # [N, nv]
    sensors: torch.Tensor  # [N, nsensordata], the sensors of add_state_sensors
    actuator_force: torch.Tensor  # [N, nu]
    flagged: torch.Tensor  # [N] bool: a MuJoCo bad-state warning or error in the last call


@dataclass
class SensorLayout:
    """Columns of `sensordata` for each SimState field (needs the sensors of `add_state_sensors`)."""

    pos: torch.Tensor  # [ns, 3] per site
    quat: torch.Tensor  # [ns, 4]
    vel: torch.Tensor  # [ns, 6] (angular, linear)
    com: torch.Tensor  # [3]
    com_vel: torch.Tensor  # [3]
    foot_force: torch.Tensor  # [2, 3]
    foot_found: torch.Tensor  # [2]
    robot_found: int
    max_speed: float  # |qvel| beyond this is a divergence, as NaN is

    @staticmethod
    def of(model: mujoco.MjModel, max_speed: float) -> SensorLayout:
        def cols(name: str) -> np.ndarray:
            s = model.sensor(name)
            return np.arange(s.adr[0], s.adr[0] + s.dim[0])

        sites = [model.site(i).name for i in range(model.nsite)]
        k = [int(t) for t in _FRAME_SENSORS]
        t = torch.from_numpy
        return SensorLayout(
            pos=t(np.stack([cols(f"{s}:{k[0]}") for s in sites])),
            quat=t(np.stack([cols(f"{s}:{k[1]}") for s in sites])),
            vel=t(np.stack([np.r_[cols(f"{s}:{k[2]}"), cols(f"{s}:{k[3]}")] for s in sites])),
            com=t(cols("com")),
            com_vel=t(cols("com_vel")),
            foot_force=t(np.stack([cols(f"foot{i}")[1:4] for i in range(2)])),
            foot_found=t(np.array([cols(f"foot{i}")[0] for i in range(2)])),
            robot_found=int(cols("robot_contacts")[0]),
            max_speed=max_speed,
        )


def assemble_state(raw: RawState, layout: SensorLayout) -> SimState:
    """The SimState of a raw copy: rotations from the quaternions, foot force magnitudes, illegal contacts
    (the robot touches the floor more often than its feet do), instability (NaN/inf, absurd speed, flagged)."""
    sensors, qpos, qvel = raw.sensors, raw.qpos, raw.qvel
    rots = quat_wxyz_to_matrix(torch.cat((qpos[:, None, 3:7], sensors[:, layout.quat]), dim=1))
    speed = qvel.abs().amax(dim=1)
    valid = torch.isfinite(qpos).all(dim=1) & (speed <= layout.max_speed)  # NaN fails both
    return SimState(
        qpos=qpos,
        qvel=qvel,
        base_rot=rots[:, 0],
        site_pos=sensors[:, layout.pos],
        site_rot=rots[:, 1:],
        site_vel=sensors[:, layout.vel],
        com_pos=sensors[:, layout.com],
        com_vel=sensors[:, layout.com_vel],
        foot_force=torch.linalg.vector_norm(sensors[:, layout.foot_force], dim=-1),
        actuator_force=raw.actuator_force,
        illegal_contact=sensors[:, layout.robot_found] > sensors[:, layout.foot_found].sum(1),
        unstable=raw.flagged | ~valid,
    )


class PhysicsBackend(Protocol):
    """What the env asks of a physics engine. The env never looks inside a :class:`RawState`: it hands the one
    :meth:`raw` returns to :meth:`assemble` (pure torch, traced into the env's compiled step), so sensor columns,
    dtypes and the engine's buffers stay the backend's business."""

    num_envs: int
    decimation: int

    def reset(self, env_ids: np.ndarray, qpos: np.ndarray, qvel: np.ndarray) -> None: ...

    def step(self, ctrl: np.ndarray) -> None:
        """Hold joint targets `ctrl` [N, nu] for one policy step (`decimation` physics steps)."""

    def raw(self) -> RawState: ...

    def assemble(self, raw: RawState) -> SimState:
        """The SimState of a raw read-out, in torch only (float64, on the env's device)."""

    def state(self) -> SimState: ...

    def set_params(self, env_ids: np.ndarray, params: PhysicsParams) -> None: ...

    def add_base_velocity(self, env_ids: np.ndarray, dv: np.ndarray) -> None: ...

    def close(self) -> None: ...


BACKENDS = ("cpu", "warp")


def make_backend(
    kind: str,
    model: mujoco.MjModel,
    num_envs: int,
    decimation: int,
    torso_body: int,
    randomized: bool = True,
    num_threads: int = 0,
    max_speed: float = 1e3,
    device: str = "cpu",
) -> PhysicsBackend:
    """The backend `kind` names: "cpu" (C MuJoCo's batch, `num_threads`) or "warp" (mujoco-warp on warp's
    `device`, an optional extra imported only here, so the CPU path never needs it)."""
    if kind == "cpu":
        return MujocoCpuBackend(model, num_envs, decimation, torso_body, randomized, num_threads, max_speed)
    if kind == "warp":
        from rl_consumer.warp_backend import MujocoWarpBackend

        return MujocoWarpBackend(model, num_envs, decimation, torso_body, randomized, max_speed, device)
    raise ValueError(f"backend must be one of {', '.join(BACKENDS)}, not {kind!r}")


class ParamTargets:
    """Where :class:`PhysicsParams` go in a model's fields, and the nominal values they scale: shared by the
    backends so that one draw means the same physics in each (floor and feet take the contact parameters together,
    since MuJoCo mixes a pair's)."""

    def __init__(self, model: mujoco.MjModel, torso_body: int) -> None:
        self.torso_body = torso_body
        feet = [int(model.sensor(f"foot{i}").objid[0]) for i in range(2)]
        self.contact_geoms = np.flatnonzero((model.geom_bodyid == 0) | np.isin(model.geom_bodyid, feet))
        self.dofs = np.array([model.jnt_dofadr[model.actuator_trnid[a, 0]] for a in range(model.nu)])
        self.gain = model.actuator_gainprm[:, 0].copy()
        self.kd = -model.actuator_biasprm[:, 2].copy()
        self.ipos = model.body_ipos[torso_body].copy()
        self.mass = float(model.body_mass[torso_body])
        self.armature = model.dof_armature[self.dofs].copy()

    def values(self, params: PhysicsParams) -> dict[str, np.ndarray]:
        """The new values of the randomized entries, rows aligned with `params`' (float64)."""
        kp = self.gain * params.kp_scale
        return {
            "kp": kp,
            "bias_kp": -kp,
            "bias_kd": -self.kd * params.kd_scale,
            "ipos": self.ipos + params.torso_com_offset,
            "mass": np.maximum(0.1, self.mass + params.torso_added_mass),
            "solref": np.broadcast_to(params.contact_solref[:, None], (len(kp), len(self.contact_geoms), 2)),
            "friction": np.broadcast_to(params.ground_friction[:, None], (len(kp), len(self.contact_geoms))),
            "frictionloss": params.joint_friction,
            "armature": self.armature * params.armature_scale,
        }

    def write(self, fields: dict, ids, params: PhysicsParams, convert=lambda a: a) -> None:
        """Write `params` into rows `ids` of the per-environment model `fields` (numpy arrays or torch tensors:
        `convert` turns a numpy value into what the field takes)."""
        v = {k: convert(np.ascontiguousarray(a)) for k, a in self.values(params).items()}
        rows = ids[:, None]
        geoms, dofs = convert(self.contact_geoms)[None], convert(self.dofs)[None]
        fields["actuator_gainprm"][ids, :, 0] = v["kp"]
        fields["actuator_biasprm"][ids, :, 1] = v["bias_kp"]
        fields["actuator_biasprm"][ids, :, 2] = v["bias_kd"]
        fields["body_ipos"][ids, self.torso_body] = v["ipos"]
        fields["body_mass"][ids, self.torso_body] = v["mass"]
        fields["geom_solref"][rows, geoms] = v["solref"]
        fields["geom_friction"][rows, geoms, 0] = v["friction"]
        fields["dof_frictionloss"][rows, dofs] = v["frictionloss"]
        fields["dof_armature"][rows, dofs] = v["armature"]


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


class MujocoCpuBackend:
    """C MuJoCo's batched simulation (``mujoco.batch.Batch``, persistent: one MjData per environment)."""

    # the model fields physics randomization writes: per-environment values in the batch when randomized
    RANDOMIZED_FIELDS = (
        "actuator_gainprm",
        "actuator_biasprm",
        "body_ipos",
        "body_mass",
        "geom_solref",
        "geom_friction",
        "dof_frictionloss",
        "dof_armature",
    )

    def __init__(
        self,
        model: mujoco.MjModel,
        num_envs: int,
        decimation: int,
        torso_body: int,
        randomized: bool = True,
        num_threads: int = 0,
        max_speed: float = 1e3,
    ) -> None:
        self.num_envs, self.decimation = num_envs, decimation
        self.batch = Batch(model, num_envs, nthread=num_threads, persistent=True)
        self.randomized = randomized
        self.params = {name: self.batch.expand(name) for name in self.RANDOMIZED_FIELDS} if randomized else {}
        self.layout = SensorLayout.of(model, max_speed)
        self.targets = ParamTargets(model, torso_body)
        b = self.batch
        # state fields are live views of the batch's state rows (a write is the state of the next call), outputs
        # are refreshed by every call on a simulation: bound once, read in place
        self._qpos_rows, self._qvel_rows, self._ctrl_rows = b.bind("qpos"), b.bind("qvel"), b.bind("ctrl")
        self._sensor_rows, self._force_rows = b.bind("sensordata"), b.bind("actuator_force")
        n = num_envs
        self._sensors, self._force = np.zeros((n, model.nsensordata)), np.zeros((n, model.nu))
        self._flagged = np.zeros(n, dtype=bool)
        self._failed = np.zeros(n, dtype=bool)
        self._warnings = np.zeros(n, dtype=np.int64)
        # positions and velocities are read from the batch's state rows themselves (no copy per step); its output
        # rows are read-only (torch has no read-only tensors), so sensors and forces are copied out
        t = torch.from_numpy
        self._raw = RawState(t(self._qpos_rows), t(self._qvel_rows), t(self._sensors), t(self._force), t(self._flagged))
        self._state: SimState | None = None

    # ------------------------------------------------------------------------------------------ interface
    def reset(self, env_ids: np.ndarray, qpos: np.ndarray, qvel: np.ndarray) -> None:
        ids = np.asarray(env_ids, dtype=np.int64)
        if not len(ids):
            return
        self.batch.reset(ids, stage=mujoco.mjtStage.mjSTAGE_NONE)  # defaults: no warmstart, no warnings
        self._qpos_rows[ids], self._qvel_rows[ids] = qpos, qvel
        self._ctrl_rows[ids] = np.asarray(qpos)[:, 7:]  # hold the reset pose until the first action
        self._failed[ids] = False
        self._call(self.batch.forward, ids, mujoco.mjtStage.mjSTAGE_ACC)
        self._read(ids)  # the reset cleared their warning counts: their new state is not a divergence

    def step(self, ctrl: np.ndarray) -> None:
        self._ctrl_rows[:] = ctrl
        self._call(self.batch.step, None, mujoco.mjtStage.mjSTAGE_VEL, nstep=self.decimation)
        self._read()

    def raw(self) -> RawState:
        return self._raw

    def assemble(self, raw: RawState) -> SimState:
        return assemble_state(raw, self.layout)

    def state(self) -> SimState:
        """:meth:`assemble` of :meth:`raw`, once per step, reset or push."""
        if self._state is None:
            self._state = self.assemble(self._raw)
        return self._state

    def set_params(self, env_ids: np.ndarray, params: PhysicsParams) -> None:
        if not self.randomized:
            raise RuntimeError("physics parameters need a randomized backend (randomized=True)")
        ids = np.asarray(env_ids, dtype=np.int64)
        if not len(ids):
            return
        self.targets.write(self.params, ids, params)
        self.batch.set_const(ids)  # mass, armature and gains enter the model's derived constants

    def add_base_velocity(self, env_ids: np.ndarray, dv: np.ndarray) -> None:
        ids = np.asarray(env_ids, dtype=np.int64)
        if not len(ids):
            return
        self._qvel_rows[ids, 0:3] += dv
        # kinematic sensors of the pushed state (contact sensors and actuator forces stay the last solve's)
        self._call(self.batch.forward, ids, mujoco.mjtStage.mjSTAGE_VEL)
        self._read(ids)

    def get_data(self, env: int) -> mujoco.MjData:
        """A copy of environment `env`'s whole MjData (to render it, or to check it with plain MuJoCo)."""
        return self.batch.get_data(env)

    def get_model(self, env: int) -> mujoco.MjModel:
        """A copy of the model environment `env` runs on, its randomized parameters included."""
        return self.batch.get_model(env)

    def close(self) -> None:
        """Nothing to release: the batch's threads end with it (kept for the PhysicsBackend interface)."""

    # ------------------------------------------------------------------------------------------ internals
    def _call(self, method, ids: np.ndarray | None, stage: mujoco.mjtStage, **kwargs) -> None:
        """Run a batch call; simulations in which MuJoCo raised keep their state and are marked unstable (the
        env resets them) instead of ending training."""
        try:
            method(ids, stage=stage, **kwargs)
        except SimulationError as err:
            self._failed[err.ids] = True

    def _read(self, env_ids: np.ndarray | None = None) -> None:
        """After a call (on simulations `env_ids`, None for all): copy out their sensors and forces (positions and
        velocities are views, already current) and find which diverged."""
        self._state = None
        rows = slice(None) if env_ids is None else env_ids
        self._sensors[rows], self._force[rows] = self._sensor_rows[rows], self._force_rows[rows]
        count = self.batch.warning[:, _BAD, 1].sum(1)  # MuJoCo resets a diverging state, counts a warning
        self._flagged[:] = (count > self._warnings) | self._failed
        self._warnings = count
        if env_ids is None:  # a step's read reports them; a reset or push in between keeps them for it
            self._failed[:] = False
