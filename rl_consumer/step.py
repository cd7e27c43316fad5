"""One policy step of G1 running, as pure functions of an explicit state: what the env compiles.

:class:`StepState` is everything a step reads that changes from step to step (gait clock, stance frame, episode
clock, actions, gains, commands, the gait selection); :class:`StepContext` is what stays fixed for the env's life
(configuration, reference library, index maps, limits). :func:`policy_step` maps (context, state, the physics'
read-out, action, joint targets, noise draws) to a new state and the step's results, with one shape every step and
no data-dependent branches, so ``torch.compile`` makes it one graph whose inputs and outputs are those arguments
and results: nothing is read from or written to an object behind the graph's back. The terms it
composes are the MDP's modules: commands (the straight-running layer), the reference, outputs and CLF, rewards,
terminations and observations.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from dataclasses import dataclass

import torch

from hybridopt.batched_spatial import small_matmul, yaw_rotation
from rl_consumer import observations as obs_terms
from rl_consumer import terminations
from rl_consumer.backend import RawState, SimState
from rl_consumer.clf import Clf, clf_value_blocks, errors
from rl_consumer.commands import Commands, straight_running
from rl_consumer.config import EnvConfig
from rl_consumer.outputs import OutputLayout, measure
from rl_consumer.reference import GaitSelection, Reference, TorchGaitLibrary
from rl_consumer.rewards import RewardInputs, finite_difference, reward_terms

F64 = torch.float64


@dataclass
class StepState:
    """What changes between policy steps, per env (the env's resets write rows of it in place)."""

    phase: torch.Tensor  # [N] gait phase ∈ [0, 1), one full gait (two steps) per period
    was_standing: torch.Tensor  # [N] bool: standing at the last step
    p_ref: torch.Tensor  # [N, 3] the stance foot's position latched at the step start
    heading: torch.Tensor  # [N] the stance frame's yaw
    episode_length: torch.Tensor  # [N] long, policy steps
    unstable_total: torch.Tensor  # [] long: envs reset for unstable physics since the env was made
    V_prev: torch.Tensor  # [N] the CLF value one step ago
    action: torch.Tensor  # [N, nu] float64, this step's
    prev_action: torch.Tensor  # [N, nu]
    kp: torch.Tensor  # [N, nu] PD gains (randomized per episode)
    kd: torch.Tensor
    commands: Commands
    selection: GaitSelection


@dataclass
class Tracking:
    """The reference and the measured outputs of every env at one instant: what rewards and observations share."""

    ref: Reference
    y: torch.Tensor  # [N, n_out] measured outputs
    ydot: torch.Tensor
    V: torch.Tensor  # [N] CLF value
    frame: torch.Tensor  # [N, 3, 3] Rz(heading): world row vectors @ frame = stance-frame components


@dataclass
class StepResult:
    """What rsl-rl and the env's logs get from one step (rewards float32, `dones` long)."""

    reward: torch.Tensor
    dones: torch.Tensor
    time_outs: torch.Tensor
    log: dict[str, torch.Tensor]
    policy: torch.Tensor  # the actor's observation, with sensor noise
    critic: torch.Tensor
    tracking: Tracking


@dataclass
class StepContext:
    """What a step reads that is fixed for the env's life; compiled into the step's graph as constants."""

    cfg: EnvConfig
    dt: float  # policy step, s
    max_episode_length: int  # policy steps
    assemble: Callable[[RawState], SimState]  # the backend's read-out → state, in torch
    reference: TorchGaitLibrary
    layout: OutputLayout
    clf: Clf
    foot_sites: tuple[int, int]  # (stored stance foot, its mirror)
    foot_site_index: torch.Tensor  # the same, as an index tensor
    default_joints: torch.Tensor  # [nu]
    joint_lower: torch.Tensor
    joint_upper: torch.Tensor
    tau_limit: torch.Tensor
    noise_scale: torch.Tensor  # [n_actor] float32, the actor's sensor noise levels


# ------------------------------------------------------------------------------------------ the terms
def steer(ctx: StepContext, cmd: Commands, sim: SimState) -> Commands:
    """The straight runners' v_y and ω_z from the PD layer (computed for all, taken where it is on)."""
    steer_on = cmd.straight & ~cmd.standing
    pos, vel = sim.qpos[:, :2], sim.qvel[:, :2]
    c, s = torch.cos(cmd.line_yaw), torch.sin(cmd.line_yaw)
    lateral = -s * pos[:, 0] + c * (pos[:, 1] - cmd.line_y)
    lateral_rate = -s * vel[:, 0] + c * vel[:, 1]
    R = sim.base_rot
    yaw = torch.atan2(R[:, 1, 0], R[:, 0, 0])
    yaw_rate = (R[:, 2] * sim.qvel[:, 3:6]).sum(1)  # world z of the base-frame angular velocity
    vy, wz = straight_running(ctx.cfg.straight, ctx.cfg.commands, lateral, lateral_rate, yaw - cmd.line_yaw, yaw_rate)
    return dataclasses.replace(cmd, vy=torch.where(steer_on, vy, cmd.vy), wz=torch.where(steer_on, wz, cmd.wz))


def advance_clock(
    ctx: StepContext,
    phase: torch.Tensor,
    was_standing: torch.Tensor,
    standing: torch.Tensor,
    step_duration: torch.Tensor,
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Every running env's gait phase advanced by Δt / (2 step duration); standing envs hold theirs. Returns
    (phase, was_standing, latch): latch flags the envs that start a new step (or switch between standing and
    running) and must re-latch the stance frame."""
    new = torch.remainder(phase + ctx.dt / (2 * step_duration), 1.0)
    new = torch.where(standing, torch.zeros_like(new), new)
    latch = (torch.floor(2 * new) != torch.floor(2 * phase)) | (standing != was_standing)
    return new, standing.clone(), latch


def track(
    ctx: StepContext, sim: SimState, s: StepState, latch: torch.Tensor
) -> tuple[Tracking, torch.Tensor, torch.Tensor]:
    """Reference, measured outputs and V of every env in state `s`; envs flagged in `latch` first take their new
    stance frame. Returns (tracking, p_ref, heading)."""
    c = s.commands
    ref = ctx.reference.evaluate(s.selection, s.phase, c.standing, c.vy, c.wz)
    # every row computes its would-be stance frame and the latched rows take it: one shape for every step
    sites = torch.where(ref.right, ctx.foot_sites[1], ctx.foot_sites[0])
    rows = torch.arange(len(sites))
    R = sim.site_rot[rows, sites]
    offset = ref.y[:, ctx.layout.stance_yaw] if ctx.layout.stance_yaw >= 0 else 0.0
    p_ref = torch.where(latch[:, None], sim.site_pos[rows, sites], s.p_ref)
    heading = torch.where(latch, torch.atan2(R[:, 1, 0], R[:, 0, 0]) - offset, s.heading)
    frame = yaw_rotation(heading)
    y, yd = measure(ctx.layout, sim, ref.right, p_ref, heading, frame)
    e, e_dot = errors(ref.y, ref.ydot, y, yd, ctx.layout.is_angle)
    return Tracking(ref, y, yd, clf_value_blocks(e, e_dot, ctx.clf.blocks), frame), p_ref, heading


def observation_terms(
    ctx: StepContext, sim: SimState, s: StepState, tr: Tracking
) -> tuple[dict[str, torch.Tensor], dict[str, torch.Tensor]]:
    """The actor's and the critic's observation terms, without noise (the actor's are the critic's first ones)."""
    R = sim.base_rot
    feet = sim.site_vel[:, ctx.foot_site_index].unflatten(-1, (2, 3))  # [N, foot, (angular, linear), 3]
    feet = small_matmul(feet, tr.frame[:, None])[:, :, [1, 0]].flatten(2)  # stance frame, (lin, ang)
    right = tr.ref.right[:, None]
    x = obs_terms.ObsInputs(
        ang_vel_b=sim.qvel[:, 3:6],
        gravity_b=-R[:, 2, :],
        lin_vel_b=(R * sim.qvel[:, 0:3, None]).sum(1),  # Rᵀ v
        command=s.commands.as_tensor(),
        joint_pos=sim.qpos[:, 7:] - ctx.default_joints,
        joint_vel=sim.qvel[:, 6:],
        prev_action=s.action,
        phase=s.phase,
        stance_vel=torch.where(right, feet[:, 1], feet[:, 0]),
        swing_vel=torch.where(right, feet[:, 0], feet[:, 1]),
        y_ref=tr.ref.y,
        ydot_ref=tr.ref.ydot,
        y=tr.y,
        ydot=tr.ydot,
        contacts=(sim.foot_force > ctx.cfg.observations.contact_threshold).to(F64),
    )
    actor = obs_terms.actor_terms(x)
    return actor, obs_terms.critic_terms(x, actor)


def observe(
    ctx: StepContext, sim: SimState, s: StepState, tr: Tracking, noise: torch.Tensor
) -> tuple[torch.Tensor, torch.Tensor]:
    """(actor, critic) observations, float32: the actor's are the critic's leading columns with sensor noise
    (`noise`: its U(0, 1) draws; zero where noise is off)."""
    critic = obs_terms.concat(observation_terms(ctx, sim, s, tr)[1])
    scale = ctx.noise_scale
    return obs_terms.add_noise(critic[:, : scale.shape[0]], scale, noise), critic


def rewards(
    ctx: StepContext, sim: SimState, s: StepState, tr: Tracking, targets: torch.Tensor
) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
    """The step's reward [N] (Σ weighted terms · Δt) and the terms' means and metrics for the log; `s` is the new
    state but for V_prev and prev_action, still the last step's."""
    ref, V = tr.ref, tr.V
    V_dot = finite_difference(V, s.V_prev, ctx.dt)
    stance_site = torch.where(ref.right, ctx.foot_sites[1], ctx.foot_sites[0])
    rows = torch.arange(len(V))
    q, qd = sim.qpos[:, 7:], sim.qvel[:, 6:]
    vx = (sim.base_rot[:, :, 0] * sim.qvel[:, 0:3]).sum(1)  # forward speed in the base frame
    inputs = RewardInputs(
        V=V,
        V_dot=V_dot,
        in_flight=ref.in_flight,
        stance_pos=sim.site_pos[rows, stance_site],
        stance_pos0=s.p_ref,
        stance_twist=sim.site_vel[rows, stance_site],
        foot_force=sim.foot_force,
        tau=sim.actuator_force,
        tau_demand=s.kp * (targets - q) - s.kd * qd,
        tau_limit=ctx.tau_limit,
        action=s.action,
        prev_action=s.prev_action,
        joint_pos=q,
        joint_lower=ctx.joint_lower,
        joint_upper=ctx.joint_upper,
        vx=vx,
        vx_command=s.commands.vx,
    )
    clf = ctx.clf
    terms = reward_terms(ctx.cfg.rewards, clf.sigma_v, clf.sigma_vdot, clf.decay_rate, inputs)
    stacked = torch.stack(list(terms.values())) * ctx.dt  # [terms, N]
    reward = stacked.sum(dim=0)
    means = stacked.mean(dim=1)
    running = ~s.commands.standing
    log: dict[str, torch.Tensor] = {f"Reward/{k}": mean for k, mean in zip(terms, means.unbind(), strict=True)}
    log["Metrics/V"] = V.mean()
    log["Metrics/clf_decay_violation"] = ((V_dot + clf.decay_rate * V) > 0).float().mean()
    log["Metrics/reference_flight"] = ref.in_flight.float().mean()
    log["Metrics/vx_error"] = ((vx - s.commands.vx).abs() * running).sum() / running.sum().clamp(min=1)
    log["_running"] = running.any()  # read (and dropped) outside the graph
    return reward, log


# ------------------------------------------------------------------------------------------ the steps
def policy_step(
    ctx: StepContext, s: StepState, raw: RawState, actions: torch.Tensor, targets: torch.Tensor, noise: torch.Tensor
) -> tuple[StepState, StepResult]:
    """Everything a policy step computes for the whole batch from the physics' new read-out `raw`: episode clock,
    steering, gait clock, tracking, rewards, terminations, observations (`targets`: the joint targets the physics
    held, `noise`: the actor's U(0, 1) draws). V_prev and prev_action stay the last step's: the env moves them on
    after its resets."""
    action = actions.to(F64, copy=True)  # resets zero rows of it: never the caller's tensor
    episode_length = s.episode_length + 1
    sim = ctx.assemble(raw)
    commands = steer(ctx, s.commands, sim)
    phase, was_standing, latch = advance_clock(
        ctx, s.phase, s.was_standing, commands.standing, s.selection.step_duration
    )
    s = dataclasses.replace(
        s, phase=phase, was_standing=was_standing, episode_length=episode_length, action=action, commands=commands
    )
    tracking, p_ref, heading = track(ctx, sim, s, latch)
    s = dataclasses.replace(s, p_ref=p_ref, heading=heading)
    reward, log = rewards(ctx, sim, s, tracking, targets)
    ended = terminations.check(ctx.cfg.terminations, sim, tracking.V, episode_length, ctx.max_episode_length)
    s = dataclasses.replace(s, unstable_total=s.unstable_total + ended.unstable.sum())
    log |= terminations.log(ended, s.unstable_total)
    reward = torch.nan_to_num(reward, nan=0.0, posinf=0.0, neginf=0.0).to(torch.float32)
    policy, critic = observe(ctx, sim, s, tracking, noise)
    return s, StepResult(reward, ended.done, ended.truncated, log, policy, critic, tracking)


def retrack(
    ctx: StepContext, s: StepState, raw: RawState, latch: torch.Tensor, noise: torch.Tensor
) -> tuple[StepState, Tracking, torch.Tensor, torch.Tensor]:
    """Tracking and observations of every env after some were reset (`latch`: those that take a new stance frame);
    the others' inputs are unchanged, so are their results (the same noise draws included). Returns (state,
    tracking, actor and critic observation)."""
    sim = ctx.assemble(raw)
    tracking, p_ref, heading = track(ctx, sim, s, latch)
    s = dataclasses.replace(s, p_ref=p_ref, heading=heading)
    policy, critic = observe(ctx, sim, s, tracking, noise)
    return s, tracking, policy, critic
