"""The independent physics checks of one gait: each recomputes what the optimizer claims without the CasADi graph
that produced it, and records a metric and, beyond its tolerance, a failure.

Dynamics are recomputed with Pinocchio's numeric RNEA (and MuJoCo's ``mj_inverse`` where the robot has a MuJoCo
model), the impact with its closed form, the outputs with Pinocchio's kinematics; contacts, limits, periodicity,
landings, flight and self-collision are checked node by node.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import pinocchio as pin

from hybridopt.bezier import bezier_eval
from hybridopt.gaitlib import Gait
from hybridopt.hybrid import plastic_impact_velocity
from hybridopt.landing import landings, peak_normal_force_bw
from hybridopt.measured_outputs import measure_outputs, reference_points
from hybridopt.model.collision import SelfCollision
from hybridopt.model.robot import Robot
from hybridopt.problem import ProblemConfig


@dataclass(frozen=True)
class Tolerances:
    dynamics: float = 1e-6  # N m (or N), absolute
    mujoco_relative: float = 1e-3  # of the torque scale
    periodicity: float = 1e-6
    bezier: float = 1e-6  # imposed outputs
    fitted_curve: float = 5e-3  # m / rad: outputs whose curve is a least-squares fit (a domain's fitted_outputs)
    contact_drift: float = 1e-6  # m / rad: a held contact's motion over its domain
    force_margin: float = -1e-6  # N: friction / CoP margins may not be negative beyond this
    ground: float = -1e-6  # m
    min_flight: float = 0.0  # s
    flight_clearance: float = 0.0  # m: both feet strictly above the ground at the flight's interior nodes
    ballistic_velocity: float = 0.05  # m/s: COM velocity change in flight vs g·T
    angular_momentum: float = 0.2  # N m s: centroidal angular momentum drift in flight
    # m: links may penetrate each other by at most this (robot.yaml's collision.tolerance replaces it)
    self_collision: float | None = None


@dataclass
class GaitCheck:
    name: str
    speed: float
    metrics: dict[str, float] = field(default_factory=dict)
    failures: list[str] = field(default_factory=list)
    labels: dict[str, str] = field(default_factory=dict)  # text columns, e.g. the closest pair of links

    @property
    def ok(self) -> bool:
        return not self.failures


def _fext_world(robot: Robot, q: np.ndarray, wrenches: np.ndarray, points: np.ndarray) -> list[pin.Force]:
    """World-aligned wrenches about contact points as Pinocchio's per-joint external forces."""
    model, data = robot.model, robot.data
    pin.framesForwardKinematics(model, data, q)
    fext = [pin.Force.Zero() for _ in range(model.njoints)]
    for j, contact in enumerate(robot.contacts):
        f, m = wrenches[j, :3], wrenches[j, 3:]
        if not np.any(wrenches[j]):
            continue
        world = pin.Force(f, m + np.cross(points[j], f))
        fext[contact.parent_joint] += data.oMi[contact.parent_joint].actInv(world)
    return fext


def _contact_rows(robot: Robot, name: str) -> tuple[str, list[int]]:
    contact = robot.contact(name)
    planar = robot.spec.plane == "xz"
    if contact.spec.kind == "patch":
        return "local", [0, 1, 2, 3, 4, 5]
    return "world", [0, 2] if planar else [0, 1, 2]


def _jacobian(robot: Robot, q: np.ndarray, name: str) -> np.ndarray:
    model, data = robot.model, robot.data
    ref, rows = _contact_rows(robot, name)
    pin.computeJointJacobians(model, data, q)
    pin.updateFramePlacements(model, data)
    frame = robot.contact(name).frame_id
    return pin.getFrameJacobian(model, data, frame, pin.LOCAL if ref == "local" else pin.LOCAL_WORLD_ALIGNED)[rows]


