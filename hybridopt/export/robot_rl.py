"""Export to the trajectory format of the CLF-RL authors' trainer (github.com/Zolkin1/robot_rl: its
``trajectory_manager.py`` reads one YAML file per trajectory, ``library_manager.py`` a folder of them sorted by
``conditioner[0]``, and ``sagittal_reflector.py`` makes the second half of a ``half_periodic`` trajectory).

One file per gait::

    name, domain_sequence, type: half_periodic, conditioner: [speed]
    <domain>: T: [duration], spline_order, contact_bodies, contact_frames, ref_frame, ref_frame_domain,
              bezier_coeffs: {frames: {frame: {pos_x.., ori_w, ori_x..}}, frame_vels: {frame: {pos_x.., ori_x..}},
                              joints: {joint: [...]}, joint_vels: {joint: [...]}}

Every curve is a Bézier curve in its domain's own phase s ∈ [0, 1], with the same outputs in every domain.
Velocity curves are Bézier curves of their own (their loader evaluates them like positions). The consumer mirrors
the stored (left-stance) step for the second half by name: swap ``left``/``right``, negate ``pos_y``, ``ori_x``,
``ori_z`` and joints named ``*roll_joint*``/``*yaw_joint*``. That is our sagittal mirror (points (x, −y, z),
quaternions (−x, y, −z, w), angular velocity (−ωx, ωy, −ωz)) only if the robot's mirror map agrees joint by joint,
so the export checks it and refuses a robot where it does not.

Their consumer measures positions from the origin of the stance *body* (``ref_frame``, a URDF link), in axes turned
by the yaw of that body when the domain began; ours are measured from the stance *contact frame* (e.g. the sole,
35 mm under the G1's ankle link) in world axes. Both references are fixed during a domain, so the conversion is a
constant offset and a constant rotation about z: ``p' = Rz(−ψ)(p + c)``, applied to Bézier coefficients.

What is exact (the round-trip test holds it to 1e-6; it is exact to rounding): joint curves; positions (COM and
frames) after that affine map; all their velocity curves: dy/dt of a degree-M Bézier curve is a degree-(M−1) curve,
raised to degree M without change (degree elevation). What is fitted: our orientation outputs are roll/pitch/yaw,
theirs unit quaternions (yaw-aligned like the positions) and angular velocities (world axes, yaw-aligned); neither
is a polynomial of the Bézier rpy curves, so both are least-squares Bézier fits (``bezier_fit``) to samples of the
exact values along our curves, per domain. The largest fit error of each gait is reported (``ExportResult``) and
written into the file under ``hybridopt.fit_error``; the fitted quaternion is not exactly of unit norm.

Frames keep our model's names: a frame that is not a URDF link (the G1's ``left_sole``) is described under
``hybridopt.frame_definitions`` (parent link and offset) for a consumer that must add it. The COM is frame ``com``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pinocchio as pin
import yaml

import hybridopt
from hybridopt.bezier import bezier_derivative_eval, bezier_eval, bezier_fit
from hybridopt.gaitlib import Gait
from hybridopt.viz.context import LibraryContext, open_context

AXES = ("x", "y", "z")
ANGLES = ("roll", "pitch", "yaw")
NEGATED_SUFFIXES = ("pos_y", "ori_x", "ori_z")  # their reflection rules (sagittal_reflector.py)
NEGATED_JOINT_KEYWORDS = ("roll_joint", "yaw_joint")
FIT_SAMPLES = 41  # samples per domain the quaternion and angular-velocity curves are fitted to
CHECK_SAMPLES = 201  # samples per domain the fit error is measured at
RESERVED = {"name", "domain_sequence", "type", "conditioner", "hybridopt"}


def their_swap(name: str) -> str:
    """Their left/right relabelling of a name (every ``left`` ↔ ``right``)."""
    return name.replace("left", "\0").replace("right", "left").replace("\0", "right")


def their_joint_sign(joint: str) -> float:
    return -1.0 if any(k in joint for k in NEGATED_JOINT_KEYWORDS) else 1.0


def elevate(coeffs: np.ndarray) -> np.ndarray:
    """The same curves one degree higher (exact): b'_i = (i/(n+1)) b_{i−1} + (1 − i/(n+1)) b_i."""
    c = np.asarray(coeffs, dtype=float)
    n = c.shape[-1] - 1
    out = np.zeros((*c.shape[:-1], n + 2))
    out[..., 0], out[..., -1] = c[..., 0], c[..., -1]
    for i in range(1, n + 1):
        out[..., i] = i / (n + 1) * c[..., i - 1] + (1 - i / (n + 1)) * c[..., i]
    return out


