"""A robot-agnostic first guess for a half-gait: interpolate a start pose to its mirror image.

The joints move from ``guess.pose`` (the configuration at the start of the left-stance step) to its mirror image
(the configuration one step later), the base is translated so the stance contact stays at the origin while it is
held, and moves on at the commanded speed while nothing is held. Velocities and accelerations are finite
differences of that motion; torques and contact wrenches are the least-squares solution of the inverse dynamics.
Crude, but consistent enough for IPOPT to start from, and only ever used for the first gait of a continuation.
"""

from __future__ import annotations

import dataclasses
import time

import casadi as ca
import numpy as np
import pinocchio as pin

from hybridopt.bezier import bezier_fit
from hybridopt.hybrid import plastic_impact_velocity
from hybridopt.problem import Period, ProblemConfig, SelfCollisionSpec, TouchdownSpec
from hybridopt.solve.mesh import resample, with_intervals
from hybridopt.transcription.multiple_shooting import GaitTranscription


def _pose(tr: GaitTranscription) -> np.ndarray:
    robot = tr.robot
    q = robot.neutral()
    for joint, value in tr.config.solve.guess_pose.items():
        q[robot.model.idx_qs[robot.model.getJointId(joint)]] = value
    return q


def _anchor(tr: GaitTranscription, q: np.ndarray, contact: str, target: np.ndarray, axes: list[int]) -> np.ndarray:
    """Translate the base so that ``contact`` sits at ``target`` along ``axes``."""
    robot = tr.robot
    p = robot.frame_placement(q, robot.contact(contact).frame).translation
    q = q.copy()
    for axis in axes:
        if robot.free_flyer:
            q[axis] += target[axis] - p[axis]
        else:
            joint = {0: robot.spec.root_joints[0], 2: robot.spec.root_joints[1]}[axis]
            q[robot.model.idx_qs[robot.model.getJointId(joint)]] += target[axis] - p[axis]
    return q


def _hold_by_ik(
    tr: GaitTranscription, q: np.ndarray, contact: str, target: pin.SE3, iterations: int = 30
) -> np.ndarray:
    """Move the robot (joints mostly: the base orientation is expensive) until ``contact`` sits exactly at ``target``:
    a damped, weighted Gauss-Newton on log6, so a patch lands flat where the guess wants it."""
    robot = tr.robot
    model, data = robot.model, robot.data
    frame = robot.contact(contact).frame_id
    weights = np.ones(robot.nv)
    if robot.free_flyer:
        weights[3:6] = 100.0
    w_inv = np.diag(1.0 / weights)
    q = q.copy()
    for _ in range(iterations):
        pin.framesForwardKinematics(model, data, q)
        error = pin.log6(target.actInv(data.oMf[frame])).vector
        if np.abs(error).max() < 1e-10:
            break
        J = pin.computeFrameJacobian(model, data, q, frame, pin.LOCAL)
        J = pin.Jlog6(target.actInv(data.oMf[frame])) @ J
        step = -w_inv @ J.T @ np.linalg.solve(J @ w_inv @ J.T + 1e-8 * np.eye(6), error)
        q = pin.integrate(model, q, step)
    return q


def initial_guess(tr: GaitTranscription, speed: float) -> np.ndarray:
    robot, cfg, nlp = tr.robot, tr.config, tr.nlp
    durations = [0.5 * (d.domain.duration[0] + d.domain.duration[1]) for d in tr.domains]
    total = sum(durations)
    step = speed * total
    start = _pose(tr)
    end = robot.mirror_q(start) if tr.system.mirror else start.copy()
    stance = cfg.stance_contact
    landing = tr.mirrored_contact(stance) if tr.system.mirror else stance
    axes = [0, 2]
    q_first = _anchor(tr, start, stance, np.zeros(3), axes)
    patch = tr.contact_models[stance].patch
    if patch:  # the sole starts flat on the ground, as the impact before it left it
        p = robot.frame_placement(q_first, robot.contact(stance).frame).translation
        q_first = _hold_by_ik(tr, q_first, stance, pin.SE3(np.eye(3), np.array([0.0, p[1], 0.0])))
        start = q_first
        end = robot.mirror_q(q_first) if tr.system.mirror else q_first.copy()
    stance_placement = robot.frame_placement(q_first, robot.contact(stance).frame)
    q_last = _anchor(tr, end, landing, np.array([step, 0.0, 0.0]), axes)

    x0 = nlp.initial_guess()
    guesses = []
    t0 = 0.0
    for dv, T in zip(tr.domains, durations, strict=True):
        n = dv.domain.nodes
        times = t0 + np.linspace(0.0, T, n)
        Q = np.zeros((robot.nq, n))
        for k, t in enumerate(times):
            sigma = t / total
            q = pin.interpolate(robot.model, start, end, sigma)
            if stance in dv.domain.contacts:
                q = _anchor(tr, q, stance, np.zeros(3), axes)
                if patch:
                    q = _hold_by_ik(tr, q, stance, stance_placement)
            else:  # in the air: glide between the take-off and landing placements of the base
                base = pin.interpolate(robot.model, q_first, q_last, sigma)
                q = base if not robot.free_flyer else np.concatenate([base[:7], q[7:]])
            Q[:, k] = q
        h = T / dv.domain.intervals
        V = np.zeros((robot.nv, n))
        for k in range(n - 1):
            V[:, k + 1] = pin.difference(robot.model, Q[:, k], Q[:, k + 1]) / h
        V[:, 0] = V[:, 1] if n > 1 else 0.0
        A = np.gradient(V, h, axis=1) if n > 2 else np.zeros_like(V)
        TAU, LAM = _inverse_dynamics(tr, dv, Q, V, A)
        nlp.set_initial(x0, dv.q, Q)
        nlp.set_initial(x0, dv.v, V)
        nlp.set_initial(x0, dv.a, A)
        nlp.set_initial(x0, dv.tau, np.clip(TAU, -robot.effort_limit[:, None], robot.effort_limit[:, None]))
        nlp.set_initial(x0, dv.duration, T)
        for c, lam in LAM.items():
            nlp.set_initial(x0, dv.lam[c], lam)
        guesses.append((dv, Q, V))
        t0 += T
    _fit_curves(tr, x0, guesses)
    nlp.set_initial(x0, tr.vars.step_length, step)
    for i, imp in tr.impacts.items():
        dv, Q, V = guesses[i]
        J = np.vstack([_contact_jacobian(tr, Q[:, -1], c) for c in imp.contacts])
        nlp.set_initial(x0, imp.v_plus, plastic_impact_velocity(robot.model, Q[:, -1], V[:, -1], J))
        for c, impulse in imp.impulse.items():
            m = tr.contact_models[c]
            value = np.zeros(m.dim)
            value[m.normal_index] = robot.mass * 0.3  # a plausible landing impulse (N s)
            nlp.set_initial(x0, impulse, value)
    return x0


