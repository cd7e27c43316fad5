"""The fixed, periodic domain sequence of a gait and its consistency rules."""

from __future__ import annotations

from dataclasses import dataclass

from hybridopt.hybrid.domain import Domain
from hybridopt.hybrid.transitions import GuardKind, ResetKind, Transition


@dataclass(frozen=True)
class HybridSystem:
    """``transitions[i]`` ends ``domains[i]``; the last one closes the cycle back to ``domains[0]``, followed by
    the left/right relabelling when ``mirror`` is set (a half-gait: one step, then the other leg's step is the
    mirror image).

    Walking: single support → impact. Running: single support → take-off → flight → impact. Standing: one
    double-support domain with an identity closure.
    """

    domains: tuple[Domain, ...]
    transitions: tuple[Transition, ...]
    mirror: bool

    def __post_init__(self) -> None:
        if not self.domains:
            raise ValueError("a hybrid system needs at least one domain")
        if len(self.transitions) != len(self.domains):
            raise ValueError(f"{len(self.domains)} domains need {len(self.domains)} transitions")
        names = [d.name for d in self.domains]
        if len(set(names)) != len(names):
            raise ValueError(f"domain names must be unique, got {names}")

    @property
    def duration_range(self) -> tuple[float, float]:
        """Least and greatest half-gait duration the domains' duration bounds allow, s."""
        return sum(d.duration[0] for d in self.domains), sum(d.duration[1] for d in self.domains)

    def check_contacts(self, contact_names: set[str], mirrored: dict[str, str]) -> None:
        """Every contact exists, guards and resets are consistent with the contact sets they connect."""
        for i, (domain, transition) in enumerate(zip(self.domains, self.transitions, strict=True)):
            unknown = set(domain.contacts) - contact_names
            if unknown:
                raise ValueError(f"domain {domain.name!r}: unknown contacts {sorted(unknown)}")
            last = i == len(self.domains) - 1
            nxt = self.domains[0] if last else self.domains[i + 1]
            next_contacts = {mirrored[c] for c in nxt.contacts} if last and self.mirror else set(nxt.contacts)
            guard, reset = transition.guard, transition.reset
            if guard is not None and guard.kind is GuardKind.LIFTOFF and guard.contact not in domain.contacts:
                raise ValueError(f"domain {domain.name!r}: lift-off of {guard.contact!r}, which is not in stance")
            if guard is not None and guard.kind is GuardKind.TOUCHDOWN and guard.contact in domain.contacts:
                raise ValueError(f"domain {domain.name!r}: touchdown of {guard.contact!r}, which is already in stance")
            if reset.kind is ResetKind.IMPACT:
                landing = set(reset.contacts)
                if landing & set(domain.contacts):
                    raise ValueError(f"domain {domain.name!r}: impact of contacts already in stance")
                if not landing <= next_contacts:
                    raise ValueError(
                        f"after domain {domain.name!r}: landing contacts {sorted(landing)} are not "
                        f"in the next domain's stance {sorted(next_contacts)}"
                    )
            elif not next_contacts <= set(domain.contacts):
                raise ValueError(
                    f"after domain {domain.name!r}: contacts {sorted(next_contacts - set(domain.contacts))} "
                    "are added without an impact"
                )
