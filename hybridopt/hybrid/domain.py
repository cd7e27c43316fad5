"""A domain of the hybrid system: a contact set held for a variable duration, discretized into nodes."""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class Domain:
    """``contacts`` are held (fixed in the world) throughout; ``intervals`` + 1 nodes span ``duration`` ∈
    [lower, upper], which the optimizer chooses, so the node spacing is duration / intervals."""

    name: str
    contacts: tuple[str, ...]
    intervals: int
    duration: tuple[float, float]
    integrator: str | None = None  # None: the problem's default
    # outputs whose curve is fitted to this domain's motion rather than imposed on it: those the actuators cannot
    # steer here, e.g. the COM and base orientation in flight, which momentum conservation already determines
    fitted_outputs: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        if self.intervals < 1:
            raise ValueError(f"domain {self.name!r}: needs at least one interval, got {self.intervals}")
        lo, hi = self.duration
        if not 0 < lo <= hi:
            raise ValueError(f"domain {self.name!r}: duration bounds must satisfy 0 < lower <= upper, got {lo}, {hi}")

    @property
    def nodes(self) -> int:
        return self.intervals + 1

    @property
    def is_flight(self) -> bool:
        return not self.contacts