def _fit_curves(tr: GaitTranscription, x0: np.ndarray, guesses) -> None:
    """Start the Bézier coefficients at the least-squares fit of the guessed outputs, not at zero."""
    if not tr.n_out:
        return
    for dv, Q, _ in guesses:
        p_ref = np.array(ca.Function("p_ref", [tr.nlp.problem()["x"]], [tr.reference_point(dv.index)])(x0)).ravel()
        Y = np.array([np.array(tr.y_fn(Q[:, k], p_ref)).ravel() for k in range(Q.shape[1])])
        s = np.linspace(0.0, 1.0, Q.shape[1])
        tr.nlp.set_initial(x0, dv.alpha, bezier_fit(s, Y, tr.degree))


def _contact_jacobian(tr: GaitTranscription, q: np.ndarray, contact: str) -> np.ndarray:
    robot = tr.robot
    m = tr.contact_models[contact]
    pin.computeJointJacobians(robot.model, robot.data, q)
    pin.updateFramePlacements(robot.model, robot.data)
    ref = pin.LOCAL if m.patch else pin.LOCAL_WORLD_ALIGNED
    return pin.getFrameJacobian(robot.model, robot.data, m.contact.frame_id, ref)[m.rows]


def _inverse_dynamics(tr: GaitTranscription, dv, Q, V, A):
    """Least-squares [B Jᵀ][τ; λ] = rnea(q, v, a) per node, with the contact rows of each held contact."""
    robot = tr.robot
    model, data = robot.model, robot.data
    n = Q.shape[1]
    TAU = np.zeros((robot.nu, n))
    LAM = {c: np.zeros((tr.contact_models[c].dim, n)) for c in dv.domain.contacts}
    for k in range(n):
        rhs = pin.rnea(model, data, Q[:, k], V[:, k], A[:, k])
        blocks = [robot.B]
        pin.computeJointJacobians(model, data, Q[:, k])
        pin.updateFramePlacements(model, data)
        for c in dv.domain.contacts:
            m = tr.contact_models[c]
            ref = pin.LOCAL if m.patch else pin.LOCAL_WORLD_ALIGNED
            J = pin.getFrameJacobian(model, data, m.contact.frame_id, ref)[m.rows]
            blocks.append(J.T)
        sol, *_ = np.linalg.lstsq(np.hstack(blocks), rhs, rcond=None)
        TAU[:, k] = sol[: robot.nu]
        offset = robot.nu
        for c in dv.domain.contacts:
            dim = tr.contact_models[c].dim
            lam = sol[offset : offset + dim]
            lam[tr.contact_models[c].normal_index] = max(lam[tr.contact_models[c].normal_index], 0.0)
            LAM[c][:, k] = lam
            offset += dim
    return TAU, LAM


