"""Export the policy to ONNX with a JSON of everything a deployment needs, and check ONNX against torch.

The JSON carries the joint names and order, default pose, PD gains, action scale, effort limits, timing and the
observation layout (name and width of every term, in order), so the ONNX file plus its JSON run a robot
without this code (as mjlab's exporter does).
"""

from __future__ import annotations

import hashlib
import inspect
import json
from pathlib import Path

import numpy as np
import torch
from tensordict import TensorDict

from rl_consumer.env import G1RunEnv

ACTION_MEANING = {
    "default_pose": "joint position target = default_joint_pos + action_scale * action",
    "residual": "joint position target = q_ref + (tau_ff + kd * qdot_ref) / kp + action_scale * action, with q_ref, "
    "qdot_ref, tau_ff the library gait's joint trajectory at the gait phase (left step, then its mirror): "
    "rl_consumer/joint_reference.py",
}


def library_sha256(path: str | Path) -> str:
    digest = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


def metadata(env: G1RunEnv) -> dict:
    t, cfg = env.task, env.cfg
    return {
        "robot": t.robot.name,
        "robot_model_sha256": t.robot.model_sha256,
        "library": str(cfg.library),
        "library_sha256": library_sha256(cfg.library),
        "action_mode": cfg.actions.mode,
        "joint_names": t.joint_names,
        "default_joint_pos": t.default_joint_pos.tolist(),
        "kp": t.gains.kp.tolist(),
        "kd": t.gains.kd.tolist(),
        "action_scale": env.action_scale.tolist(),
        "effort_limit": t.robot.effort_limit.tolist(),
        "action": ACTION_MEANING[cfg.actions.mode],
        "policy_rate_hz": 1.0 / cfg.sim.policy_dt,
        "physics_dt": cfg.sim.physics_dt,
        "policy_dt": cfg.sim.policy_dt,
        "observation": [{"name": n, "width": w} for n, w in env.obs_layout["policy"]],
        "observation_notes": {
            "base_ang_vel": "rad/s, base frame",
            "projected_gravity": "unit gravity in the base frame",
            "command": "(v_x m/s, v_y m/s, yaw rate rad/s), base heading frame",
            "joint_pos": "rad, minus default_joint_pos, joint_names order",
            "joint_vel": "rad/s",
            "prev_action": "the previous policy output",
            "phase": "(sin, cos) of 2π·phase; phase runs 0→1 over one full gait (two steps)",
        },
        "gait_period_s": {
            f"{v:g}": 2 * float(T) for v, T in zip(t.library.speeds, env.reference.durations.sum(1), strict=True)
        },
        "command_ranges": {
            "vx": list(cfg.commands.vx_range),
            "vy": list(cfg.commands.vy_range),
            "wz": list(cfg.commands.wz_range),
        },
    }


def _onnx_module(policy: torch.nn.Module) -> torch.nn.Module:
    """rsl-rl's ONNX wrapper of the actor: 5.x takes a (required, in some releases) ``verbose`` flag, 6.x none."""
    as_onnx = policy.as_onnx  # type: ignore[operator]
    if "verbose" in inspect.signature(as_onnx).parameters:
        return as_onnx(verbose=False)
    return as_onnx()


def export_onnx(policy: torch.nn.Module, env: G1RunEnv, out_dir: str | Path, name: str = "policy") -> tuple[Path, Path]:
    """Write <name>.onnx (input "obs" [batch, n_obs], output "actions") and <name>.json."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    model = _onnx_module(policy)
    model.to("cpu").eval()
    onnx_path = out / f"{name}.onnx"
    torch.onnx.export(
        model,
        model.get_dummy_inputs(),
        str(onnx_path),
        export_params=True,
        opset_version=18,
        input_names=model.input_names,
        output_names=model.output_names,
        dynamic_shapes={"x": {0: torch.export.Dim("batch")}},  # any batch size
        dynamo=True,
        verbose=False,
    )
    meta = metadata(env)
    _write_onnx_metadata(onnx_path, meta)
    json_path = out / f"{name}.json"
    json_path.write_text(json.dumps(meta, indent=2))
    return onnx_path, json_path


def _write_onnx_metadata(path: Path, meta: dict) -> None:
    """The same metadata inside the ONNX file (its metadata_props, one JSON value per key), so the model alone
    says how to drive a robot with it."""
    import onnx

    model = onnx.load(str(path))  # with the weights the exporter may have written beside it
    onnx.helper.set_model_props(model, {key: json.dumps(value) for key, value in meta.items()})
    onnx.save(model, str(path))  # one self-contained file: the policy is small
    stale = path.with_name(path.name + ".data")
    if stale.exists():
        stale.unlink()


def onnx_torch_difference(onnx_path: str | Path, policy: torch.nn.Module, obs: torch.Tensor) -> float:
    """Largest |ONNX - torch| over a batch of observations [B, n_obs] (onnxruntime on CPU)."""
    import onnxruntime as ort

    session = ort.InferenceSession(str(onnx_path), providers=["CPUExecutionProvider"])
    got = session.run(None, {session.get_inputs()[0].name: obs.numpy().astype(np.float32)})[0]
    with torch.inference_mode():
        want = policy(TensorDict({"policy": obs.float()}, batch_size=[len(obs)])).numpy()
    return float(np.abs(got - want).max())
