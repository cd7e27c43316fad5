"""The G1 running environment: rsl-rl 5.x ``VecEnv`` over a batched physics backend, composed of the MDP's terms.

One policy step: joint targets (default pose + scale · action) held for `decimation` physics steps, then the
gait clock advances, the reference is evaluated, the stance frame is re-latched at each step start (the stance
foot's position and heading, like the optimizer's reference point), the outputs are measured, and the CLF
rewards and observations are computed: :func:`rl_consumer.step.policy_step`, a pure function of the env's
:class:`~rl_consumer.step.StepState`, compiled by ``torch.compile``. Falls, time-outs and unstable physics end
an episode (:mod:`rl_consumer.terminations`); ended environments are reset inside `step` (rsl-rl's contract:
eagerly, as their row counts vary, with the random draws of :mod:`rl_consumer.commands`,
:mod:`rl_consumer.randomization` and :mod:`rl_consumer.resets`), and unstable physics is counted in the logs,
never raised.
"""

from __future__ import annotations

import dataclasses
import functools
import warnings
from collections.abc import Callable

import numpy as np
import torch
from rsl_rl.env import VecEnv
from tensordict import TensorDict

from rl_consumer import g1
from rl_consumer import observations as obs_terms
from rl_consumer import step as mdp
from rl_consumer.backend import PhysicsBackend, make_backend
from rl_consumer.clf import build_clf
from rl_consumer.commands import Commands, resample
from rl_consumer.config import EnvConfig
from rl_consumer.joint_reference import JointReferenceTable
from rl_consumer.outputs import OutputLayout
from rl_consumer.randomization import next_push_time, push_velocity, sample_params
from rl_consumer.reference import TorchGaitLibrary
from rl_consumer.resets import initial_states
from rl_consumer.step import StepState, Tracking
from rl_consumer.task import Task, load_task
from rl_consumer.timers import Countdown

