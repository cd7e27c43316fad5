"""Recorded rollouts: every physics step of an evaluation, saved so that anyone can recompute what it claims.

``record`` runs a policy in an env of parallel episodes and keeps the state after every physics step (the
backend's policy step is split into its ``decimation`` single steps, which MuJoCo computes bit for bit as one
call). ``episode_metrics`` then derives, from the recording alone and the MuJoCo model, what a skeptic would check:
how long each episode stayed up, its forward speed, how often both feet were at least 1 cm off the ground,
whether the base moved ballistically then (the COM's acceleration equal to gravity, to what MuJoCo's implicitfast
integrator gives in free fall), and how far its heading drifted.

The file (``save``) is a numpy ``.npz``: ``dt`` (the physics step), ``joint_names`` [29] str (qpos order),
``qpos`` [episodes, samples, 36] (world position, quaternion w x y z, joints), ``qvel`` [episodes, samples, 35]
(world linear velocity, local angular velocity, joints), ``command`` [episodes, samples, 3] (v_x, v_y, ω_z) and
``alive`` [episodes, samples] bool, False from the sample where the episode ended. Sample 0 is the initial state.
Beside them: ``mean_V`` [episodes] (the printed mean CLF value), ``body_mass`` [episodes, bodies] and
``body_ipos`` [episodes, bodies, 3] (each episode's own, randomized, masses and mass positions: the COM they give is
the one judged ballistic; empty when not recorded), and ``provenance``, a JSON string: the checkpoint, the library
and its sha256, the physics (nominal or randomized), the pushes and the seed.
"""

from __future__ import annotations

import copy
import json
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import mujoco
import numpy as np
import torch

from rl_consumer.env import G1RunEnv

GRAVITY = 9.81
FLIGHT_CLEARANCE = 0.01  # m: both feet at least this high for a sample to count as flight
# what the columns of format_episodes mean (play.py's quick table, evaluate.format_results, measures its own way)
EPISODE_LEGEND = (
    "|Δv_x|: |episode-mean v_x - v_cmd| (a bias); flight: share of samples with both feet >= "
    f"{FLIGHT_CLEARANCE * 100:g} cm up; ballist: RMS |a_com - g| in flight [m/s²]; mean V: the CLF"
)


@dataclass
class Rollout:
    dt: float
    joint_names: list[str]
    qpos: np.ndarray
    qvel: np.ndarray
    command: np.ndarray
    alive: np.ndarray
    mean_V: np.ndarray  # [episodes] mean CLF value over the policy steps alive (the env's measure, as printed)
    # [episodes, bodies] and [episodes, bodies, 3]: each episode's body masses and their COMs in the body frames
    # (randomized physics changes the torso's), with the robot's MJCF the model the episode's COM is of
    body_mass: np.ndarray | None = None
    body_ipos: np.ndarray | None = None
    # what the rollout is of (checkpoint, library and its sha256, physics, pushes, seed): strings, to cite
    provenance: dict[str, str] = field(default_factory=dict)

    def save(self, path: str | Path) -> Path:
        path = Path(path)
        if path.suffix != ".npz":
            raise ValueError(f"{path}: a rollout is written as .npz")
        path.parent.mkdir(parents=True, exist_ok=True)
        n = self.qpos.shape[0]
        masses = self.body_mass if self.body_mass is not None else np.zeros((n, 0))
        ipos = self.body_ipos if self.body_ipos is not None else np.zeros((n, 0, 3))
        np.savez_compressed(path, dt=np.float64(self.dt), joint_names=np.array(self.joint_names, dtype=str),
                            qpos=self.qpos, qvel=self.qvel, command=self.command, alive=self.alive,
                            mean_V=self.mean_V, body_mass=masses, body_ipos=ipos,
                            provenance=np.array(json.dumps(self.provenance, sort_keys=True)))  # fmt: skip
        return path


def load(path: str | Path) -> Rollout:
    """A saved rollout (``allow_pickle=False``: the file holds arrays, never objects)."""
    with np.load(path, allow_pickle=False) as f:
        alive = f["alive"]
        mean_V = f["mean_V"] if "mean_V" in f.files else np.full(alive.shape[0], np.nan)
        masses = f["body_mass"] if "body_mass" in f.files and f["body_mass"].size else None
        ipos = f["body_ipos"] if "body_ipos" in f.files and f["body_ipos"].size else None
        provenance = json.loads(str(f["provenance"])) if "provenance" in f.files else {}
        return Rollout(float(f["dt"]), [str(n) for n in f["joint_names"]], f["qpos"], f["qvel"], f["command"],
                       alive, mean_V, masses, ipos, provenance)  # fmt: skip


def record(env: G1RunEnv, policy: Callable, seconds: float) -> Rollout:
    """Run ``policy`` (observations → actions) for ``seconds``; env i is episode i, each counted until it ends."""
    backend, n = env.backend, env.num_envs
    steps, decimation = round(seconds / env.dt), backend.decimation
    qpos, qvel, command = [], [], []
    living = np.ones(n, bool)
    alive: list[np.ndarray] = []

    def sample() -> None:
        raw = backend.raw()
        qpos.append(raw.qpos.numpy().copy())
        qvel.append(raw.qvel.numpy().copy())
        command.append(env.commands.as_tensor().numpy()[:, :3].astype(np.float64).copy())
        alive.append(living.copy())

    sample()
    step = backend.step

    def physics_steps(ctrl: np.ndarray) -> None:  # one sample per physics step, before any reset of the step
        for _ in range(decimation):
            step(ctrl)
            sample()

    backend.step, backend.decimation = physics_steps, 1
    V_sum, V_count = np.zeros(n), np.zeros(n)
    obs = env.get_observations()
    try:
        with torch.inference_mode():
            for _ in range(steps):
                obs, _, dones, _ = env.step(policy(obs))
                ended = dones.numpy().astype(bool) & living
                alive[-1] &= ~ended  # the step's last sample is where the episode ended
                living &= ~ended
                V_sum += np.where(living, env.tracking.V.numpy(), 0.0)
                V_count += living
    finally:
        backend.step, backend.decimation = step, decimation
    return Rollout(
        dt=float(env.cfg.sim.physics_dt),
        joint_names=list(env.task.joint_names),
        qpos=np.stack(qpos, axis=1),
        qvel=np.stack(qvel, axis=1),
        command=np.stack(command, axis=1),
        alive=np.stack(alive, axis=1),
        mean_V=V_sum / np.maximum(V_count, 1),
    )


