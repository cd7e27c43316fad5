"""`hybridopt export --format robot_rl`: the exported YAML, re-read and evaluated the way robot_rl's
TrajectoryManager does (names in file order, per-domain Bernstein curves over the half-periodic phase, the second
half made by its name-based sagittal reflector), reproduces our curves; the reflection equals our mirror map.

The loader below is written from robot_rl's trajectory_manager.py / sagittal_reflector.py (their behaviour, our
numpy code), independent of the exporter.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest
import yaml

from hybridopt.bezier import bezier_fit
from hybridopt.cli import main
from hybridopt.export.robot_rl import gait_document
from hybridopt.gaitlib import GaitData, GaitLibrary, LibraryHeader
from hybridopt.measured_outputs import measure_outputs, reference_points
from hybridopt.problem import load_problem
from hybridopt.viz.context import LibraryContext, open_context
from tests import ROOT


# ------------------------------------------------------------------------------ robot_rl's loader, re-done in numpy
def _swap(name: str) -> str:
    return name.replace("left", "\0").replace("right", "left").replace("\0", "right")


class RobotRLTrajectory:
    """What TrajectoryManager builds from one file: output names, coefficient tensors, durations, reflection."""

    def __init__(self, doc: dict) -> None:
        self.domains = doc["domain_sequence"]
        first = doc[self.domains[0]]["bezier_coeffs"]
        self.pos_names, self.vel_names = [], []
        for frame, axes in first["frames"].items():
            for axis in axes:
                self.pos_names.append(f"{frame}:{axis}")
                if "ori_w" not in axis:
                    self.vel_names.append(f"{frame}:{axis}")
        for joint in first["joints"]:
            self.pos_names.append(f"joint:{joint}")
            self.vel_names.append(f"joint:{joint}")
        self.T = np.array([doc[d]["T"][0] for d in self.domains])
        self.pos = np.array(
            [[self._coeffs(doc[d]["bezier_coeffs"], n, vel=False) for n in self.pos_names] for d in self.domains]
        )
        self.vel = np.array(
            [[self._coeffs(doc[d]["bezier_coeffs"], n, vel=True) for n in self.vel_names] for d in self.domains]
        )
        assert doc["type"] == "half_periodic"
        self.pos_all = np.concatenate([self.pos, np.einsum("ij,djk->dik", self._relabel(self.pos_names), self.pos)])
        self.vel_all = np.concatenate([self.vel, np.einsum("ij,djk->dik", self._relabel(self.vel_names), self.vel)])

    @staticmethod
    def _coeffs(bc: dict, name: str, vel: bool) -> list[float]:
        if name.startswith("joint:"):
            return bc["joint_vels" if vel else "joints"][name.split(":", 1)[1]]
        frame, axis = name.split(":", 1)
        return bc["frame_vels" if vel else "frames"][frame][axis]

    @staticmethod
    def _relabel(names: list[str]) -> np.ndarray:
        index = {n: i for i, n in enumerate(names)}
        R = np.zeros((len(names), len(names)))
        for i, n in enumerate(names):
            j = index.get(_swap(n), i)
            negate = n.endswith(("pos_y", "ori_x", "ori_z")) or "roll_joint" in n or "yaw_joint" in n
            R[i, j] = -1.0 if negate else 1.0
        return R

    def output(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        total, nd = self.T.sum(), len(self.T)
        bounds = np.cumsum(np.concatenate([[0.0], self.T, self.T]))
        dom = np.clip(np.searchsorted(bounds, t % (2 * total), side="left") - 1, 0, 2 * nd - 1)
        tau = np.clip((t % (2 * total)) / (2 * total), 0, 1)
        tau = np.where(tau >= 0.5, tau - 0.5, tau) / 0.5
        prev = np.concatenate([[0.0], np.cumsum(self.T)[:-1]])[dom % nd] / total
        s = np.clip((tau - prev) * total / np.concatenate([self.T, self.T])[dom], 0, 1)
        degree = self.pos.shape[-1] - 1
        k = np.arange(degree + 1)
        basis = np.array([math.comb(degree, i) for i in k]) * s[:, None] ** k * (1 - s[:, None]) ** (degree - k)
        return np.einsum("nd,nod->no", basis, self.pos_all[dom]), np.einsum("nd,nod->no", basis, self.vel_all[dom])


def _interior_times(T: np.ndarray, per_domain: int = 7) -> np.ndarray:
    """Times strictly inside each domain of the first half (both loaders agree there on the domain)."""
    starts = np.concatenate([[0.0], np.cumsum(T)[:-1]])
    return np.concatenate([a + T_d * np.linspace(0.05, 0.95, per_domain) for a, T_d in zip(starts, T, strict=True)])


# ------------------------------------------------------------------------------------------------ RABBIT (real)
def test_rabbit_run_export_round_trips_and_mirrors(tmp_path: Path, capsys):
    assert main(["export", str(ROOT / "library/rabbit_run.h5"), "--format", "robot_rl", "-o", str(tmp_path)]) == 0
    assert "nothing fitted" in capsys.readouterr().out
    ctx = open_context(ROOT / "library/rabbit_run.h5")
    files = sorted(tmp_path.glob("*.yaml"))
    assert len(files) == len(ctx.library.names)
    model, mirror = ctx.robot.model, ctx.robot.mirror
    for name in ctx.library.names:
        gait = ctx.library.gait(name)
        doc = yaml.safe_load((tmp_path / f"rabbit_run_{name}.yaml").read_text())
        assert doc["conditioner"] == [gait.speed] and doc["domain_sequence"] == gait.domains
        assert doc["single_support"]["contact_bodies"] == ["left_tibia"] and doc["flight"]["contact_bodies"] == []
        traj = RobotRLTrajectory(doc)
        joints = [n.split(":", 1)[1] for n in traj.pos_names]
        assert joints == ["left_hip", "left_knee", "right_hip", "right_knee"]
        t = _interior_times(gait.domain_durations)
        y, ydot = gait.desired(t / gait.step_duration)
        pos, vel = traj.output(t)
        assert np.abs(pos - y).max() < 1e-6 and np.abs(vel - ydot).max() < 1e-6
        # second half: their reflection of the curves == our mirror map applied to our first half
        pos2, vel2 = traj.output(t + gait.step_duration)
        for i, joint in enumerate(joints):
            iq = model.idx_qs[model.getJointId(joint)]
            partner = next(j for j, n in enumerate(joints) if model.idx_qs[model.getJointId(n)] == mirror.q_perm[iq])
            assert np.abs(pos2[:, i] - mirror.q_sign[iq] * y[:, partner]).max() < 1e-6
            assert np.abs(vel2[:, i] - mirror.q_sign[iq] * ydot[:, partner]).max() < 1e-6
        # the half-periodic motion is continuous where the halves meet (our periodicity, seen through their loader)
        a, _ = traj.output(np.array([gait.step_duration - 1e-9, gait.step_duration + 1e-9]))
        assert np.abs(a[0] - a[1]).max() < 1e-5


# ------------------------------------------------------------------- G1 (synthetic): positions, rpy → quaternions
G1_PROBLEM = """
name: g1_export_test
robot: robot.yaml
stance: left_foot
mirror: true
domains:
  - {name: single_support, contacts: [left_foot], intervals: 8, duration: [0.1, 0.4],
     exit: {guard: liftoff, contact: left_foot, reset: identity}}
  - {name: flight, contacts: [], intervals: 6, duration: [0.04, 0.2],
     exit: {guard: touchdown, contact: right_foot, reset: impact}}