def check_gait(
    robot: Robot,
    problem: ProblemConfig,
    gait: Gait,
    tol: Tolerances = Tolerances(),
    mujoco_model=None,
    collision: SelfCollision | None = None,
) -> GaitCheck:
    model, data = robot.model, robot.data
    g = gait.data
    check = GaitCheck(gait.name, g.speed)
    metric = check.metrics
    held = [d.contacts for d in problem.system.domains]
    names = list(g.contact_names)

    # dynamics: RNEA(q, v, a) − Bτ − Σ Jᵀw with Pinocchio's numeric algorithms
    residual = 0.0
    for k in range(len(g.t)):
        fext = _fext_world(robot, g.q[k], g.contact_wrench[k], g.contact_point[k])
        tau = pin.rnea(model, data, g.q[k], g.v[k], g.a[k], fext)
        residual = max(residual, float(np.abs(tau - robot.B @ g.tau[k]).max()))
    metric["dynamics_residual"] = residual
    if residual > tol.dynamics:
        check.failures.append(f"dynamics residual {residual:.2e} > {tol.dynamics:.0e}")
    if mujoco_model is not None:
        metric["mujoco_residual"] = _mujoco_residual(robot, mujoco_model, g)
        if metric["mujoco_residual"] > tol.mujoco_relative:
            check.failures.append(
                f"MuJoCo inverse-dynamics residual {metric['mujoco_residual']:.2e} of the torque scale"
            )

    # held contacts do not move; free contacts stay above the ground; wrench margins
    drift, slip, margin, ground = 0.0, 0.0, np.inf, np.inf
    for k in range(len(g.t)):
        d = int(g.domain_index[k])
        pin.framesForwardKinematics(model, data, g.q[k])
        for j, name in enumerate(names):
            contact = robot.contact(name)
            placement = data.oMf[contact.frame_id]
            if name in held[d]:
                first = int(np.flatnonzero(g.domain_index == d)[0])
                pin.framesForwardKinematics(model, data, g.q[first])
                start = data.oMf[contact.frame_id].copy()
                pin.framesForwardKinematics(model, data, g.q[k])
                if contact.spec.kind == "patch":
                    delta = pin.log6(start.actInv(placement)).vector
                else:  # a point contact may rotate about its point
                    delta = placement.translation - start.translation
                drift = max(drift, float(np.abs(delta).max()))
                pin.forwardKinematics(model, data, g.q[k], g.v[k])
                ref, rows = _contact_rows(robot, name)
                twist = pin.getFrameVelocity(
                    model, data, contact.frame_id, pin.LOCAL if ref == "local" else pin.LOCAL_WORLD_ALIGNED
                )
                slip = max(slip, float(np.abs(twist.vector[rows]).max()))
                pin.framesForwardKinematics(model, data, g.q[k])
                margin = min(margin, _wrench_margin(robot, name, placement.rotation, g.contact_wrench[k, j]))
            else:
                corners = contact.corners if contact.spec.kind == "patch" else np.zeros((1, 3))
                heights = [(placement.act(c))[2] for c in corners]
                if not (k == 0 or int(g.domain_index[k - 1]) != d):  # a take-off/impact node may touch
                    ground = min(ground, float(min(heights)))
    metric["contact_drift"] = drift
    metric["contact_velocity"] = slip  # J_c v at the nodes: not constrained, so this is the integration error
    metric["force_margin"] = margin
    metric["min_free_height"] = ground if np.isfinite(ground) else 0.0
    if drift > tol.contact_drift:
        check.failures.append(f"held contact moved by {drift:.2e}")
    if margin < tol.force_margin:
        check.failures.append(f"contact wrench outside its cone/patch by {-margin:.2e} N")
    if ground < tol.ground:
        check.failures.append(f"a free contact is {-ground:.2e} m below the ground")

    # limits
    torque_ratio = float(np.max(np.abs(g.tau) / robot.effort_limit))
    metric["torque_ratio"] = torque_ratio
    if torque_ratio > 1 + 1e-6:
        check.failures.append(f"torque at {100 * torque_ratio:.1f}% of its limit")
    joints_q = [model.idx_qs[model.getJointId(n)] for n in robot.joint_names]
    lo, hi = robot.q_lower[joints_q], robot.q_upper[joints_q]
    excess = float(np.max(np.maximum(g.q[:, joints_q] - hi, lo - g.q[:, joints_q])))
    metric["joint_limit_excess"] = max(excess, 0.0)
    if excess > 1e-6:
        check.failures.append(f"joint limit exceeded by {excess:.2e} rad")
    # an optimizer's exploit rather than a gait: a joint resting on its limit through a whole domain (a standing
    # pose, speed 0, may lock a knee straight: that is no exploit)
    margin_to_limit = np.minimum(g.q[:, joints_q] - lo, hi - g.q[:, joints_q])
    for d, name in enumerate(g.domains if g.speed > 0 else []):
        nodes = g.domain_index == d
        if not np.any(nodes):
            continue
        pinned = np.flatnonzero(np.all(margin_to_limit[nodes] < 1e-4, axis=0))
        if pinned.size:
            check.failures.append(f"{', '.join(robot.joint_names[j] for j in pinned)} on the limit through {name}")

    _check_periodicity(robot, problem, g, check, tol)
    _check_landing(robot, problem, g, check)
    _check_outputs(robot, problem, g, check, tol, held)
    _check_flight(robot, problem, g, check, tol, held)
    if collision is not None:
        _check_self_collision(robot, collision, g, check, tol)
    return check


