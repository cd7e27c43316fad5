"""The symbolic CasADi dynamics against Pinocchio's numeric algorithms, at random states of G1 and RABBIT."""

from __future__ import annotations

import casadi as ca
import numpy as np
import pinocchio as pin
import pytest

from hybridopt.model.robot import Robot
from hybridopt.model.symbolic import Reference

SAMPLES = 20
TOL = 1e-9

REFERENCES = {Reference.LOCAL: pin.LOCAL, Reference.LOCAL_WORLD_ALIGNED: pin.LOCAL_WORLD_ALIGNED}


def random_states(robot: Robot, seed: int = 0):
    rng = np.random.default_rng(seed)
    for _ in range(SAMPLES):
        yield robot.random_configuration(rng), rng.normal(size=robot.nv), rng.normal(size=robot.nv)


def frames_of(robot: Robot) -> list[str]:
    """Contact frames plus the base and a distal body: frames added by us and frames from the URDF."""
    arm = "left_wrist_yaw_link" if robot.free_flyer else "right_tibia"
    return [c.frame for c in robot.contacts] + [robot.spec.base_link, arm]


@pytest.fixture(scope="module")
def kinematics_function(robot: Robot):
    sym = robot.symbolic
    q, v, a = ca.SX.sym("q", robot.nq), ca.SX.sym("v", robot.nv), ca.SX.sym("a", robot.nv)
    kin = sym.kinematics(q, v, a)
    outputs = [sym.rnea(q, v, a, kin=kin), sym.com(kin), sym.com_velocity(kin)]
    for frame in frames_of(robot):
        placement = sym.frame_placement(kin, frame)
        outputs += [placement.R, placement.p]
        for ref in Reference:
            outputs += [
                sym.frame_velocity(kin, frame, ref),
                sym.frame_acceleration(kin, frame, ref),
                sym.frame_classical_acceleration(kin, frame, ref),
                sym.frame_jacobian(q, frame, ref),
            ]
    return ca.Function("kin", [q, v, a], outputs)


def pinocchio_reference(robot: Robot, q, v, a) -> list[np.ndarray]:
    model, data = robot.model, robot.data
    out = [pin.rnea(model, data, q, v, a)]
    pin.forwardKinematics(model, data, q, v, a)
    pin.updateFramePlacements(model, data)
    pin.computeJointJacobians(model, data, q)
    out += [pin.centerOfMass(model, data, q, v).copy(), data.vcom[0].copy()]
    pin.forwardKinematics(model, data, q, v, a)
    pin.updateFramePlacements(model, data)
    for frame in frames_of(robot):
        fid = model.getFrameId(frame)
        out += [data.oMf[fid].rotation, data.oMf[fid].translation]
        for ref in Reference:
            pref = REFERENCES[ref]
            out += [
                pin.getFrameVelocity(model, data, fid, pref).vector,
                pin.getFrameAcceleration(model, data, fid, pref).vector,
                pin.getFrameClassicalAcceleration(model, data, fid, pref).vector,
                pin.getFrameJacobian(model, data, fid, pref),
            ]
    return out


def test_kinematics_and_rnea_match_pinocchio(robot: Robot, kinematics_function):
    worst = 0.0
    for q, v, a in random_states(robot):
        ours = [np.array(x) for x in kinematics_function(q, v, a)]
        ref = pinocchio_reference(robot, q, v, a)
        assert len(ours) == len(ref)
        for mine, theirs in zip(ours, ref, strict=True):
            theirs = np.asarray(theirs).reshape(mine.shape)
            worst = max(worst, float(np.abs(mine - theirs).max() / max(1.0, np.abs(theirs).max())))
    assert worst < TOL


