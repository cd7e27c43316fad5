"""A loaded problem: :class:`ProblemConfig` says what the gait is, its :class:`SolveConfig` how it is found.

The split follows one rule: a field belongs to the problem when changing it changes the gaits of the library (the
robot, the hybrid system and its mesh and integrator, the outputs, bounds, costs, period and speeds); it belongs
to the solve when it only changes the path to them (starts, continuation order, scaling, IPOPT options)."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from hybridopt.hybrid import HybridSystem
from hybridopt.problem.choices import (
    ColdStart,
    Continuation,
    FrictionModel,
    Integrator,
    Period,
    VariableScaling,
    WarmStart,
)
from hybridopt.problem.outputs import OutputSpec
from hybridopt.problem.specs import ClearanceSpec, LateralSpacingSpec, SelfCollisionSpec, TouchdownSpec


@dataclass(frozen=True)
class SolveConfig:
    """How the gaits are found: none of these changes which gaits the library holds, only how IPOPT gets there."""

    cold_start: ColdStart = ColdStart.DIRECT
    # the relaxed stage's mesh: domain name -> intervals, for the domains it discretizes more coarsely
    relaxed_intervals: dict[str, int] = field(default_factory=dict)
    warm_start: WarmStart = WarmStart.PRIMAL
    continuation: Continuation = Continuation.SEQUENTIAL
    variable_scaling: VariableScaling = VariableScaling.NONE
    ipopt: dict[str, Any] = field(default_factory=dict)
    guess_pose: dict[str, float] = field(default_factory=dict)  # joint -> angle of the initial guess (rad)


@dataclass(frozen=True)
class ProblemConfig:
    """What the gait is: robot, hybrid system, outputs, bounds, costs and the speeds of the library."""

    file: Path
    name: str
    robot_file: Path
    system: HybridSystem
    stance_contact: str
    outputs: tuple[OutputSpec, ...]
    bezier_degree: int
    friction_model: FrictionModel
    clearance: ClearanceSpec | None
    costs: dict[str, float]
    speeds: tuple[float, ...]
    output_bounds: dict[str, tuple[float, float]] = field(default_factory=dict)
    joint_bounds: dict[str, tuple[float, float]] = field(default_factory=dict)  # tighter than the robot's limits
    lateral_spacing: LateralSpacingSpec | None = None
    touchdown: TouchdownSpec = field(default_factory=TouchdownSpec)
    self_collision: SelfCollisionSpec = field(default_factory=SelfCollisionSpec)
    output_path: Path | None = None
    integrator: Integrator = Integrator.TRAPEZOIDAL
    ground_margin: float = 0.0  # m: free contacts' least height at the nodes between leaving and reaching the ground
    period: Period | float = Period.FREE  # a Period, or the half-gait duration in seconds for every gait
    standing_file: Path | None = None  # a problem whose single gait is stored as the library's standing pose
    solve: SolveConfig = field(default_factory=SolveConfig)
    text: str = ""

    def with_solve(self, **changes: Any) -> ProblemConfig:
        """This problem found another way: ``changes`` replace fields of :attr:`solve`."""
        return dataclasses.replace(self, solve=dataclasses.replace(self.solve, **changes))