def velocity_coeffs(coeffs: np.ndarray, duration: float) -> np.ndarray:
    """Degree-M coefficients of dy/dt = (dy/ds) / T of degree-M curves: M Δc / T, elevated back to degree M."""
    c = np.asarray(coeffs, dtype=float)
    degree = c.shape[-1] - 1
    if degree == 0:
        return np.zeros_like(c)
    return elevate(degree * np.diff(c, axis=-1) / duration)


def world_angular_velocity(rpy: np.ndarray, rpy_dot: np.ndarray) -> np.ndarray:
    """ω in world axes [n, 3] of R = Rz(y) Ry(p) Rx(r) (pinocchio's rpy) moving at rates rpy_dot [n, 3]."""
    _, p, y = rpy.T  # ω does not depend on the roll angle itself
    rd, pd, yd = rpy_dot.T
    cp, sp, cy, sy = np.cos(p), np.sin(p), np.cos(y), np.sin(y)
    return np.stack([rd * cp * cy - pd * sy, rd * cp * sy + pd * cy, yd - rd * sp], axis=1)


def yaw_alignment(R: np.ndarray) -> np.ndarray:
    """Rz(yaw of R⁻¹): what their consumer applies (isaaclab ``yaw_quat(quat_inv(q_ref))``) to every output."""
    yaw = math.atan2(R[0, 1], R[0, 0])
    return pin.rpy.rpyToMatrix(0.0, 0.0, yaw)


@dataclass
class _Layout:
    """Our outputs grouped the way their file is: joints, positions per frame (COM as ``com``), rpy per frame."""

    joints: list[tuple[str, int]] = field(default_factory=list)
    positions: dict[str, dict[str, int]] = field(default_factory=dict)
    orientations: dict[str, dict[str, int]] = field(default_factory=dict)

    @classmethod
    def of(cls, ctx: LibraryContext) -> _Layout:
        layout = cls()
        for i, out in enumerate(ctx.problem.outputs):
            if out.kind == "joint":
                layout.joints.append((out.joint, i))
            elif out.kind in ("com", "frame_position"):
                layout.positions.setdefault("com" if out.kind == "com" else out.frame, {})[out.axis] = i
            elif out.kind == "frame_rpy":
                layout.orientations.setdefault(out.frame, {})[out.angle] = i
            else:
                raise ValueError(f"output {out.name!r}: kind {out.kind!r} has no robot_rl equivalent")
        for frame, angles in layout.orientations.items():
            if set(angles) != set(ANGLES):
                raise ValueError(
                    f"frame {frame!r}: a quaternion needs roll, pitch and yaw outputs, the problem has {sorted(angles)}"
                )
        return layout

    @property
    def frames(self) -> list[str]:
        return list(dict.fromkeys([*self.positions, *self.orientations]))


def check_reflection(ctx: LibraryContext, layout: _Layout) -> None:
    """Their name-based mirror must be our robot's mirror map: same partner and sign for every joint, and every
    left/right frame exported together with its partner (their reflector leaves an unpaired name unswapped)."""
    robot, model = ctx.robot, ctx.robot.model
    exported = {j for j, _ in layout.joints}
    by_q = {int(model.idx_qs[j]): model.names[j] for j in range(1, model.njoints) if model.nqs[j] == 1}
    for joint, _ in layout.joints:
        iq = model.idx_qs[model.getJointId(joint)]
        ours = by_q[int(robot.mirror.q_perm[iq])]
        theirs = their_swap(joint) if their_swap(joint) in exported else joint
        if (ours, float(robot.mirror.q_sign[iq])) != (theirs, their_joint_sign(joint)):
            raise ValueError(
                f"joint {joint!r}: robot_rl would mirror it to {their_joint_sign(joint):+.0f}·{theirs}, "
                f"the robot's mirror map says {robot.mirror.q_sign[iq]:+.0f}·{ours}"
            )
    frames = set(layout.frames)
    for frame in frames:
        partner = their_swap(frame)
        if partner != frame and partner not in frames:
            raise ValueError(f"frame {frame!r} is exported without its mirror partner {partner!r}")


def _references(ctx: LibraryContext, gait: Gait) -> list[tuple[int, int]]:
    """(reference node, reference domain) per domain: the stance contact where the latest domain holding it began
    (hybridopt.measured_outputs.reference_points)."""
    g, stance = gait.data, ctx.problem.stance_contact
    refs, current = [], None
    for d in range(len(g.domains)):
        if stance in ctx.held(d):
            current = (int(np.flatnonzero(g.domain_index == d)[0]), d)
        if current is None:
            raise ValueError(f"gait {gait.name!r}: the stance contact {stance!r} is not held in the first domain")
        refs.append(current)
    return refs