def _check_self_collision(robot: Robot, collision: SelfCollision, g, check: GaitCheck, tol: Tolerances) -> None:
    """The least distance between any two checked links over the gait's nodes (:mod:`hybridopt.model.collision`,
    the URDF's collision meshes), and the pair; links penetrating deeper than the tolerance fail the gait."""
    worst = collision.trajectory_clearance(g.q)
    if not np.isfinite(worst.distance):
        return
    check.metrics["self_clearance"] = worst.distance
    check.labels["closest_pair"] = worst.pair
    tolerance = robot.spec.collision.tolerance if tol.self_collision is None else tol.self_collision
    if worst.distance < -tolerance:
        check.failures.append(
            f"{worst.links[0]} and {worst.links[1]} penetrate by {-worst.distance * 1e3:.1f} mm at node {worst.node} "
            f"> {tolerance * 1e3:g} mm"
        )


def _wrench_margin(robot: Robot, name: str, R: np.ndarray, wrench: np.ndarray) -> float:
    """Smallest slack of friction pyramid (in its contact frame) and, for patches, the centre of pressure."""
    contact = robot.contact(name)
    mu = robot.spec.friction
    if contact.spec.kind == "patch":
        f, m = R.T @ wrench[:3], R.T @ wrench[3:]
    else:
        f, m = wrench[:3], np.zeros(3)
    slack = [f[2], mu * f[2] - abs(f[0])]
    if robot.spec.plane != "xz":
        slack.append(mu * f[2] - abs(f[1]))
    if contact.spec.kind == "patch":
        (x0, x1), (y0, y1) = contact.spec.x_range, contact.spec.y_range
        slack += [-m[1] - x0 * f[2], x1 * f[2] + m[1], m[0] - y0 * f[2], y1 * f[2] - m[0]]
    return float(min(slack))


