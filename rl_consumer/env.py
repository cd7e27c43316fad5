"""The G1 running environment: rsl-rl 5.x ``VecEnv`` over a batched physics backend.

One policy step: joint targets (default pose + scale · action) held for `decimation` physics steps, then the
gait clock advances, the reference is evaluated, the stance frame is re-latched at each step start (the stance
foot's position and heading, like the optimizer's reference point), the outputs are measured, and the CLF
rewards and observations are computed. Falls, time-outs and unstable physics end an episode; ended environments
are reset inside `step` (rsl-rl's contract), and unstable physics is counted in the logs, never raised.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass

import numpy as np
import torch
from rsl_rl.env import VecEnv
from tensordict import TensorDict

from hybridopt.batched_spatial import small_matmul, yaw_rotation
from rl_consumer import g1
from rl_consumer import observations as obs_terms
from rl_consumer.aot import CompiledStep
from rl_consumer.backend import PhysicsBackend, RawState, SimState, make_backend
from rl_consumer.clf import build_clf, clf_value_blocks, errors
from rl_consumer.commands import Commands, resample, straight_running
from rl_consumer.config import EnvConfig
from rl_consumer.joint_reference import JointReferenceTable
from rl_consumer.outputs import OutputLayout, measure
from rl_consumer.randomization import next_push_time, push_velocity, sample_params
from rl_consumer.reference import Reference, TorchGaitLibrary
from rl_consumer.resets import initial_states
from rl_consumer.rewards import RewardInputs, finite_difference, reward_terms
from rl_consumer.task import Task, load_task
from rl_consumer.timers import Countdown

F64 = torch.float64
# What the step's graphs read that changes between steps (attributes of the env): the inputs of their compiled
# form, assigned again from its outputs where a graph writes them. Every other tensor they read stays fixed for
# the env's life and is compiled into them (see rl_consumer.aot): a new per-step tensor read by a graph goes here.
STEP_STATE = (
    "phase", "was_standing", "p_ref", "heading", "_episode_length", "_unstable_total", "V_prev", "action",
    "prev_action", "kp", "kd",
    "commands.vx", "commands.vy", "commands.wz", "commands.standing", "commands.straight", "commands.line_y",
    "commands.line_yaw",
    "selection.lo", "selection.hi", "selection.w", "selection.durations", "selection.step_duration", "selection.ends",
)  # fmt: skip


@dataclass
class Tracking:
    """The reference and the measured outputs of every env at one instant: what rewards and observations share."""

    ref: Reference
    y: torch.Tensor  # [N, n_out] measured outputs
    ydot: torch.Tensor
    V: torch.Tensor  # [N] CLF value
    frame: torch.Tensor  # [N, 3, 3] Rz(heading): world row vectors @ frame = stance-frame components


class G1RunEnv(VecEnv):
    """Batched G1 running with CLF rewards from a gait library; see the module text for one step."""

    # Every tensor the env keeps is made and updated under inference mode, where rsl-rl's rollout steps it anyway:
    # the env never needs autograd, and one kind of tensor throughout means no in-place update ever meets the
    # other kind (torch refuses to update an inference tensor in place outside inference mode). A buffer rsl-rl
    # assigns from outside (episode_length_buf) is copied into the env's own tensor for that reason.
    @torch.inference_mode()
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
        self.backend = backend or make_backend(
            cfg.sim.backend,
            t.model,
            cfg.num_envs,
            cfg.sim.decimation,
            t.model.body(g1.TORSO_BODY).id,
            randomized=cfg.randomization.enabled,
            num_threads=cfg.sim.num_threads,
            max_speed=cfg.terminations.max_speed,
            device=cfg.device,
        )
        self.layout = OutputLayout.build(t)
        self.foot_sites = torch.tensor(t.foot_sites)
        flight = [not d.contacts for d in t.problem.system.domains]
        self.reference = TorchGaitLibrary(
            t.library, flight, self.layout, t.standing_outputs, interpolate=cfg.commands.interpolate
        )
        names, kinds = self.layout.names, self.layout.kinds
        self.clf = build_clf(names, kinds, cfg.rewards.clf)
        self.rng = np.random.default_rng(cfg.seed)
        n, nu = self.num_envs, self.num_actions
        robot = t.robot
        iq = [int(robot.model.idx_qs[robot.model.getJointId(j)]) for j in robot.joint_names]
        self.joint_lower = torch.tensor(robot.q_lower[iq], dtype=F64)
        self.joint_upper = torch.tensor(robot.q_upper[iq], dtype=F64)
        self.tau_limit = torch.tensor(robot.effort_limit, dtype=F64)
        self.default_joints = torch.tensor(t.default_joint_pos, dtype=F64)
        self.action_scale = torch.tensor(t.action_scale * cfg.actions.scale, dtype=F64)
        self.residual = cfg.actions.mode == "residual"
        self.joint_reference = JointReferenceTable(t) if self.residual else None
        self._default_np, self._scale_np = self.default_joints.numpy(), self.action_scale.numpy()
        self.kp = torch.tensor(t.gains.kp, dtype=F64).repeat(n, 1)
        self.kd = torch.tensor(t.gains.kd, dtype=F64).repeat(n, 1)
        self.commands = Commands.zeros(n)
        self._episode_length = torch.zeros(n, dtype=torch.long)
        self.phase = torch.zeros(n, dtype=F64)
        self.p_ref = torch.zeros(n, 3, dtype=F64)
        self.heading = torch.zeros(n, dtype=F64)
        self.was_standing = torch.zeros(n, dtype=torch.bool)
        self.action = torch.zeros(n, nu, dtype=F64)
        self.prev_action = torch.zeros(n, nu, dtype=F64)
        self.V_prev = torch.zeros(n, dtype=F64)
        self.push_time = next_push_time(cfg.randomization, n, self.rng)
        self._pushes = Countdown(self.push_time)
        self._resampling = Countdown(self.commands.time_left.numpy())  # a view: numpy's operations cost less
        self._unstable_total = torch.zeros((), dtype=torch.long)
        self._noise_block: tuple[torch.Tensor, ...] = ()  # U(0, 1) draws of the actor's noise, a step each
        self._noise_row = 0
        self.obs_layout: dict[str, list[tuple[str, int]]] | None = None
        # graphs over the full batch (static shapes), compiled ahead of time at their first call: the step, and
        # the tracking after resets; the resets themselves (varying row counts, random draws, MuJoCo calls) stay
        # eager
        self._compiled: dict[str, CompiledStep] = {}
        self._compile = cfg.sim.compile
        self.reset()

    # ------------------------------------------------------------------------------------------ VecEnv
    @property
    def episode_length_buf(self) -> torch.Tensor:
        return self._episode_length

    @episode_length_buf.setter
    def episode_length_buf(self, value: torch.Tensor) -> None:
        """rsl-rl sets random episode lengths at the start of training: copied into the env's own tensor."""
        with torch.inference_mode():
            self._episode_length.copy_(value)

    @property
    def unstable_total(self) -> int:
        """Environments reset for unstable physics since the env was made."""
        return int(self._unstable_total)

    def get_observations(self) -> TensorDict:
        return self._obs

    @torch.inference_mode()
    def reset(self) -> tuple[TensorDict, dict]:
        latch = self._reset_envs(torch.arange(self.num_envs))
        state = self.backend.state()
        self.tracking = self._track(state, latch)
        critic = self._observation(state)
        self._obs = self._observations(self._noisy(critic, self._noise_draws()), critic)
        self.V_prev = self.tracking.V
        self._update_base_targets()
        return self._obs, {}

    @torch.inference_mode()
    def step(self, actions: torch.Tensor) -> tuple[TensorDict, torch.Tensor, torch.Tensor, dict]:
        self._push()
        # the joint targets in numpy, the action's float64 copy inside the graph: after the physics every eager
        # torch call costs several times what it costs warm, and the targets are needed before it
        actions = actions.detach().to("cpu")
        targets = self._base_targets + self._scale_np * actions.numpy()
        self.backend.step(targets)
        if self._count_down_commands():  # new speeds: new gaits to follow
            self.selection = self.reference.select(self.commands.vx)
        noise = self._noise_draws()
        reward, dones, time_outs, log, policy, critic = self._run(
            self._core, self.backend.raw(), actions, torch.from_numpy(targets), noise
        )
        if not log.pop("_running").numpy():  # no running env: no velocity error to log
            del log["Metrics/vx_error"]
        ended = np.flatnonzero(dones.numpy())
        if len(ended):  # new episodes: their reference and outputs are those of the reset state, V̇ restarts
            latch = self._reset_envs(torch.from_numpy(ended))
            policy, critic = self._run(self._retrack, self.backend.raw(), latch, noise)
        self.V_prev = self.tracking.V
        self.prev_action = self.action  # the next step's action is a new tensor; resets zero rows of both
        self._obs = self._observations(policy, critic)
        self._update_base_targets()
        return self._obs, reward, dones, {"time_outs": time_outs, "log": log}

    def close(self) -> None:
        close = getattr(self.backend, "close", None)
        if close is not None:
            close()

    # ------------------------------------------------------------------------------------------ internals
    def _update_base_targets(self) -> None:
        """The joint targets a zero action holds over the next policy step: the default pose, or (residual
        actions) the library's joint reference at the middle of that step, with its feed-forward torque."""
        if self.joint_reference is None:
            self._base_targets = self._default_np
            return
        standing = self.commands.standing.numpy()
        half_step = self.dt / (4 * self.selection.step_duration.numpy())  # half a policy step of gait phase
        phase = self.phase.numpy() + np.where(standing, 0.0, half_step)
        ref = self.joint_reference.evaluate(self.selection, phase, standing)
        self._base_targets = ref.pd_target(self.kp.numpy(), self.kd.numpy(), self.cfg.actions.feedforward)

    def _core(
        self, raw: RawState, actions: torch.Tensor, targets: torch.Tensor, noise: torch.Tensor
    ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, dict, torch.Tensor, torch.Tensor]:
        """Everything a policy step computes for the whole batch from the new state, with one shape every step
        (no data-dependent branches), so that it compiles to one graph: the state from the backend's copy,
        episode clock, steering, gait clock, tracking, rewards, terminations, observations (`targets`: the
        joint targets the physics held, `noise`: the actor's U(0, 1) draws). Returns (reward, dones (long),
        time_outs, log, actor and critic observation)."""
        self.action = actions.to(F64, copy=True)  # resets zero rows of it: never the caller's tensor
        self._episode_length += 1
        state = self.backend.assemble(raw)
        self._steer(state)
        latch = self._advance_clock()
        self.tracking = self._track(state, latch)
        reward, log = self._rewards(state, targets)
        fall = state.qpos[:, 2] < self.cfg.terminations.min_base_height
        if self.cfg.terminations.illegal_contact:
            fall = fall | state.illegal_contact
        max_v = self.cfg.terminations.max_clf_value
        lost = max_v < self.tracking.V  # the gait is lost: as good as a fall
        fall = fall | lost
        unstable = state.unstable
        time_out = self._episode_length >= self.max_episode_length
        self._unstable_total += unstable.sum()
        log |= {
            "Termination/fall": fall.float().mean(),
            "Termination/lost_gait": lost.float().mean(),
            "Termination/time_out": time_out.float().mean(),
            "Termination/unstable": unstable.float().sum(),
            "Termination/unstable_total": self._unstable_total.float(),
        }
        reward = torch.nan_to_num(reward, nan=0.0, posinf=0.0, neginf=0.0).to(torch.float32)
        dones = (fall | unstable | time_out).long()
        critic = self._observation(state)
        return reward, dones, time_out & ~(fall | unstable), log, self._noisy(critic, noise), critic

    def _retrack(self, raw: RawState, latch: torch.Tensor, noise: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Tracking (kept as `self.tracking`) and observations of every env after some were reset (`latch`: those
        that take a new stance frame); the others' inputs are unchanged, so are their results (the same noise
        draws included)."""
        state = self.backend.assemble(raw)
        self.tracking = self._track(state, latch)
        critic = self._observation(state)
        return self._noisy(critic, noise), critic

    def _run(self, step, *args):
        """`step` (:meth:`_core` or :meth:`_retrack`) compiled where the config asks for it, at its first call.
        A compile that fails (no C++ toolchain, say) is reported once and the env goes on with the same code run
        eagerly: compiling comes before anything runs, so nothing is half-updated."""
        if not self._compile:
            return step(*args)
        compiled = self._compiled.get(step.__name__)
        if compiled is None:
            try:
                compiled = CompiledStep(self, step, STEP_STATE, args, f"{step.__name__}_{self.num_envs}")
            except Exception as err:  # whatever stops the compile, training goes on eagerly
                reason = (str(err).strip().splitlines() or [type(err).__name__])[0][:300]
                warnings.warn(f"compiling the env's step failed, running it eagerly: {reason}", stacklevel=3)
                self._compile = False
                self._compiled.clear()
                return step(*args)
            self._compiled[step.__name__] = compiled
        return compiled(*args)

    def _count_down_commands(self) -> bool:
        """Count the commands down and resample those due; True if any was resampled."""
        if not self._resampling.tick(self.dt):  # most steps
            return False
        ids = np.flatnonzero(self._resampling.due())
        resample(self.commands, self.cfg.commands, ids, self.rng, new_episode=False)
        self._resampling.rearm()
        return len(ids) > 0

    def _steer(self, state: SimState) -> None:
        """The straight runners' v_y and ω_z from the PD layer (computed for all, taken where it is on)."""
        cmd = self.commands
        steer = cmd.straight & ~cmd.standing
        pos, vel = state.qpos[:, :2], state.qvel[:, :2]
        c, s = torch.cos(cmd.line_yaw), torch.sin(cmd.line_yaw)
        lateral = -s * pos[:, 0] + c * (pos[:, 1] - cmd.line_y)
        lateral_rate = -s * vel[:, 0] + c * vel[:, 1]
        R = state.base_rot
        yaw = torch.atan2(R[:, 1, 0], R[:, 0, 0])
        yaw_rate = (R[:, 2] * state.qvel[:, 3:6]).sum(1)  # world z of the base-frame angular velocity
        vy, wz = straight_running(self.cfg.straight, self.cfg.commands, lateral, lateral_rate, yaw - cmd.line_yaw,
                                  yaw_rate)  # fmt: skip
        cmd.vy = torch.where(steer, vy, cmd.vy)
        cmd.wz = torch.where(steer, wz, cmd.wz)

    def _advance_clock(self) -> torch.Tensor:
        """Advance every running env's gait phase by Δt / (2 step duration); standing envs hold theirs. Returns
        which envs start a new step (or switch between standing and running) and must re-latch the stance frame."""
        standing = self.commands.standing
        new = torch.remainder(self.phase + self.dt / (2 * self.selection.step_duration), 1.0)
        new = torch.where(standing, torch.zeros_like(new), new)
        latch = (torch.floor(2 * new) != torch.floor(2 * self.phase)) | (standing != self.was_standing)
        self.phase, self.was_standing = new, standing.clone()
        return latch

    def _track(self, state: SimState, latch: torch.Tensor) -> Tracking:
        """Reference, measured outputs and V of every env; envs flagged in `latch` first take their new stance
        frame."""
        c = self.commands
        ref = self.reference.evaluate(self.selection, self.phase, c.standing, c.vy, c.wz)
        # every row computes its would-be stance frame and the latched rows take it: one shape for every step
        sites = torch.where(ref.right, self.task.foot_sites[1], self.task.foot_sites[0])
        rows = torch.arange(len(sites))
        R = state.site_rot[rows, sites]
        offset = ref.y[:, self.layout.stance_yaw] if self.layout.stance_yaw >= 0 else 0.0
        self.p_ref = torch.where(latch[:, None], state.site_pos[rows, sites], self.p_ref)
        self.heading = torch.where(latch, torch.atan2(R[:, 1, 0], R[:, 0, 0]) - offset, self.heading)
        frame = yaw_rotation(self.heading)
        y, yd = measure(self.layout, state, ref.right, self.p_ref, self.heading, frame)
        e, e_dot = errors(ref.y, ref.ydot, y, yd, self.layout.is_angle)
        return Tracking(ref, y, yd, clf_value_blocks(e, e_dot, self.clf.blocks), frame)

    def _noisy(self, critic: torch.Tensor, noise: torch.Tensor) -> torch.Tensor:
        """The actor's observation: the critic's leading terms with sensor noise (zero where it is off)."""
        return obs_terms.add_noise(critic[:, : self._noise.shape[0]], self._noise, noise)

    def _observations(self, policy: torch.Tensor, critic: torch.Tensor) -> TensorDict:
        return TensorDict({"policy": policy, "critic": critic}, batch_size=[self.num_envs])

    def _noise_draws(self) -> torch.Tensor:
        """This step's U(0, 1) draws for the actor's noise [N, n_actor]: one generator call serves many steps
        (a call per step costs more after the physics than its draws). Where noise is off, one fixed block of
        0.5 (2 u - 1 = 0, and the scale is zero anyway): nothing drawn."""
        n_actor = self._noise.shape[0]
        if not self.cfg.observations.noise:
            if not self._noise_block:
                self._noise_block = (torch.full((self.num_envs, n_actor), 0.5),)
            return self._noise_block[0]
        if self._noise_row == len(self._noise_block):
            steps = max(1, min(64, 2**20 // (self.num_envs * n_actor)))  # at most ~4 MB of float32
            draws = self.rng.random((steps, self.num_envs, n_actor), dtype=np.float32)
            self._noise_block, self._noise_row = torch.from_numpy(draws).unbind(), 0
        self._noise_row += 1
        return self._noise_block[self._noise_row - 1]

    def _observation(self, state: SimState) -> torch.Tensor:
        """The critic's observation [N, n_critic], float32, without noise (the actor's is its first columns)."""
        tr, R = self.tracking, state.base_rot
        feet = state.site_vel[:, self.foot_sites].unflatten(-1, (2, 3))  # [N, foot, (angular, linear), 3]
        feet = small_matmul(feet, tr.frame[:, None])[:, :, [1, 0]].flatten(2)  # stance frame, (lin, ang)
        right = tr.ref.right[:, None]
        x = obs_terms.ObsInputs(
            ang_vel_b=state.qvel[:, 3:6],
            gravity_b=-R[:, 2, :],
            lin_vel_b=(R * state.qvel[:, 0:3, None]).sum(1),  # Rᵀ v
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
        return obs_terms.concat(critic)

    def _rewards(self, state: SimState, targets: torch.Tensor) -> tuple[torch.Tensor, dict]:
        ref, V = self.tracking.ref, self.tracking.V
        V_dot = finite_difference(V, self.V_prev, self.dt)
        stance_site = torch.where(ref.right, self.task.foot_sites[1], self.task.foot_sites[0])
        rows = torch.arange(self.num_envs)
        q, qd = state.qpos[:, 7:], state.qvel[:, 6:]
        vx = (state.base_rot[:, :, 0] * state.qvel[:, 0:3]).sum(1)  # forward speed in the base frame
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
            vx=vx,
            vx_command=self.commands.vx,
        )
        clf = self.clf
        terms = reward_terms(self.cfg.rewards, clf.sigma_v, clf.sigma_vdot, clf.decay_rate, inputs)
        stacked = torch.stack(list(terms.values())) * self.dt  # [terms, N]
        reward = stacked.sum(dim=0)
        means = stacked.mean(dim=1)
        running = ~self.commands.standing
        log: dict = {f"Reward/{k}": mean for k, mean in zip(terms, means.unbind(), strict=True)}
        log["Metrics/V"] = V.mean()
        log["Metrics/clf_decay_violation"] = ((V_dot + clf.decay_rate * V) > 0).float().mean()
        log["Metrics/reference_flight"] = ref.in_flight.float().mean()
        log["Metrics/vx_error"] = ((vx - self.commands.vx).abs() * running).sum() / running.sum().clamp(min=1)
        log["_running"] = running.any()  # read (and dropped) outside the graph
        return reward, log

    def _reset_envs(self, ids: torch.Tensor) -> torch.Tensor:
        """Start new episodes in envs `ids`; returns the envs whose stance frame the next observation latches
        (those not started on a stored reference state, which brings its own reference point)."""
        cfg, n = self.cfg, len(ids)
        ids_np = ids.numpy()
        self._resampling.sync()  # the time left of the others, before these get new commands and times
        resample(self.commands, cfg.commands, ids_np, self.rng, new_episode=True)
        self._resampling.rearm()
        self.selection = self.reference.select(self.commands.vx)
        if cfg.randomization.enabled:
            params = sample_params(cfg.randomization, n, self.num_actions, self.rng)
            self.backend.set_params(ids_np, params)
            self.kp[ids] = torch.tensor(self.task.gains.kp * params.kp_scale)
            self.kd[ids] = torch.tensor(self.task.gains.kd * params.kd_scale)
        init = initial_states(self.task, self.reference, self.commands, ids, cfg.init, self.rng)
        self.backend.reset(ids_np, init.qpos, init.qvel)
        self.phase[ids] = torch.from_numpy(init.phase)
        self._episode_length[ids] = 0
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
        if not self.cfg.randomization.enabled or not self._pushes.tick(self.dt):  # most steps: none due
            return
        due = np.flatnonzero(self._pushes.due())
        if len(due):
            self.backend.add_base_velocity(due, push_velocity(self.cfg.randomization, len(due), self.rng))
            self.push_time[due] = next_push_time(self.cfg.randomization, len(due), self.rng)
        self._pushes.rearm()
