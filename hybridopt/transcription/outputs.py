"""Virtual-constraint outputs y(q) on CasADi expressions, and their rates ẏ = (∂y/∂q ⊕) v.

The kinds and their definitions are in :mod:`hybridopt.output_kinds`; this module stacks them into the functions
the transcription calls.
"""

from __future__ import annotations

import casadi as ca

from hybridopt.model.robot import Robot
from hybridopt.model.symbolic import Kinematics
from hybridopt.output_kinds import SymbolicPoint, kind_of
from hybridopt.problem import OutputSpec


def output_expressions(robot: Robot, outputs: tuple[OutputSpec, ...], q: ca.SX, kin: Kinematics, p_ref: ca.SX) -> ca.SX:
    """y(q) stacked in the order of ``outputs``, each by its kind's symbolic evaluation."""
    point = SymbolicPoint(robot, q, kin, p_ref)
    return ca.vertcat(*(kind_of(out).symbolic(out, point) for out in outputs))


def output_functions(robot: Robot, outputs: tuple[OutputSpec, ...]) -> tuple[ca.Function, ca.Function]:
    """y(q, p_ref) and ẏ(q, v, p_ref) as SX functions (the reference point is fixed in time)."""
    sym = robot.symbolic
    q, v, dq, p_ref = ca.SX.sym("q", robot.nq), ca.SX.sym("v", robot.nv), ca.SX.sym("dq", robot.nv), ca.SX.sym("p", 3)
    y = output_expressions(robot, outputs, q, sym.kinematics(q), p_ref)
    q_moved = sym.integrate(q, dq)
    y_moved = output_expressions(robot, outputs, q_moved, sym.kinematics(q_moved), p_ref)
    ydot = ca.substitute(ca.jtimes(y_moved, dq, v), dq, ca.SX.zeros(robot.nv))
    y_fn = ca.Function("outputs", [q, p_ref], [y], ["q", "p_ref"], ["y"])
    ydot_fn = ca.Function("outputs_dot", [q, v, p_ref], [ydot], ["q", "v", "p_ref"], ["ydot"])
    return y_fn, ydot_fn