def _check_periodicity(robot: Robot, problem: ProblemConfig, g, check: GaitCheck, tol: Tolerances) -> None:
    """x₀ = Mirror(Δ(x_N)) − L eₓ, with Δ's velocity recomputed from the closed-form plastic impact."""
    final = problem.system.transitions[-1]
    q_end, v_end = g.q[-1], g.v[-1]
    v_plus = v_end
    if final.reset.kind.value == "impact":
        J = np.vstack([_jacobian(robot, q_end, c) for c in final.reset.contacts])
        v_plus = plastic_impact_velocity(robot.model, q_end, v_end, J)
        if "impact_v_plus" in g.extra:
            check.metrics["impact_vs_closed_form"] = float(np.abs(v_plus - g.extra["impact_v_plus"]).max())
    q_next, v_next = q_end.copy(), v_plus
    if problem.system.mirror:
        q_next, v_next = robot.mirror_q(q_end), robot.mirror_v(v_plus)
    x_index = 0 if robot.free_flyer else robot.model.idx_qs[robot.model.getJointId(robot.spec.root_joints[0])]
    q_next[x_index] -= g.step_length
    error = max(float(np.abs(pin.difference(robot.model, q_next, g.q[0])).max()), float(np.abs(v_next - g.v[0]).max()))
    check.metrics["periodicity"] = error
    if error > tol.periodicity:
        check.failures.append(f"periodicity error {error:.2e} > {tol.periodicity:.0e}")
    speed_error = abs(g.step_length / g.step_duration - g.speed)
    if speed_error > 1e-6:
        check.failures.append(f"average speed off by {speed_error:.2e} m/s")


def _check_landing(robot: Robot, problem: ProblemConfig, g, check: GaitCheck) -> None:
    """How each touchdown lands (:mod:`hybridopt.landing`), held to the problem's ``touchdown`` bounds if it has
    them: the fastest point of the landing body, the COM speed the impact takes, the peak normal force."""
    check.metrics["peak_force_bw"] = peak_normal_force_bw(robot, g)
    spec, slack = problem.touchdown, 1e-6
    for landing in landings(robot, problem, g):
        name = landing.contact
        check.metrics["touchdown_speed"] = max(check.metrics.get("touchdown_speed", 0.0), landing.speed)
        check.metrics["impact_com_dv"] = max(check.metrics.get("impact_com_dv", 0.0), landing.com_speed_lost)
        if spec.max_horizontal_speed is not None and landing.horizontal_speed > spec.max_horizontal_speed + slack:
            check.failures.append(
                f"{name} lands at {landing.horizontal_speed:.3f} m/s horizontally > {spec.max_horizontal_speed:g}"
            )
        if spec.vertical_speed is not None:
            (lo, hi), (vz_lo, vz_hi) = spec.vertical_speed, landing.vertical_range
            if vz_lo < lo - slack or vz_hi > hi + slack:
                check.failures.append(
                    f"{name} lands at vertical speeds [{vz_lo:.3f}, {vz_hi:.3f}] outside [{lo:g}, {hi:g}]"
                )
        if spec.max_angular_speed is not None and landing.spin > spec.max_angular_speed + slack:
            check.failures.append(f"{name} lands spinning at {landing.spin:.2f} rad/s > {spec.max_angular_speed:g}")


def _check_outputs(robot: Robot, problem: ProblemConfig, g, check: GaitCheck, tol: Tolerances, held) -> None:
    """The stored Bézier curves reproduce the outputs measured with Pinocchio at every node."""
    if not problem.outputs:
        check.metrics["bezier_fit"] = 0.0
        return
    refs = reference_points(robot, problem.stance_contact, g.q, g.domain_index, held)
    error = fitted_error = 0.0
    starts = np.concatenate([[0.0], np.cumsum(g.domain_durations)])
    names = [o.name for o in problem.outputs]
    fitted = [np.isin(names, d.fitted_outputs) for d in problem.system.domains]
    for k in range(len(g.t)):
        d = int(g.domain_index[k])
        s = (g.t[k] - starts[d]) / g.domain_durations[d]
        measured = measure_outputs(robot, problem.outputs, g.q[k], refs[k])
        deviation = np.abs(measured - bezier_eval(g.bezier[d], s)[0])
        error = max(error, float(deviation[~fitted[d]].max(initial=0.0)))
        fitted_error = max(fitted_error, float(deviation[fitted[d]].max(initial=0.0)))
    check.metrics["bezier_fit"] = error
    check.metrics["fitted_curve_error"] = fitted_error
    if error > tol.bezier:
        check.failures.append(f"Bézier fit error {error:.2e} > {tol.bezier:.0e}")
    if fitted_error > tol.fitted_curve:
        check.failures.append(
            f"a fitted output (e.g. the COM in flight) is {fitted_error:.2e} off its least-squares curve "
            f"> {tol.fitted_curve:.0e}: the curve does not describe the motion"
        )