def _quaternion_curves(
    rpy_coeffs: np.ndarray, duration: float, A: np.ndarray, degree: int, previous: np.ndarray | None
) -> tuple[np.ndarray, np.ndarray, float, float, np.ndarray]:
    """Fitted (quaternion [4, M+1] x,y,z,w, angular velocity [3, M+1], quaternion error, ω error, last quaternion)
    of one frame in one domain. Samples keep one hemisphere (q and −q are the same rotation) across domains."""

    def exact(s: np.ndarray, prev: np.ndarray | None) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
        rpy = bezier_eval(rpy_coeffs, s)
        rpy_dot = bezier_derivative_eval(rpy_coeffs, s) / duration
        quats = np.array([pin.Quaternion(A @ pin.rpy.rpyToMatrix(*angles)).coeffs() for angles in rpy])
        for k in range(len(quats)):
            ref = prev if k == 0 else quats[k - 1]
            if (ref is None and quats[k, 3] < 0) or (ref is not None and quats[k] @ ref < 0):
                quats[k] = -quats[k]
        return quats, world_angular_velocity(rpy, rpy_dot) @ A.T, prev

    s_fit, s_check = np.linspace(0.0, 1.0, FIT_SAMPLES), np.linspace(0.0, 1.0, CHECK_SAMPLES)
    quats, omega, _ = exact(s_fit, previous)
    q_coeffs, w_coeffs = bezier_fit(s_fit, quats, degree), bezier_fit(s_fit, omega, degree)
    quats_check, omega_check, _ = exact(s_check, previous)
    q_err = float(np.abs(bezier_eval(q_coeffs, s_check) - quats_check).max())
    w_err = float(np.abs(bezier_eval(w_coeffs, s_check) - omega_check).max())
    return q_coeffs, w_coeffs, q_err, w_err, quats[-1]


def _floats(values: np.ndarray) -> list[float]:
    return [float(v) for v in values]


def gait_document(ctx: LibraryContext, gait: Gait, name: str | None = None) -> tuple[dict, dict[str, float]]:
    """The robot_rl YAML mapping of one gait and its fit errors ({"quaternion": …, "angular_velocity": …})."""
    g, robot, model = gait.data, ctx.robot, ctx.robot.model
    if g.q is None:
        raise ValueError(f"gait {gait.name!r} has no node data: export stored gaits, not interpolated ones")
    layout = _Layout.of(ctx)
    half = ctx.problem.system.mirror  # a mirrored step is half a period; otherwise the step is the period
    if half:
        check_reflection(ctx, layout)
    degree = g.bezier.shape[-1] - 1
    stance = robot.contact(ctx.problem.stance_contact)
    body_frame = model.getFrameId(stance.body)
    data = model.createData()
    clash = RESERVED & set(g.domains)
    if clash:
        raise ValueError(f"domain names {sorted(clash)} collide with robot_rl's top-level keys")
    doc: dict = {
        "name": name or gait.name,
        "domain_sequence": list(g.domains),
        "type": "half_periodic" if half else "periodic",
        "conditioner": [float(g.speed)],
    }
    errors = {"quaternion": 0.0, "angular_velocity": 0.0}
    last_quat: dict[str, np.ndarray | None] = dict.fromkeys(layout.orientations)
    references = _references(ctx, gait)
    for d, (domain, T) in enumerate(zip(g.domains, g.domain_durations, strict=True)):
        ref_node, ref_domain = references[d]
        pin.framesForwardKinematics(model, data, g.q[ref_node])
        A = yaw_alignment(data.oMf[body_frame].rotation)
        offset = data.oMf[stance.frame_id].translation - data.oMf[body_frame].translation
        coeffs = np.asarray(g.bezier[d], dtype=float)
        frames: dict[str, dict[str, list[float]]] = {}
        frame_vels: dict[str, dict[str, list[float]]] = {}
        for frame in layout.frames:
            frames[frame], frame_vels[frame] = {}, {}
            axes = layout.positions.get(frame, {})
            if axes:
                P = np.zeros((3, degree + 1))
                for a, i in axes.items():
                    P[AXES.index(a)] = coeffs[i]
                missing = [a for a in AXES if a not in axes]
                if missing and not np.allclose(A, np.eye(3), atol=1e-12):
                    raise ValueError(f"frame {frame!r}: turning positions by the stance yaw needs x, y and z")
                P_out = A @ (P + offset[:, None])  # constant offset: adds to every coefficient (Σ Bernstein = 1)
                V_out = A @ velocity_coeffs(P, float(T))
                for a in (a for a in AXES if a in axes):
                    frames[frame][f"pos_{a}"] = _floats(P_out[AXES.index(a)])
                    frame_vels[frame][f"pos_{a}"] = _floats(V_out[AXES.index(a)])
            if frame in layout.orientations:
                rows = [layout.orientations[frame][angle] for angle in ANGLES]
                q_c, w_c, q_err, w_err, last_quat[frame] = _quaternion_curves(
                    coeffs[rows], float(T), A, degree, last_quat[frame]
                )
                errors["quaternion"] = max(errors["quaternion"], q_err)
                errors["angular_velocity"] = max(errors["angular_velocity"], w_err)
                frames[frame]["ori_w"] = _floats(q_c[3])
                for k, a in enumerate(AXES):
                    frames[frame][f"ori_{a}"] = _floats(q_c[k])
                    frame_vels[frame][f"ori_{a}"] = _floats(w_c[k])
        joints = {joint: _floats(coeffs[i]) for joint, i in layout.joints}
        joint_vels = {joint: _floats(velocity_coeffs(coeffs[i], float(T))) for joint, i in layout.joints}
        held = [robot.contact(c) for c in ctx.held(d)]
        doc[domain] = {
            "T": [float(T)],
            "spline_order": int(degree),
            "contact_bodies": [c.body for c in held],
            "contact_frames": [c.frame for c in held],
            "ref_frame": stance.body,
            "ref_frame_domain": g.domains[ref_domain],
            "bezier_coeffs": {"frames": frames, "frame_vels": frame_vels, "joints": joints, "joint_vels": joint_vels},
        }
    doc["hybridopt"] = _provenance(ctx, gait, layout, errors)
    return doc, errors


