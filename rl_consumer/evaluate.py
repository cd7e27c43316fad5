"""Closed-loop evaluation of a policy in MuJoCo, one row of metrics per commanded speed.

Each speed runs a few environments for a fixed duration (no randomization, no observation noise, no command
resampling); an environment counts until its first fall. Reported per speed: forward-velocity tracking error,
survival, flight fraction (both feet off the ground), output tracking RMS, mean V, and, with the
straight-running layer in the loop, lateral drift and yaw error.
"""

from __future__ import annotations

import copy
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import torch

from hybridopt.batched_spatial import quat_wxyz_to_matrix, wrap_angle
from rl_consumer.config import EnvConfig
from rl_consumer.env import G1RunEnv


@dataclass
class SpeedResult:
    speed: float
    survival: float  # share of envs that never fell
    survival_time_s: float
    vx_error: float  # mean |v_x - v_cmd| (heading frame) over alive steps
    vx_mean: float
    flight_fraction: float  # share of alive steps with both feet off the ground
    output_rms: float  # RMS of y_d - y over outputs and alive steps
    mean_V: float
    lateral_drift: float  # m, mean |y(end) - y(0)| (straight running)
    yaw_error: float  # rad, mean |yaw - yaw(0)| over alive steps


def eval_config(cfg: EnvConfig, speeds: list[float], envs_per_speed: int, duration_s: float, straight: bool,
                push: float, from_standing: bool) -> EnvConfig:  # fmt: skip
    cfg = copy.deepcopy(cfg)
    cfg.num_envs = len(speeds) * envs_per_speed
    cfg.sim.episode_length_s = duration_s + 1.0
    cfg.commands.fixed_vx = tuple(speeds)
    cfg.commands.resample_interval_s = (1e9, 1e9)
    cfg.commands.straight_running_fraction = 1.0 if straight else 0.0
    cfg.observations.noise = False
    cfg.init.reference_state_probability = 0.0 if from_standing else 1.0
    cfg.init.joint_noise = 0.0
    cfg.randomization.enabled = push > 0
    cfg.sim.compile = False  # an evaluation's few thousand steps do not pay back a compile of ~20 s
    if push > 0:  # pushes only: every physical parameter at its nominal value
        r = cfg.randomization
        r.kp_scale = r.kd_scale = r.armature_scale = (1.0, 1.0)
        r.torso_com_offset, r.torso_added_mass, r.joint_friction = 0.0, (0.0, 0.0), (0.0, 0.0)
        r.contact_timeconst, r.contact_dampratio, r.ground_friction = (0.02, 0.02), (1.0, 1.0), (0.7, 0.7)
        r.push_velocity, r.push_interval_s = push, (2.0, 4.0)
    return cfg


def evaluate(
    env: G1RunEnv,
    policy: Callable,
    speeds: list[float],
    duration_s: float,
    on_step: Callable[[G1RunEnv], None] | None = None,
) -> list[SpeedResult]:
    """Run `policy` (TensorDict → actions) for `duration_s`; env i runs speeds[i % len(speeds)]."""
    n, steps = env.num_envs, round(duration_s / env.dt)
    alive = torch.ones(n, dtype=torch.bool)
    acc = {k: torch.zeros(n, dtype=torch.float64) for k in ("steps", "vx_err", "vx", "flight", "sq", "V", "yaw")}
    state = env.backend.state()
    y0, yaw0 = state.qpos[:, 1].clone(), _yaw(state.qpos)
    y_end = y0.clone()
    obs = env.get_observations()
    with torch.inference_mode():
        for _ in range(steps):
            obs, _, dones, _ = env.step(policy(obs))
            died = dones.bool() & alive
            alive &= ~died
            if on_step is not None:
                on_step(env)
            tr = env.tracking
            state = env.backend.state()
            m = alive.to(torch.float64)
            yaw = _yaw(state.qpos)
            R = quat_wxyz_to_matrix(state.qpos[:, 3:7])
            heading = torch.stack((R[:, 0, 0], R[:, 1, 0]), 1)
            heading = heading / heading.norm(dim=1, keepdim=True)
            vx = (heading * state.qvel[:, :2]).sum(1)
            err = tr.ref.y - tr.y
            err = torch.where(env.layout.is_angle, wrap_angle(err), err)
            acc["steps"] += m
            acc["vx_err"] += m * (vx - env.commands.vx).abs()
            acc["vx"] += m * vx
            acc["flight"] += m * (state.foot_force < env.cfg.observations.contact_threshold).all(1).double()
            acc["sq"] += m * (err**2).mean(1)
            acc["V"] += m * tr.V
            acc["yaw"] += m * wrap_angle(yaw - yaw0).abs()
            y_end = torch.where(alive, state.qpos[:, 1], y_end)
    results = []
    for j, v in enumerate(speeds):
        rows = torch.arange(j, n, len(speeds))
        k = acc["steps"][rows].clamp(min=1)
        mean = {key: float((acc[key][rows] / k).mean()) for key in acc if key != "steps"}
        results.append(
            SpeedResult(
                speed=v,
                survival=float(alive[rows].double().mean()),
                survival_time_s=float(acc["steps"][rows].mean()) * env.dt,
                vx_error=mean["vx_err"],
                vx_mean=mean["vx"],
                flight_fraction=mean["flight"],
                output_rms=float(np.sqrt(mean["sq"])),
                mean_V=mean["V"],
                lateral_drift=float((y_end[rows] - y0[rows]).abs().mean()),
                yaw_error=mean["yaw"],
            )
        )
    return results


def _yaw(qpos: torch.Tensor) -> torch.Tensor:
    R = quat_wxyz_to_matrix(qpos[:, 3:7])
    return torch.atan2(R[:, 1, 0], R[:, 0, 0])


def format_results(results: list[SpeedResult], title: str) -> str:
    head = f"{'v_cmd':>6} {'surv':>5} {'t_surv':>6} {'v_x':>6} {'|Δv_x|':>6} {'flight':>6} {'y_rms':>6} {'mean V':>8}"
    head += f" {'drift':>6} {'|yaw|':>6}"
    lines = [title, head]
    for r in results:
        lines.append(
            f"{r.speed:6.2f} {r.survival:5.2f} {r.survival_time_s:6.2f} {r.vx_mean:6.2f} {r.vx_error:6.3f} "
            f"{r.flight_fraction:6.3f} {r.output_rms:6.3f} {r.mean_V:8.2f} {r.lateral_drift:6.3f} {r.yaw_error:6.3f}"
        )
    lines.append(RESULTS_LEGEND)
    return "\n".join(lines)


# what the columns of format_results mean (play.py --eval's per-episode table measures its own way)
RESULTS_LEGEND = (
    "|Δv_x|: mean over steps of |v_x - v_cmd|; flight: share of steps with no contact force on either foot; "
    "y_rms: output tracking RMS"
)