@dataclass
class EpisodeMetrics:
    command_vx: float
    vx: float  # m/s, mean forward speed in the base heading frame while alive
    survival_s: float
    flight_share: float  # share of alive samples with both feet >= FLIGHT_CLEARANCE above the ground
    ballistic_error: float  # m/s², RMS of |a_com - g| over flight samples (0 for a free fall); nan without flight
    mean_V: float
    yaw_drift: float  # rad, heading at the end minus at the start (unwrapped): the command asks for none


def episode_metrics(rollout: Rollout, model: mujoco.MjModel, foot_bodies: tuple[int, int]) -> list[EpisodeMetrics]:
    """What the rollout shows, episode by episode, from its arrays and the model alone (see the module text); the
    COM from each episode's own body masses and their positions where the rollout holds them (randomized physics)."""
    model = copy.copy(model)  # its masses are set per episode below
    nominal_mass, nominal_ipos = model.body_mass.copy(), model.body_ipos.copy()
    data = mujoco.MjData(model)
    feet = [np.flatnonzero(model.geom_bodyid == b) for b in foot_bodies]
    out = []
    for e in range(rollout.qpos.shape[0]):
        model.body_mass[:] = rollout.body_mass[e] if rollout.body_mass is not None else nominal_mass
        model.body_ipos[:] = rollout.body_ipos[e] if rollout.body_ipos is not None else nominal_ipos
        mujoco.mj_setConst(model, data)  # the subtree masses the COM divides by follow the body masses
        alive = rollout.alive[e]
        last = int(np.flatnonzero(alive)[-1]) if alive.any() else 0
        heights = np.zeros((last + 1, 2))
        com = np.zeros((last + 1, 3))
        for s in range(last + 1):
            data.qpos[:] = rollout.qpos[e, s]
            mujoco.mj_kinematics(model, data)
            mujoco.mj_comPos(model, data)
            com[s] = data.subtree_com[0]
            for f, geoms in enumerate(feet):
                heights[s, f] = np.min(data.geom_xpos[geoms, 2] - model.geom_size[geoms, 0])
        flight = np.all(heights >= FLIGHT_CLEARANCE, axis=1)
        q = rollout.qpos[e, : last + 1]
        w, x, y, z = q[:, 3], q[:, 4], q[:, 5], q[:, 6]
        yaw = np.unwrap(np.arctan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z)))
        v = rollout.qvel[e, : last + 1]
        vx = np.cos(yaw) * v[:, 0] + np.sin(yaw) * v[:, 1]
        dt = rollout.dt
        acc = (com[2:] - 2 * com[1:-1] + com[:-2]) / dt**2  # central differences of the recorded COM
        inner = flight[1:-1] & flight[2:] & flight[:-2]
        error = np.linalg.norm(acc[inner] - np.array([0.0, 0.0, -GRAVITY]), axis=1)
        out.append(
            EpisodeMetrics(
                command_vx=float(rollout.command[e, 0, 0]),
                vx=float(vx.mean()),
                survival_s=(int(np.argmin(alive)) if not alive.all() else len(alive) - 1) * dt,
                flight_share=float(flight.mean()),
                ballistic_error=float(np.sqrt(np.mean(error**2))) if error.size else float("nan"),
                mean_V=float(rollout.mean_V[e]),
                yaw_drift=float(yaw[-1] - yaw[0]),
            )
        )
    return out


def format_episodes(metrics: list[EpisodeMetrics], seconds: float) -> str:
    """One row per episode, then one summary line per commanded speed."""
    head = f"{'ep':>3} {'v_cmd':>6} {'v_x':>6} {'|Δv_x|':>6} {'t_up [s]':>8} {'flight':>6} {'ballist':>8} {'mean V':>7}"
    head += f" {'Δyaw':>6}"
    lines = [head]
    for i, m in enumerate(metrics):
        lines.append(f"{i:3d} {m.command_vx:6.2f} {m.vx:6.2f} {abs(m.vx - m.command_vx):6.3f} {m.survival_s:8.2f} "
                     f"{m.flight_share:6.3f} {m.ballistic_error:8.3f} {m.mean_V:7.2f} {m.yaw_drift:6.2f}")  # fmt: skip
    for v in sorted({m.command_vx for m in metrics}):
        rows = [m for m in metrics if m.command_vx == v]
        full = sum(m.survival_s >= seconds - 1e-6 for m in rows)
        error = np.mean([abs(m.vx - v) for m in rows])
        flight = np.mean([m.flight_share for m in rows])
        lines.append(f"v_cmd {v:.2f}: {full}/{len(rows)} episodes last {seconds:g} s, mean |Δv_x| {error:.3f} m/s, "
                     f"flight {flight:.3f}")  # fmt: skip
    lines.append(EPISODE_LEGEND)
    return "\n".join(lines)