outputs:
  degree: 5
  list:
    - {kind: com, axis: x}
    - {kind: com, axis: y}
    - {kind: com, axis: z}
    - {kind: frame_rpy, frame: pelvis, angle: roll}
    - {kind: frame_rpy, frame: pelvis, angle: pitch}
    - {kind: frame_rpy, frame: pelvis, angle: yaw}
    - {kind: frame_position, frame: right_sole, axis: x}
    - {kind: frame_position, frame: right_sole, axis: y}
    - {kind: frame_position, frame: right_sole, axis: z}
    - {kind: frame_position, frame: left_sole, axis: x}
    - {kind: frame_position, frame: left_sole, axis: y}
    - {kind: frame_position, frame: left_sole, axis: z}
    - {kind: joint, joint: waist_yaw_joint}
    - {kind: joint, joint: left_hip_roll_joint}
    - {kind: joint, joint: right_hip_roll_joint}
    - {kind: joint, joint: left_knee_joint}
    - {kind: joint, joint: right_knee_joint}
speeds: [2.0]
"""


def _synthetic_g1(g1, problem_text: str) -> LibraryContext:
    """A smooth made-up G1 motion (base yawed 0.3 rad) whose outputs are measured with Pinocchio and fitted."""
    robot_file = ROOT / "robots/g1/robot.yaml"
    problem = load_problem(robot_file.parent / "__stored_problem__.yaml", text=problem_text)
    T = np.array([0.2, 0.1])
    t = np.concatenate([np.linspace(0, T[0], 9), np.linspace(T[0], T.sum(), 7)])
    domain_index = np.array([0] * 9 + [1] * 7)
    q = np.tile(g1.neutral(), (len(t), 1))
    rng = np.random.default_rng(0)
    phase = rng.uniform(0, 2 * np.pi, g1.nq)
    q[:, 7:] += 0.2 * np.sin(6 * t[:, None] + phase[None, 7:])
    q[:, 0], q[:, 2] = 2.0 * t, 0.75 + 0.02 * np.sin(10 * t)
    for k, tk in enumerate(t):
        q[k, 3:7] = pin.Quaternion(pin.rpy.rpyToMatrix(0.05 * np.sin(8 * tk), 0.1, 0.3 + 0.5 * tk)).coeffs()
    held = [d.contacts for d in problem.system.domains]
    refs = reference_points(g1, "left_foot", q, domain_index, held)
    y = np.array([measure_outputs(g1, problem.outputs, q[k], refs[k]) for k in range(len(t))])
    starts = np.concatenate([[0.0], np.cumsum(T)])
    masks = [domain_index == d for d in range(2)]
    bezier = np.stack([bezier_fit((t[m] - starts[d]) / T[d], y[m], 5) for d, m in enumerate(masks)])
    data = GaitData(
        speed=2.0,
        step_length=0.6,
        step_duration=float(T.sum()),
        domains=["single_support", "flight"],
        domain_durations=T,
        bezier=bezier,
        converged=True,
        solver_status="synthetic",
        iterations=0,
        solve_time_s=0.0,
        objective=0.0,
        max_constraint_violation=0.0,
        t=t,
        domain_index=domain_index,
        q=q,
        outputs=y,
    )
    header = LibraryHeader(
        robot="g1",
        robot_model_sha256=g1.model_sha256,
        hybridopt_version="test",
        problem_yaml=problem_text,
        joint_names=g1.joint_names,
        actuated_v_index=g1.actuated_v_index,
        output_names=[o.name for o in problem.outputs],
        output_kinds=[o.kind for o in problem.outputs],
    )
    return LibraryContext(GaitLibrary(header, {"v2_000": data}), g1, problem, Path("synthetic_g1.h5"))


def _their_yaw_inverse(R: np.ndarray) -> np.ndarray:
    """isaaclab's yaw_quat(quat_inv(q)) as a matrix, from the quaternion (w, x, y, z) formula."""
    x, y, z, w = pin.Quaternion(R.T).coeffs()
    yaw = math.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
    return pin.rpy.rpyToMatrix(0, 0, yaw)