def _check_flight(robot: Robot, problem: ProblemConfig, g, check: GaitCheck, tol: Tolerances, held) -> None:
    """Flight phases: positive duration and ballistic motion (COM velocity change = g·T, constant momentum)."""
    flight = [d for d, h in enumerate(held) if not h]
    check.metrics["flight_time"] = float(sum(g.domain_durations[d] for d in flight))
    for d in flight:
        nodes = np.flatnonzero(g.domain_index == d)
        T = float(g.domain_durations[d])
        if tol.min_flight >= T:
            check.failures.append(f"flight duration {T:.3f} s")
        hg = []
        for k in (nodes[0], nodes[-1]):
            hg.append(pin.computeCentroidalMomentum(robot.model, robot.data, g.q[k], g.v[k]).copy())
        mass = robot.mass
        dv_com = (hg[1].linear - hg[0].linear) / mass
        gravity = robot.model.gravity.linear * T
        check.metrics["flight_com_velocity_error"] = float(np.abs(dv_com - gravity).max())
        check.metrics["flight_angular_momentum_drift"] = float(np.abs(hg[1].angular - hg[0].angular).max())
        if check.metrics["flight_com_velocity_error"] > tol.ballistic_velocity:
            check.failures.append(
                f"flight not ballistic: COM velocity change off g·T by "
                f"{check.metrics['flight_com_velocity_error']:.3f} m/s"
            )
        if check.metrics["flight_angular_momentum_drift"] > tol.angular_momentum:
            check.failures.append(
                f"flight angular momentum drifts by {check.metrics['flight_angular_momentum_drift']:.3f} N m s"
            )
        lowest = np.inf
        for k in nodes[1:-1]:  # both feet strictly above the ground between take-off and touchdown
            pin.framesForwardKinematics(robot.model, robot.data, g.q[k])
            for contact in robot.contacts:
                corners = contact.corners if contact.spec.kind == "patch" else np.zeros((1, 3))
                placement = robot.data.oMf[contact.frame_id]
                lowest = min(lowest, min(float(placement.act(c)[2]) for c in corners))
        check.metrics["flight_min_height"] = float(lowest)
        if not lowest > tol.flight_clearance:
            check.failures.append(f"a foot touches the ground during flight (lowest point {lowest:.2e} m)")


def _mujoco_residual(robot: Robot, mj_model, g) -> float:
    """MuJoCo's inverse dynamics at every node against Bτ + Σ Jᵀw, both in MuJoCo's coordinates."""
    import mujoco

    from hybridopt.model import mujoco_model as mm

    data = mujoco.MjData(mj_model)
    scale = float(np.max(robot.effort_limit))
    worst = 0.0
    jacp, jacr = np.zeros((3, mj_model.nv)), np.zeros((3, mj_model.nv))
    for k in range(len(g.t)):
        qpos, qvel = mm.pin_to_mujoco(robot, g.q[k], g.v[k])
        data.qpos[:], data.qvel[:] = qpos, qvel
        data.qacc[:] = mm.pin_to_mujoco_acceleration(robot, g.q[k], g.v[k], g.a[k])
        mujoco.mj_inverse(mj_model, data)
        applied = np.zeros(mj_model.nv)
        applied[robot.actuated_v_index] = g.tau[k]
        for j, contact in enumerate(robot.contacts):
            if not np.any(g.contact_wrench[k, j]):
                continue
            body = mj_model.body(contact.body).id
            mujoco.mj_jac(mj_model, data, jacp, jacr, g.contact_point[k, j], body)
            applied += jacp.T @ g.contact_wrench[k, j, :3] + jacr.T @ g.contact_wrench[k, j, 3:]
        worst = max(worst, float(np.abs(data.qfrc_inverse - applied).max()) / scale)
    return worst
