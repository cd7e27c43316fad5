"""The physics sections of a problem file beyond domains and outputs: clearance, lateral spacing, touchdown and
self-collision rows, and the names of the cost terms."""

from __future__ import annotations

from dataclasses import dataclass

COST_TERMS = (
    "torque",
    "joint_velocity",
    "joint_acceleration",
    "contact_force",
    "acceleration_smoothness",
    "posture",
    "impact_impulse",
)


@dataclass(frozen=True)
class ClearanceSpec:
    contact: str
    min_height: float


@dataclass(frozen=True)
class LateralSpacingSpec:
    """The swing ``contact`` keeps at least ``min`` metres to the side of the stance contact: ``side`` = +1 when
    the stance contact is on the +y side (left stance), −1 otherwise."""

    contact: str
    min: float
    side: float = 1.0


@dataclass(frozen=True)
class TouchdownSpec:
    """How a landing contact may arrive, in the world frame, at the last node before its impact.

    Every point of the landing body counts: a point contact's point; a patch's four corners and the origin of the
    joint that carries it (the ankle), so a foot cannot bring its sole in slowly while it pitches into the ground.
    Runners land with the swing leg retracted, the foot nearly at rest over the ground; without these bounds an
    optimizer uses the plastic impact as a free brake (a foot arriving at several m/s), which soft contact in a
    simulator cannot reproduce."""

    max_horizontal_speed: float | None = None  # m/s, the horizontal speed of every point
    vertical_speed: tuple[float, float] | None = None  # m/s, [lower, upper] of every point's vertical velocity
    max_angular_speed: float | None = None  # rad/s, the landing body's angular speed (patches)

    @property
    def active(self) -> bool:
        return any(v is not None for v in (self.max_horizontal_speed, self.vertical_speed, self.max_angular_speed))


@dataclass(frozen=True)
class SelfCollisionSpec:
    """Clearance constraints between named link pairs (``self_collision`` in a problem file): each link is covered
    by ``spheres`` spheres fitted to its collision mesh (:mod:`hybridopt.model.sphere_fit`), and at every node
    every sphere of one link stays ``margin`` metres from every sphere of the other."""

    pairs: tuple[tuple[str, str], ...] = ()
    margin: float = 0.0  # m
    spheres: int = 3  # per link

    @property
    def active(self) -> bool:
        return bool(self.pairs)