F64 = torch.float64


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
        flight = [not d.contacts for d in t.problem.system.domains]
        self.reference = TorchGaitLibrary(
            t.library, flight, self.layout, t.standing_outputs, interpolate=cfg.commands.interpolate
        )
        self.rng = np.random.default_rng(cfg.seed)
        n, nu = self.num_envs, self.num_actions
        robot = t.robot
        iq = [int(robot.model.idx_qs[robot.model.getJointId(j)]) for j in robot.joint_names]
        default_joints = torch.tensor(t.default_joint_pos, dtype=F64)
        self.ctx = mdp.StepContext(
            cfg=cfg,
            dt=self.dt,
            max_episode_length=self.max_episode_length,
            assemble=self.backend.assemble,
            reference=self.reference,
            layout=self.layout,
            clf=build_clf(self.layout.names, self.layout.kinds, cfg.rewards.clf),
            foot_sites=t.foot_sites,
            foot_site_index=torch.tensor(t.foot_sites),
            default_joints=default_joints,
            joint_lower=torch.tensor(robot.q_lower[iq], dtype=F64),
            joint_upper=torch.tensor(robot.q_upper[iq], dtype=F64),
            tau_limit=torch.tensor(robot.effort_limit, dtype=F64),
            noise_scale=torch.zeros(0),  # set from the observation layout at the first reset
        )
        self.action_scale = torch.tensor(t.action_scale * cfg.actions.scale, dtype=F64)
        self.residual = cfg.actions.mode == "residual"
        self.joint_reference = JointReferenceTable(t) if self.residual else None
        self._default_np, self._scale_np = default_joints.numpy(), self.action_scale.numpy()
        commands = Commands.zeros(n)
        self.state = StepState(
            phase=torch.zeros(n, dtype=F64),
            was_standing=torch.zeros(n, dtype=torch.bool),
            p_ref=torch.zeros(n, 3, dtype=F64),
            heading=torch.zeros(n, dtype=F64),
            episode_length=torch.zeros(n, dtype=torch.long),
            unstable_total=torch.zeros((), dtype=torch.long),
            V_prev=torch.zeros(n, dtype=F64),
            action=torch.zeros(n, nu, dtype=F64),
            prev_action=torch.zeros(n, nu, dtype=F64),
            kp=torch.tensor(t.gains.kp, dtype=F64).repeat(n, 1),
            kd=torch.tensor(t.gains.kd, dtype=F64).repeat(n, 1),
            commands=commands,
            selection=self.reference.select(commands.vx),
        )
        self.tracking: Tracking | None = None
        self.push_time = next_push_time(cfg.randomization, n, self.rng)
        self._pushes = Countdown(self.push_time)
        self._resampling = Countdown(commands.time_left.numpy())  # a view: numpy's operations cost less
        self._noise_block: tuple[torch.Tensor, ...] = ()  # U(0, 1) draws of the actor's noise, a step each
        self._noise_row = 0
        self.obs_layout: dict[str, list[tuple[str, int]]] | None = None
        # the steps over the full batch (static shapes), compiled at their first call; the resets themselves
        # (varying row counts, random draws, MuJoCo calls) stay eager
        self._compiled: dict[str, Callable] = {}
        self._compile = cfg.sim.compile
        self.reset()

    # ------------------------------------------------------------------------------------------ VecEnv
    @property
    def episode_length_buf(self) -> torch.Tensor:
        return self.state.episode_length

    @episode_length_buf.setter
    def episode_length_buf(self, value: torch.Tensor) -> None:
        """rsl-rl sets random episode lengths at the start of training: copied into the env's own tensor."""
        with torch.inference_mode():
            self.state.episode_length.copy_(value)

    @property
    def commands(self) -> Commands:
        """Every env's current command (v_x, v_y, ω_z, standing, the straight-running line)."""
        return self.state.commands

    @property
    def unstable_total(self) -> int:
        """Environments reset for unstable physics since the env was made."""
        return int(self.state.unstable_total)

    def get_observations(self) -> TensorDict:
        return self._obs

    @torch.inference_mode()
    def reset(self) -> tuple[TensorDict, dict]:
        latch = self._reset_envs(torch.arange(self.num_envs))
        sim = self.backend.state()
        self.tracking, p_ref, heading = mdp.track(self.ctx, sim, self.state, latch)
        self.state = dataclasses.replace(self.state, p_ref=p_ref, heading=heading)
        if self.obs_layout is None:  # the observation's layout, and from it the actor's noise levels
            actor, critic = mdp.observation_terms(self.ctx, sim, self.state, self.tracking)
            self.obs_layout = {"policy": obs_terms.layout(actor), "critic": obs_terms.layout(critic)}
            self.ctx.noise_scale = obs_terms.noise_scale(self.obs_layout["policy"], self.cfg.observations)
        policy, critic = mdp.observe(self.ctx, sim, self.state, self.tracking, self._noise_draws())
        self._obs = self._observations(policy, critic)
        self.state.V_prev = self.tracking.V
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
            self.state.selection = self.reference.select(self.state.commands.vx)
        noise = self._noise_draws()
        self.state, result = self._run(mdp.policy_step, self.state, self.backend.raw(), actions,
                                       torch.from_numpy(targets), noise)  # fmt: skip
        self.tracking = result.tracking
        log = result.log
        if not log.pop("_running").numpy():  # no running env: no velocity error to log
            del log["Metrics/vx_error"]
        policy, critic = result.policy, result.critic
        ended = np.flatnonzero(result.dones.numpy())
        if len(ended):  # new episodes: their reference and outputs are those of the reset state, V̇ restarts
            latch = self._reset_envs(torch.from_numpy(ended))
            self.state, self.tracking, policy, critic = self._run(mdp.retrack, self.state, self.backend.raw(), latch,
                                                                  noise)  # fmt: skip
        # the next step's action is a new tensor; resets zero rows of both
        self.state = dataclasses.replace(self.state, V_prev=self.tracking.V, prev_action=self.state.action)
        self._obs = self._observations(policy, critic)
        self._update_base_targets()
        return self._obs, result.reward, result.dones, {"time_outs": result.time_outs, "log": log}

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
        s = self.state
        standing = s.commands.standing.numpy()
        half_step = self.dt / (4 * s.selection.step_duration.numpy())  # half a policy step of gait phase
        phase = s.phase.numpy() + np.where(standing, 0.0, half_step)
        ref = self.joint_reference.evaluate(s.selection, phase, standing)
        self._base_targets = ref.pd_target(s.kp.numpy(), s.kd.numpy(), self.cfg.actions.feedforward)

    def _run(self, step: Callable, *args):
        """`step` (:func:`~rl_consumer.step.policy_step` or :func:`~rl_consumer.step.retrack`) of this env's
        context, compiled by ``torch.compile`` where the config asks for it (one graph each, static shapes). A
        compile that fails (no C++ toolchain, say) is reported once and the env goes on with the same code run
        eagerly: the steps are pure, so a call that failed changed nothing."""
        if not self._compile:
            return step(self.ctx, *args)
        compiled = self._compiled.get(step.__name__)
        if compiled is None:
            fn = functools.partial(step, self.ctx)
            compiled = self._compiled[step.__name__] = torch.compile(fn, fullgraph=True, dynamic=False)
        try:
            return compiled(*args)
        except Exception as err:  # whatever stops the compile, training goes on eagerly
            reason = (str(err).strip().splitlines() or [type(err).__name__])[0][:300]
            warnings.warn(f"compiling the env's step failed, running it eagerly: {reason}", stacklevel=3)
            self._compile = False
            self._compiled.clear()
            return step(self.ctx, *args)

    def _count_down_commands(self) -> bool:
        """Count the commands down and resample those due; True if any was resampled."""
        if not self._resampling.tick(self.dt):  # most steps
            return False
        ids = np.flatnonzero(self._resampling.due())
        resample(self.state.commands, self.cfg.commands, ids, self.rng, new_episode=False)
        self._resampling.rearm()
        return len(ids) > 0

    def _observations(self, policy: torch.Tensor, critic: torch.Tensor) -> TensorDict:
        return TensorDict({"policy": policy, "critic": critic}, batch_size=[self.num_envs])

    def _noise_draws(self) -> torch.Tensor:
        """This step's U(0, 1) draws for the actor's noise [N, n_actor]: one generator call serves many steps
        (a call per step costs more after the physics than its draws). Where noise is off, one fixed block of
        0.5 (2 u - 1 = 0, and the scale is zero anyway): nothing drawn."""
        n_actor = self.ctx.noise_scale.shape[0]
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

    def _reset_envs(self, ids: torch.Tensor) -> torch.Tensor:
        """Start new episodes in envs `ids` (writing their rows of the state in place); returns the envs whose
        stance frame the next observation latches (those not started on a stored reference state, which brings
        its own reference point)."""
        cfg, n, s = self.cfg, len(ids), self.state
        ids_np = ids.numpy()
        self._resampling.sync()  # the time left of the others, before these get new commands and times
        resample(s.commands, cfg.commands, ids_np, self.rng, new_episode=True)
        self._resampling.rearm()
        s.selection = self.reference.select(s.commands.vx)
        if cfg.randomization.enabled:
            params = sample_params(cfg.randomization, n, self.num_actions, self.rng)
            self.backend.set_params(ids_np, params)
            s.kp[ids] = torch.tensor(self.task.gains.kp * params.kp_scale)
            s.kd[ids] = torch.tensor(self.task.gains.kd * params.kd_scale)
        init = initial_states(self.task, self.reference, s.commands, ids, cfg.init, self.rng)
        self.backend.reset(ids_np, init.qpos, init.qvel)
        s.phase[ids] = torch.from_numpy(init.phase)
        s.episode_length[ids] = 0
        s.action[ids] = 0.0
        s.prev_action[ids] = 0.0
        s.was_standing[ids] = s.commands.standing[ids]
        yaw = torch.from_numpy(init.yaw)
        s.commands.line_yaw[ids] = yaw
        s.commands.line_y[ids] = torch.from_numpy(init.qpos[:, 1])
        has = torch.from_numpy(init.has_p_ref)
        s.p_ref[ids[has]] = torch.from_numpy(init.p_ref[init.has_p_ref])
        s.heading[ids[has]] = 0.0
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