# The relaxed stage is only a start, so it is solved to optimality 1e-3 (feasibility stays at the problem's own
# tolerance): a motion within that of optimal is as good a start. On the G1 at 3.0 m/s the stage took 219 iterations
# instead of 223 (it spends its last ones refining an optimum nobody keeps), and the full problem from it 140
# instead of 170, to the same objective (635.751). It starts at a barrier parameter of 1e-2 (IPOPT's 1e-1 spends
# its first hundred iterations on the central path far from any bound that binds). G1 3.0 m/s, relaxed stage +
# full problem, every one to the same optimum (809.037): mu_init 1e-1 230 + 124 iterations, 3e-2 241 + 111,
# 2e-2 206 + 96, 1e-2 118 + 93, 3e-3 67 + 152, 1e-3 60 + 142 (the full problem from that start: 142 at bound
# pushes 1e-3 to 1e-5 too); the adaptive strategy ("mu_strategy": "adaptive", at IPOPT's mu_init) 184 + 98, with
# the probing oracle 400 without converging. Cutting the stage short is no shortcut: stopped after 60 of its 118
# iterations (still 12 off feasibility) the full problem took 93 iterations, after 30 it took 195
RELAXED_IPOPT: dict = {
    "max_iter": 400,
    "tol": 1e-3,
    "acceptable_tol": 1e-3,
    "compl_inf_tol": 1e-3,
    "dual_inf_tol": 1e6,
    "mu_init": 1e-2,
}


@dataclasses.dataclass
class RelaxedStart:
    """The relaxed stage's solution (a decision vector of the full problem too, curves not yet fitted)."""

    x: np.ndarray
    summary: str  # one progress line: status, iterations, solve and build seconds
    seconds: float  # build + solve
    build_s: float = 0.0  # of it, the relaxed NLP's build
    iterations: int = 0


def relaxed_config(config: ProblemConfig, period: float | None = None) -> ProblemConfig:
    """The problem the relaxed stage solves (besides dropping the virtual constraints). Held to ``period`` or not
    at all: with a free period the relaxed NLP has no period row (one row, even an inactive one, changes the
    rounding of a start that hard problems are sensitive to). Without the touchdown bounds: like the curves they
    shape a motion the stage has yet to find, and the full G1 problem started from a stage that had them did not
    converge in its iteration cap. Without the self_collision rows either: the spheres, larger than the meshes,
    push the stage's arms away from a motion the full problem then has to find its way back to
    (docs/self_collision.md)."""
    return dataclasses.replace(
        config,
        period=Period.FREE if period is None else period,
        touchdown=TouchdownSpec(),
        self_collision=SelfCollisionSpec(),
    )


def relaxed_solution(
    tr: GaitTranscription,
    speed: float,
    ipopt: dict | None = None,
    period: float | None = None,
    coarse_mesh: bool = True,
) -> RelaxedStart:
    """Solve the problem of ``tr`` without its virtual constraints from :func:`initial_guess`: the first stage of
    :func:`relaxed_guess`, self-contained so that it can run in a worker process while the full NLP is built.
    On the problem's ``relaxed_intervals`` mesh unless ``coarse_mesh`` is False; the result is always on the mesh
    of ``tr``."""
    from hybridopt.solve.nlp import RELAXED_JACOBIAN_BLOCK_ROWS, NLPSolver

    began = time.perf_counter()
    config = relaxed_config(tr.config, period)
    # on the problem's mesh, or on the coarser one the problem asks for (``relaxed_intervals``), whose solution is
    # carried onto the problem's mesh afterwards
    coarse = config.solve.relaxed_intervals if coarse_mesh else {}
    relaxed = GaitTranscription(tr.robot, with_intervals(config, coarse), virtual_constraints=False)
    # the relaxed solution is only a start: a bounded effort, and an unconverged but feasible result still helps
    solver = NLPSolver(relaxed.nlp, {**(ipopt or {}), **RELAXED_IPOPT}, RELAXED_JACOBIAN_BLOCK_ROWS)
    result = solver.solve(
        initial_guess(relaxed, speed),
        relaxed.parameters(speed),
        raise_on_failure=False,
        bounds=relaxed.bounds(solver.bounds, period),
    )
    mesh = f", {' + '.join(str(d.domain.intervals) for d in relaxed.domains)} intervals" if coarse else ""
    summary = (
        f"  relaxed start (no virtual constraints{mesh}): {result.status}, {result.iterations} iterations, "
        f"{result.solve_time_s:.1f} s (+{solver.build_time_s:.1f} s build)"
    )
    x = resample(relaxed, tr, result.x) if coarse else result.x
    return RelaxedStart(x, summary, time.perf_counter() - began, solver.build_time_s, result.iterations)


def fitted_to(tr: GaitTranscription, x: np.ndarray) -> np.ndarray:
    """``x`` (a motion without virtual constraints) with the Bézier coefficients fitted to its outputs."""
    x0 = x.copy()
    guesses = []
    for dv in tr.domains:
        Q = tr.nlp.value(x0, dv.q)
        guesses.append((dv, Q, tr.nlp.value(x0, dv.v)))
    _fit_curves(tr, x0, guesses)
    return x0


def relaxed_guess(
    tr: GaitTranscription, speed: float, ipopt: dict | None = None, log=None, period: float | None = None
) -> np.ndarray:
    """Two-stage start for hard problems: solve without the virtual constraints from :func:`initial_guess`, then
    fit the Bézier curves to that motion. The relaxed NLP has the same variables, so its solution is a guess
    for ``tr`` as it is."""
    start = relaxed_solution(tr, speed, ipopt, period)
    if log:
        print(start.summary, file=log, flush=True)
    return fitted_to(tr, start.x)
