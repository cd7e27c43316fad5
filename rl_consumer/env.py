"""The G1 running environment: rsl-rl 5.x ``VecEnv`` over a batched physics backend.

One policy step: joint targets (default pose + scale · action) held for `decimation` physics steps, then the
gait clock advances, the reference is evaluated, the stance frame is re-latched at each step start (the stance
foot's position and heading, like the optimizer's reference point), the outputs are measured, and the CLF
rewards and observations are computed. Falls, time-outs and unstable physics end an episode; ended environments
are reset inside `step` (rsl-rl's contract), and unstable physics is counted in the logs, never raised.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch
from rsl_rl.env import VecEnv
from tensordict import TensorDict

from rl_consumer import g1
from rl_consumer import observations as obs_terms
from rl_consumer.backend import MujocoCpuBackend, PhysicsBackend, SimState
from rl_consumer.clf import build_clf, clf_value_blocks, errors
from rl_consumer.commands import Commands, resample, straight_running
from rl_consumer.config import EnvConfig
from rl_consumer.outputs import OutputLayout, measure
from rl_consumer.randomization import next_push_time, push_velocity, sample_params
from rl_consumer.reference import Reference, TorchGaitLibrary
from rl_consumer.resets import initial_states
from rl_consumer.rewards import RewardInputs, finite_difference, reward_terms
from rl_consumer.spatial import yaw_rotation
from rl_consumer.task import Task, load_task

F64 = torch.float64


@dataclass
class Tracking:
    """The reference and the measured outputs of every env at one instant: what rewards and observations share."""

    ref: Reference
    y: torch.Tensor  # [N, n_out] measured outputs
    ydot: torch.Tensor
    V: torch.Tensor  # [N] CLF value
    frame: torch.Tensor  # [N, 3, 3] Rz(heading): world row vectors @ frame = stance-frame components

    def assign(self, ids: torch.Tensor, other: Tracking) -> None:
        self.ref.assign(ids, other.ref)
        self.y[ids], self.ydot[ids], self.V[ids], self.frame[ids] = other.y, other.ydot, other.V, other.frame


class G1RunEnv(VecEnv):
    """Batched G1 running with CLF rewards from a gait library; see the module text for one step."""

    def __init__(self, cfg: EnvConfig, task: Task | None = None, backend: PhysicsBackend | None = None) -> None:
        self.cfg = cfg
        self.device = cfg.device
        self.task = task or load_task(cfg.library, cfg.robot_file, cfg.sim.body_collision)
        if self.task.body_collision != cfg.sim.body_collision:
            raise ValueError(
                f"the task's model has {self.task.body_collision} body collision, the config asks for "
                f"{cfg.sim.body_collision}: load the task with load_task(..., body_collision=...)"
            )
        t = self.task
        self.num_envs = cfg.num_envs
        self.num_actions = t.num_actions
        self.dt = cfg.sim.policy_dt
        self.max_episode_length = round(cfg.sim.episode_length_s / self.dt)
        if abs(t.model.opt.timestep - cfg.sim.physics_dt) > 1e-12:
            t.model.opt.timestep = cfg.sim.physics_dt
        self.backend = backend or MujocoCpuBackend(
            t.model,
            cfg.num_envs,
            cfg.sim.decimation,
            t.model.body(g1.TORSO_BODY).id,
            randomized=cfg.randomization.enabled,
            num_threads=cfg.sim.num_threads,
            max_speed=cfg.terminations.max_speed,
        )
        self.layout = OutputLayout.build(t)
        self.foot_sites = torch.tensor(t.foot_sites)
        flight = [not d.contacts for d in t.problem.system.domains]
        self.reference = TorchGaitLibrary(
            t.library, flight, self.layout, t.standing_outputs, interpolate=cfg.commands.interpolate
        )
        names, kinds = self.layout.names, self.layout.kinds
        self.clf = build_clf(names, kinds, cfg.rewards.clf)
        self.gen = torch.Generator().manual_seed(cfg.seed)
        self.rng = np.random.default_rng(cfg.seed)
        n, nu = self.num_envs, self.num_actions
        robot = t.robot
        iq = [int(robot.model.idx_qs[robot.model.getJointId(j)]) for j in robot.joint_names]
        self.joint_lower = torch.tensor(robot.q_lower[iq], dtype=F64)
        self.joint_upper = torch.tensor(robot.q_upper[iq], dtype=F64)
        self.tau_limit = torch.tensor(robot.effort_limit, dtype=F64)
        self.default_joints = torch.tensor(t.default_joint_pos, dtype=F64)
        self.action_scale = torch.tensor(t.action_scale, dtype=F64)
        self.kp = torch.tensor(t.gains.kp, dtype=F64).repeat(n, 1)
        self.kd = torch.tensor(t.gains.kd, dtype=F64).repeat(n, 1)
        self.commands = Commands.zeros(n)
        self.episode_length_buf = torch.zeros(n, dtype=torch.long)
        self.phase = torch.zeros(n, dtype=F64)
        self.p_ref = torch.zeros(n, 3, dtype=F64)
        self.heading = torch.zeros(n, dtype=F64)
        self.was_standing = torch.zeros(n, dtype=torch.bool)
        self.action = torch.zeros(n, nu, dtype=F64)
        self.prev_action = torch.zeros(n, nu, dtype=F64)
        self.V_prev = torch.zeros(n, dtype=F64)
        self.push_time = next_push_time(cfg.randomization, n, self.rng)
        self.unstable_total = 0
        self.obs_layout: dict[str, list[tuple[str, int]]] | None = None
        latch = self._reset_envs(torch.arange(n))
        state = self.backend.state()
        self.tracking = self._track(state, latch)
        self._obs = self._observe(state)
        self.V_prev = self.tracking.V

    # ------------------------------------------------------------------------------------------ VecEnv
    def get_observations(self) -> TensorDict:
        return self._obs

    def reset(self) -> tuple[TensorDict, dict]:
        latch = self._reset_envs(torch.arange(self.num_envs))
        state = self.backend.state()
        self.tracking = self._track(state, latch)
        self._obs = self._observe(state)
        self.V_prev = self.tracking.V
        return self._obs, {}

    def step(self, actions: torch.Tensor) -> tuple[TensorDict, torch.Tensor, torch.Tensor, dict]:
        self._push()
        self.action = actions.detach().to("cpu", F64)
        targets = self.default_joints + self.action_scale * self.action
        self.backend.step(targets.numpy())
        state = self.backend.state()
        self.episode_length_buf += 1
        if self._update_commands(state):  # new speeds: new gaits to follow
            self.selection = self.reference.select(self.commands.vx)
        latch = self._advance_clock()
        self.tracking = self._track(state, latch)
        reward, log = self._rewards(state, targets)
        fall = state.qpos[:, 2] < self.cfg.terminations.min_base_height
        if self.cfg.terminations.illegal_contact:
            fall |= state.illegal_contact
        unstable = state.unstable.clone()
        time_out = self.episode_length_buf >= self.max_episode_length
        dones = fall | unstable | time_out
        self.unstable_total += int(unstable.sum())
        log |= {
            "Termination/fall": fall.float().mean(),
            "Termination/time_out": time_out.float().mean(),
            "Termination/unstable": unstable.float().sum(),
            "Termination/unstable_total": torch.tensor(float(self.unstable_total)),
        }
        ids = torch.nonzero(dones).squeeze(1)
        if len(ids):  # new episodes: their reference and outputs are those of the reset state, V̇ restarts
            latch = self._reset_envs(ids)
            state = self.backend.state()
            self.tracking.assign(ids, self._track(state.rows(ids), latch[ids], ids))
        self.V_prev = self.tracking.V
        obs = self._observe(state)
        self.prev_action = self.action.clone()
        self._obs = obs
        reward = torch.nan_to_num(reward, nan=0.0, posinf=0.0, neginf=0.0)
        extras = {"time_outs": time_out & ~(fall | unstable), "log": log}
        return obs, reward.to(torch.float32), dones.to(torch.long), extras

    def close(self) -> None:
        close = getattr(self.backend, "close", None)
        if close is not None:
            close()

    # ------------------------------------------------------------------------------------------ internals
    def _update_commands(self, state: SimState) -> bool:
        """Count the commands down, resample those due, steer the straight runners; True if any was resampled."""
        cmd, cfg = self.commands, self.cfg.commands
        cmd.time_left -= self.dt
        due = torch.nonzero(cmd.time_left <= 0).squeeze(1)
        resample(cmd, cfg, due, self.gen, new_episode=False)
        steer = cmd.straight & ~cmd.standing
        if steer.any():
            pos, vel = state.qpos[:, :2], state.qvel[:, :2]
            c, s = torch.cos(cmd.line_yaw), torch.sin(cmd.line_yaw)
            lateral = -s * pos[:, 0] + c * (pos[:, 1] - cmd.line_y)
            lateral_rate = -s * vel[:, 0] + c * vel[:, 1]
            R = state.base_rot
            yaw = torch.atan2(R[:, 1, 0], R[:, 0, 0])
            yaw_rate = (R[:, 2] * state.qvel[:, 3:6]).sum(1)  # world z of the base-frame angular velocity
            vy, wz = straight_running(self.cfg.straight, cfg, lateral, lateral_rate, yaw - cmd.line_yaw, yaw_rate)
            cmd.vy = torch.where(steer, vy, cmd.vy)
            cmd.wz = torch.where(steer, wz, cmd.wz)
        return len(due) > 0

    def _advance_clock(self) -> torch.Tensor:
        """Advance every running env's gait phase by Δt / (2 step duration); standing envs hold theirs. Returns
        which envs start a new step (or switch between standing and running) and must re-latch the stance frame."""
        standing = self.commands.standing
        new = torch.remainder(self.phase + self.dt / (2 * self.selection.step_duration), 1.0)
        new = torch.where(standing, torch.zeros_like(new), new)
        latch = (torch.floor(2 * new) != torch.floor(2 * self.phase)) | (standing != self.was_standing)
        self.phase, self.was_standing = new, standing.clone()
        return latch

    def _track(self, state: SimState, latch: torch.Tensor, ids: torch.Tensor | None = None) -> Tracking:
        """Reference, measured outputs and V of every env (or of rows `ids`, `state` holding just those rows);
        envs flagged in `latch` first take their new stance frame."""
        c = self.commands
        every = slice(None) if ids is None else ids
        sel = self.selection if ids is None else self.selection.rows(ids)
        ref = self.reference.evaluate(sel, self.phase[every], c.standing[every], c.vy[every], c.wz[every])
        rows = torch.nonzero(latch).squeeze(1)
        if len(rows):
            target = rows if ids is None else ids[rows]
            sites = torch.where(ref.right[rows], self.task.foot_sites[1], self.task.foot_sites[0])
            self.p_ref[target] = state.site_pos[rows, sites]
            R = state.site_rot[rows, sites]
            offset = ref.y[rows, self.layout.stance_yaw] if self.layout.stance_yaw >= 0 else 0.0
            self.heading[target] = torch.atan2(R[:, 1, 0], R[:, 0, 0]) - offset
        heading = self.heading[every]
        frame = yaw_rotation(heading)
        y, yd = measure(self.layout, state, ref.right, self.p_ref[every], heading, frame)
        e, e_dot = errors(ref.y, ref.ydot, y, yd, self.layout.is_angle)
        return Tracking(ref, y, yd, clf_value_blocks(e, e_dot, self.clf.blocks), frame)

    def _observe(self, state: SimState) -> TensorDict:
        tr, R = self.tracking, state.base_rot
        feet = state.site_vel[:, self.foot_sites].unflatten(-1, (2, 3))  # [N, foot, (angular, linear), 3]
        feet = (feet @ tr.frame[:, None])[:, :, [1, 0]].flatten(2)  # stance frame, (lin, ang)
        right = tr.ref.right[:, None]
        x = obs_terms.ObsInputs(
            ang_vel_b=state.qvel[:, 3:6],
            gravity_b=-R[:, 2, :],
            lin_vel_b=(R.transpose(1, 2) @ state.qvel[:, 0:3, None]).squeeze(2),
            command=self.commands.as_tensor(),
            joint_pos=state.qpos[:, 7:] - self.default_joints,
            joint_vel=state.qvel[:, 6:],
            prev_action=self.action,
            phase=self.phase,
            stance_vel=torch.where(right, feet[:, 1], feet[:, 0]),
            swing_vel=torch.where(right, feet[:, 0], feet[:, 1]),
            y_ref=tr.ref.y,
            ydot_ref=tr.ref.ydot,
            y=tr.y,
            ydot=tr.ydot,
            contacts=(state.foot_force > self.cfg.observations.contact_threshold).to(F64),
        )
        actor = obs_terms.actor_terms(x)
        critic = obs_terms.critic_terms(x, actor)
        if self.obs_layout is None:
            self.obs_layout = {"policy": obs_terms.layout(actor), "critic": obs_terms.layout(critic)}
            self._noise = obs_terms.noise_scale(self.obs_layout["policy"], self.cfg.observations)
        clean = obs_terms.concat(critic)
        policy = clean[:, : self._noise.shape[0]]  # the actor's terms lead the critic's
        if self.cfg.observations.noise:
            policy = obs_terms.add_noise(policy, self._noise, self.gen)
        return TensorDict({"policy": policy, "critic": clean}, batch_size=[self.num_envs])

    def _rewards(self, state: SimState, targets: torch.Tensor) -> tuple[torch.Tensor, dict]:
        ref, V = self.tracking.ref, self.tracking.V
        V_dot = finite_difference(V, self.V_prev, self.dt)
        stance_site = torch.where(ref.right, self.task.foot_sites[1], self.task.foot_sites[0])
        rows = torch.arange(self.num_envs)
        q, qd = state.qpos[:, 7:], state.qvel[:, 6:]
        inputs = RewardInputs(
            V=V,
            V_dot=V_dot,
            in_flight=ref.in_flight,
            stance_pos=state.site_pos[rows, stance_site],
            stance_pos0=self.p_ref,
            stance_twist=state.site_vel[rows, stance_site],
            foot_force=state.foot_force,
            tau=state.actuator_force,
            tau_demand=self.kp * (targets - q) - self.kd * qd,
            tau_limit=self.tau_limit,
            action=self.action,
            prev_action=self.prev_action,
            joint_pos=q,
            joint_lower=self.joint_lower,
            joint_upper=self.joint_upper,
        )
        clf = self.clf
        terms = reward_terms(self.cfg.rewards, clf.sigma_v, clf.sigma_vdot, clf.decay_rate, inputs)
        stacked = torch.stack(list(terms.values())) * self.dt  # [terms, N]
        reward = stacked.sum(dim=0)
        means = stacked.mean(dim=1)
        running = ~self.commands.standing
        vx = (state.base_rot[:, :, 0] * state.qvel[:, 0:3]).sum(1)  # forward speed in the base frame
        log: dict = {f"Reward/{k}": mean for k, mean in zip(terms, means.unbind(), strict=True)}
        log["Metrics/V"] = V.mean()
        log["Metrics/clf_decay_violation"] = ((V_dot + clf.decay_rate * V) > 0).float().mean()
        log["Metrics/reference_flight"] = ref.in_flight.float().mean()
        if running.any():
            log["Metrics/vx_error"] = (vx - self.commands.vx)[running].abs().mean()
        return reward, log

    def _reset_envs(self, ids: torch.Tensor) -> torch.Tensor:
        """Start new episodes in envs `ids`; returns the envs whose stance frame the next observation latches
        (those not started on a stored reference state, which brings its own reference point)."""
        cfg, n = self.cfg, len(ids)
        ids_np = ids.numpy()
        resample(self.commands, cfg.commands, ids, self.gen, new_episode=True)
        self.selection = self.reference.select(self.commands.vx)
        if cfg.randomization.enabled:
            params = sample_params(cfg.randomization, n, self.num_actions, self.rng)
            self.backend.set_params(ids_np, params)
            self.kp[ids] = torch.tensor(self.task.gains.kp * params.kp_scale)
            self.kd[ids] = torch.tensor(self.task.gains.kd * params.kd_scale)
        init = initial_states(self.task, self.reference, self.commands, ids, cfg.init, self.rng)
        self.backend.reset(ids_np, init.qpos, init.qvel)
        self.phase[ids] = torch.from_numpy(init.phase)
        self.episode_length_buf[ids] = 0
        self.action[ids] = 0.0
        self.prev_action[ids] = 0.0
        self.was_standing[ids] = self.commands.standing[ids]
        yaw = torch.from_numpy(init.yaw)
        self.commands.line_yaw[ids] = yaw
        self.commands.line_y[ids] = torch.from_numpy(init.qpos[:, 1])
        has = torch.from_numpy(init.has_p_ref)
        self.p_ref[ids[has]] = torch.from_numpy(init.p_ref[init.has_p_ref])
        self.heading[ids[has]] = 0.0
        latch = torch.zeros(self.num_envs, dtype=torch.bool)
        latch[ids[~has]] = True
        return latch

    def _push(self) -> None:
        if not self.cfg.randomization.enabled:
            return
        self.push_time -= self.dt
        due = np.flatnonzero(self.push_time <= 0)
        if len(due):
            self.backend.add_base_velocity(due, push_velocity(self.cfg.randomization, len(due), self.rng))
            self.push_time[due] = next_push_time(self.cfg.randomization, len(due), self.rng)