def test_rnea_with_external_wrench_at_contact(robot: Robot):
    """A world-aligned wrench at a contact point enters RNEA exactly as Pinocchio's fext in the joint frame."""
    sym = robot.symbolic
    contact = robot.contacts[0]
    q, v, a = ca.SX.sym("q", robot.nq), ca.SX.sym("v", robot.nv), ca.SX.sym("a", robot.nv)
    wrench = ca.SX.sym("w", 6)
    kin = sym.kinematics(q, v, a)
    point = sym.frame_placement(kin, contact.frame).p
    fext = {contact.parent_joint: sym.world_wrench_to_joint(kin, contact.parent_joint, wrench, point)}
    fn = ca.Function("rnea_fext", [q, v, a, wrench], [sym.rnea(q, v, a, fext=fext, kin=kin)])
    model, data = robot.model, robot.data
    rng = np.random.default_rng(3)
    for q0, v0, a0 in random_states(robot, seed=3):
        w = rng.normal(size=6) * 50
        pin.framesForwardKinematics(model, data, q0)
        p = data.oMf[contact.frame_id].translation
        force_world = pin.Force(w[:3], w[3:] + np.cross(p, w[:3]))  # about the world origin
        fext_pin = [pin.Force.Zero() for _ in range(model.njoints)]
        fext_pin[contact.parent_joint] = data.oMi[contact.parent_joint].actInv(force_world)
        expected = pin.rnea(model, data, q0, v0, a0, fext_pin)
        assert np.abs(np.array(fn(q0, v0, a0, w)).ravel() - expected).max() < TOL * max(1, np.abs(expected).max())


def test_rnea_derivatives_match_compute_rnea_derivatives(robot: Robot):
    """∂τ/∂q in Pinocchio is taken along the tangent space: differentiate τ(q ⊕ dq) at dq = 0."""
    sym = robot.symbolic
    q, v, a = ca.SX.sym("q", robot.nq), ca.SX.sym("v", robot.nv), ca.SX.sym("a", robot.nv)
    dq = ca.SX.sym("dq", robot.nv)
    tau = sym.rnea(sym.integrate(q, dq), v, a)
    fn = ca.Function("d", [q, v, a, dq], [ca.jacobian(tau, dq), ca.jacobian(tau, v), ca.jacobian(tau, a)])
    for q0, v0, a0 in random_states(robot, seed=1):
        d_q, d_v, d_a = (np.array(x) for x in fn(q0, v0, a0, np.zeros(robot.nv)))
        ref_q, ref_v, ref_a = pin.computeRNEADerivatives(robot.model, robot.data, q0, v0, a0)
        ref_a = np.triu(ref_a) + np.triu(ref_a, 1).T  # Pinocchio fills the upper triangle of M
        for ours, ref in ((d_q, ref_q), (d_v, ref_v), (d_a, ref_a)):
            assert np.abs(ours - ref).max() < TOL * max(1.0, np.abs(ref).max())


def test_integrate_and_difference_match_pinocchio(robot: Robot):
    sym = robot.symbolic
    q, dv, q1 = ca.SX.sym("q", robot.nq), ca.SX.sym("dv", robot.nv), ca.SX.sym("q1", robot.nq)
    integrate = ca.Function("i", [q, dv], [sym.integrate(q, dv)])
    difference = ca.Function("d", [q, q1], [sym.difference(q, q1)])
    rng = np.random.default_rng(2)
    for q0, _, _ in random_states(robot, seed=2):
        for scale in (1.0, 1e-5, 0.0):  # large steps, and the small-angle branches of exp/log
            step = rng.normal(size=robot.nv) * scale
            q_next = pin.integrate(robot.model, q0, step)
            ours = np.array(integrate(q0, step)).ravel()
            if robot.free_flyer and np.dot(ours[3:7], q_next[3:7]) < 0:  # q and -q: the same rotation
                ours[3:7] *= -1
            assert np.abs(ours - q_next).max() < TOL
            assert (
                np.abs(np.array(difference(q0, q_next)).ravel() - pin.difference(robot.model, q0, q_next)).max() < TOL
            )


def test_integrate_derivative_is_finite_at_zero_step(g1: Robot):
    """The Taylor branches keep the exp map differentiable at dv = 0, where every NLP starts its steps."""
    sym = g1.symbolic
    q, dv = ca.SX.sym("q", g1.nq), ca.SX.sym("dv", g1.nv)
    jac = ca.Function("j", [q, dv], [ca.jacobian(sym.integrate(q, dv), dv)])
    J = np.array(jac(g1.random_configuration(np.random.default_rng(0)), np.zeros(g1.nv)))
    assert np.all(np.isfinite(J))
    assert np.abs(J[7:, 6:] - np.eye(g1.nv - 6)).max() == 0.0


def test_unsupported_joint_is_rejected():
    from hybridopt.model.symbolic import SymbolicDynamics

    model = pin.Model()
    model.addJoint(0, pin.JointModelSpherical(), pin.SE3.Identity(), "ball")
    with pytest.raises(NotImplementedError, match="ball"):
        SymbolicDynamics(model)