def test_g1_positions_exact_quaternions_fitted(g1):
    ctx = _synthetic_g1(g1, G1_PROBLEM)
    gait = ctx.library.gait("v2_000")
    doc, errors = gait_document(ctx, gait)
    doc = yaml.safe_load(yaml.safe_dump(doc, sort_keys=False))
    traj = RobotRLTrajectory(doc)
    assert doc["single_support"]["ref_frame"] == "left_ankle_roll_link"
    assert doc["hybridopt"]["frame_definitions"]["left_sole"]["parent"] == "left_ankle_roll_link"
    assert {"com:pos_x", "pelvis:ori_w", "right_sole:pos_z", "joint:waist_yaw_joint"} <= set(traj.pos_names)
    assert "pelvis:ori_w" not in traj.vel_names

    # their reference: stance ankle body origin where single support began, yaw-aligned
    pin.framesForwardKinematics(g1.model, g1.data, gait.q[0])
    body = g1.data.oMf[g1.model.getFrameId("left_ankle_roll_link")]
    sole = g1.data.oMf[g1.model.getFrameId("left_sole")]
    A = _their_yaw_inverse(body.rotation)
    assert abs(math.atan2(A[1, 0], A[0, 0])) > 0.1  # the test means something only with a real yaw
    t = _interior_times(gait.domain_durations)
    y, ydot = gait.desired(t / gait.step_duration)
    pos, vel = traj.output(t)
    outputs = ctx.problem.outputs  # find outputs by what they are (default output names are not fixed)

    def index(kind: str, frame: str = "", axis: str = "", angle: str = "", joint: str = "") -> int:
        return next(
            i
            for i, o in enumerate(outputs)
            if (o.kind, o.frame, o.axis, o.angle, o.joint) == (kind, frame, axis, angle, joint)
        )

    col = {n: traj.pos_names.index(n) for n in traj.pos_names}
    vcol = {n: traj.vel_names.index(n) for n in traj.vel_names}
    for frame in ("com", "right_sole", "left_sole"):
        kind = "com" if frame == "com" else "frame_position"
        idx = [index(kind, "" if frame == "com" else frame, axis=a) for a in "xyz"]
        expected = (y[:, idx] + (sole.translation - body.translation)) @ A.T
        expected_v = ydot[:, idx] @ A.T
        got = pos[:, [col[f"{frame}:pos_{a}"] for a in "xyz"]]
        got_v = vel[:, [vcol[f"{frame}:pos_{a}"] for a in "xyz"]]
        assert np.abs(got - expected).max() < 1e-6, frame
        assert np.abs(got_v - expected_v).max() < 1e-6, frame
    for joint in ("waist_yaw_joint", "left_knee_joint"):
        assert np.abs(pos[:, col[f"joint:{joint}"]] - y[:, index("joint", joint=joint)]).max() < 1e-6

    # orientation: fitted; compare with the exact yaw-aligned quaternion of our rpy curves
    rpy = y[:, [index("frame_rpy", "pelvis", angle=a) for a in ("roll", "pitch", "yaw")]]
    exact = np.array([pin.Quaternion(A @ pin.rpy.rpyToMatrix(*r)).coeffs() for r in rpy])
    fitted = pos[:, [col[f"pelvis:ori_{a}"] for a in "xyzw"]]
    exact *= np.sign(np.sum(exact * fitted, axis=1))[:, None]
    q_err = np.abs(fitted - exact).max()
    assert q_err <= errors["quaternion"] + 1e-9 and errors["quaternion"] < 1e-3
    assert doc["hybridopt"]["fit_error"]["quaternion"] == pytest.approx(errors["quaternion"])

    # second half: their name-based reflection == the G1's mirror map for joints (roll/yaw flip), and the sagittal
    # reflection for frames: (x, -y, z) positions, (-x, y, -z, w) quaternions
    pos2, _ = traj.output(t + gait.step_duration)
    model = g1.model
    for name in [n for n in traj.pos_names if n.startswith("joint:")]:
        iq = model.idx_qs[model.getJointId(name[6:])]
        partner = next(
            n
            for n in traj.pos_names
            if n.startswith("joint:") and model.idx_qs[model.getJointId(n[6:])] == g1.mirror.q_perm[iq]
        )
        assert np.abs(pos2[:, col[name]] - g1.mirror.q_sign[iq] * pos[:, col[partner]]).max() < 1e-9, name
    for frame, partner in (("right_sole", "left_sole"), ("com", "com")):
        for axis, sign in (("pos_x", 1), ("pos_y", -1), ("pos_z", 1)):
            assert np.abs(pos2[:, col[f"{frame}:{axis}"]] - sign * pos[:, col[f"{partner}:{axis}"]]).max() < 1e-9
    for axis, sign in (("ori_x", -1), ("ori_y", 1), ("ori_z", -1), ("ori_w", 1)):
        assert np.abs(pos2[:, col[f"pelvis:{axis}"]] - sign * pos[:, col[f"pelvis:{axis}"]]).max() < 1e-9


def test_export_refuses_a_one_sided_output(g1):
    """robot_rl leaves a name without its left/right partner unswapped, which is not our mirror: refuse it."""
    text = G1_PROBLEM.replace("    - {kind: joint, joint: right_knee_joint}\n", "")
    ctx = _synthetic_g1(g1, text)
    with pytest.raises(ValueError, match="left_knee_joint"):
        gait_document(ctx, ctx.library.gait("v2_000"))