def _provenance(ctx: LibraryContext, gait: Gait, layout: _Layout, errors: dict[str, float]) -> dict:
    """Where the file came from and what in it is exact; their loader ignores keys it does not know."""
    model = ctx.robot.model
    definitions = {}
    for frame in layout.frames:
        if frame == "com" or not model.existFrame(frame):
            continue
        f = model.frames[model.getFrameId(frame)]
        if f.type != pin.FrameType.BODY:
            parent = model.frames[f.parentFrame]
            placement = parent.placement.actInv(f.placement)
            definitions[frame] = {
                "parent": parent.name,
                "translation": _floats(placement.translation),
                "rpy": _floats(pin.rpy.matrixToRpy(placement.rotation)),
            }
    header = ctx.library.header
    return {
        "library": ctx.path.name,
        "gait": gait.name,
        "robot": header.robot,
        "robot_model_sha256": header.robot_model_sha256,
        "hybridopt_version": hybridopt.__version__,
        "exact": "joints, positions (stance-body origin, yaw-aligned), every velocity curve",
        "fitted": "quaternions (ori_*) and angular velocities (frame_vels ori_*)" if layout.orientations else "none",
        "fit_error": {k: float(v) for k, v in errors.items()},
        "frame_definitions": definitions,
    }


@dataclass
class ExportResult:
    paths: list[Path]
    fit_errors: dict[str, dict[str, float]]  # gait → {"quaternion": …, "angular_velocity": …}
    fitted: bool  # whether any curve is fitted (the problem has orientation outputs)

    def summary(self) -> str:
        head = f"{len(self.paths)} trajectories; joint and position curves and their velocities exact"
        if not self.fitted:
            return head + "; nothing fitted (no orientation outputs)"
        q = max(e["quaternion"] for e in self.fit_errors.values())
        w = max(e["angular_velocity"] for e in self.fit_errors.values())
        return f"{head}; fitted: quaternion error <= {q:.1e}, angular velocity error <= {w:.1e} rad/s"


def export_context(ctx: LibraryContext, out_dir: str | Path) -> ExportResult:
    """Write ``<library stem>_<gait>.yaml`` for every gait of the library into ``out_dir``."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    paths, errors = [], {}
    for name in ctx.library.names:
        title = f"{ctx.path.stem}_{name}"
        doc, errors[name] = gait_document(ctx, ctx.library.gait(name), title)
        path = out / f"{title}.yaml"
        path.write_text(yaml.safe_dump(doc, sort_keys=False, default_flow_style=None, width=120), encoding="utf-8")
        paths.append(path)
    return ExportResult(paths, errors, fitted=bool(_Layout.of(ctx).orientations))


def export_library(path: str | Path, out_dir: str | Path, robot_file: str | Path | None = None) -> ExportResult:
    return export_context(open_context(path, robot_file), out_dir)
