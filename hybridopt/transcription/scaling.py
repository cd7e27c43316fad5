"""Typical magnitudes of the decision variables, so that IPOPT works with numbers of order one.

In SI units a gait NLP mixes contact forces of hundreds of newtons, torques of tens to hundreds of newton metres
and durations of tenths of seconds with joint angles of order one. IPOPT's steps, its barrier terms and its
convergence tests all measure in the units of the variables, so on the G1 running problem that mix made the
relaxed cold start wander for hundreds of iterations; divided by these magnitudes it converges. Each NLP variable
is the physical value divided by its scale (``NLPBuilder.variable(scale=...)``). What the transcription and its
users see stays in physical units: the bounds given to ``variable``, ``set_initial``/``value``, guesses, seeds,
extracted gaits, constraint expressions and reported violations. Only the vectors handed to IPOPT (x, lbx/ubx,
the multipliers) are scaled.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

GRAVITY = 9.81  # m/s²
ACCELERATION = 10.0  # m/s², rad/s²: about g, the order of a limb's accelerations in a gait
LANDING_SPEED = 1.0  # m/s: an impulse of the robot's mass times this
DURATION = 0.1  # s: the order of a gait phase


@dataclass(frozen=True)
class VariableScales:
    force: float  # N (contact wrenches: all components)
    impulse: float  # N s
    torque: np.ndarray | float  # N m, per actuator
    acceleration: float
    duration: float

    @staticmethod
    def none() -> VariableScales:
        return VariableScales(1.0, 1.0, 1.0, 1.0, 1.0)

    @staticmethod
    def physical(mass: float, effort_limit: np.ndarray) -> VariableScales:
        """The robot's weight for forces, its effort limits for torques (1 N m where a joint has none)."""
        limits = np.asarray(effort_limit, float)
        torque = np.where(np.isfinite(limits) & (limits > 0), limits, 1.0)
        return VariableScales(mass * GRAVITY, mass * LANDING_SPEED, torque, ACCELERATION, DURATION)

    @staticmethod
    def for_problem(kind: str, mass: float, effort_limit: np.ndarray) -> VariableScales:
        if kind == "none":
            return VariableScales.none()
        if kind == "physical":
            return VariableScales.physical(mass, effort_limit)
        raise ValueError(f"unknown variable scaling {kind!r} (expected 'none' or 'physical')")
