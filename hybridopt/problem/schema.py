"""The problem file's schema (pydantic): the shape, types and local ranges of every key.

Each model rejects unknown keys and reports every mistake as a :class:`~hybridopt.errors.ConfigError` naming the
file, the key path and the problem, in the words the hand-written checks used before, so the messages users and
tests know stay. Checks that relate keys to each other (output names, domain names, the period against the
durations) are in :mod:`hybridopt.problem.load`, which builds the typed configs from a validated file.
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import Annotated, Any, ClassVar

from pydantic import BaseModel, BeforeValidator, ConfigDict, Field, ValidationError, field_validator, model_validator

from hybridopt.hybrid import GuardKind, ResetKind
from hybridopt.problem.choices import (
    ColdStart,
    Continuation,
    FrictionModel,
    Integrator,
    Period,
    StanceSide,
    VariableScaling,
    WarmStart,
)
from hybridopt.problem.fields import (
    Floats,
    Pair,
    choice,
    config_error,
    expected,
    invalid,
    is_number,
    names,
    not_null,
    numbers,
    one_of,
    unknown_choice,
)
from hybridopt.problem.outputs import ANGLES, AXES, OUTPUT_KINDS, unknown_kind_problem
from hybridopt.problem.specs import COST_TERMS


class Schema(BaseModel):
    """A mapping of a problem file: strict types (an int is a float, a bool is neither), no unknown keys."""

    model_config = ConfigDict(strict=True, extra="forbid", frozen=True, populate_by_name=False)
    # an item of a list (a domain, an output) is refused in other words than a keyed section
    list_item: ClassVar[bool] = False

    @classmethod
    def allowed_keys(cls, data: Mapping[str, Any]) -> set[str]:
        return {f.alias or name for name, f in cls.model_fields.items()}

    @model_validator(mode="before")
    @classmethod
    def _known_keys(cls, data: Any) -> Any:
        if not isinstance(data, Mapping):
            if cls.list_item:
                raise invalid(f"expected a mapping, got {type(data).__name__}")
            raise expected("Mapping", data)
        allowed = cls.allowed_keys(data)
        unknown = sorted(str(k) for k in data if k not in allowed)
        if unknown:
            raise invalid(f"unknown key (allowed: {', '.join(sorted(allowed))})", unknown[0])
        return data


class ExitSchema(Schema):
    """How a domain ends: the guard that ends it (with its contact) and the reset into the next."""

    guard: Annotated[GuardKind | None, choice(GuardKind, unknown_choice("guard"))] = None
    contact: Annotated[str | None, not_null("str")] = None
    reset: Annotated[ResetKind, choice(ResetKind, unknown_choice("reset"))]
    contacts: Annotated[list[str] | None, not_null("list")] = None


class DomainSchema(Schema):
    """One domain of the hybrid system, its keys in the order the loader has always checked them."""

    list_item = True

    name: str
    contacts: Annotated[list[str], names("expected a list of contact names")]
    duration: Pair
    intervals: int
    fitted_outputs: Annotated[list[str], names("expected a list of output names")] = []
    integrator: Annotated[Integrator | None, choice(Integrator)] = None
    exit: ExitSchema


class OutputSchema(Schema):
    """One output: ``kind`` decides which of the other keys it needs (:data:`OUTPUT_KINDS`)."""

    list_item = True

    kind: str
    name: Annotated[str | None, not_null("str")] = None
    joint: Annotated[str | None, not_null("str")] = None
    frame: Annotated[str | None, not_null("str")] = None
    axis: Annotated[str | None, one_of(AXES)] = None
    angle: Annotated[str | None, one_of(ANGLES)] = None

    @classmethod
    def allowed_keys(cls, data: Mapping[str, Any]) -> set[str]:
        if "kind" not in data:
            raise invalid("required key is missing", "kind")
        kind = data["kind"]
        if not isinstance(kind, str):
            raise invalid(f"expected str, got {type(kind).__name__} {kind!r}", "kind")
        if (problem := unknown_kind_problem(kind)) is not None:
            raise invalid(problem, "kind")
        return {"kind", "name", *OUTPUT_KINDS[kind]}

    @model_validator(mode="after")
    def _kind_keys(self) -> OutputSchema:
        for key in OUTPUT_KINDS[self.kind]:
            if getattr(self, key) is None:
                raise invalid("required key is missing", key)
        return self


class OutputsSchema(Schema):
    """The virtual-constraint outputs and the degree of their Bézier curves."""

    degree: int = 5
    items: list[OutputSchema] = Field(alias="list")

    @field_validator("degree")
    @classmethod
    def _degree(cls, value: int) -> int:
        if not 1 <= value <= 12:
            raise invalid(f"Bézier degree must be in [1, 12], got {value}")
        return value


class ClearanceSchema(Schema):
    contact: str
    min_height: float


class LateralSpacingSchema(Schema):
    contact: str
    min: float
    side: Annotated[StanceSide, choice(StanceSide, lambda v, c: f"the stance side: 'left' or 'right', got {v!r}")] = (
        StanceSide.LEFT
    )


class TouchdownSchema(Schema):
    max_horizontal_speed: Annotated[float | None, not_null("float")] = None
    vertical_speed: Annotated[tuple[float, float] | None, numbers(2)] = None
    max_angular_speed: Annotated[float | None, not_null("float")] = None

    @field_validator("max_horizontal_speed")
    @classmethod
    def _horizontal(cls, value: float | None) -> float | None:
        return _positive_speed(value, "a speed", "m/s")

    @field_validator("max_angular_speed")
    @classmethod
    def _angular(cls, value: float | None) -> float | None:
        return _positive_speed(value, "an angular speed", "rad/s")

    @field_validator("vertical_speed")
    @classmethod
    def _vertical(cls, value: tuple[float, float] | None) -> tuple[float, float] | None:
        if value is None:
            return None
        lo, hi = value
        if not lo <= hi:
            raise invalid(f"expected [lower, upper] with lower <= upper, got [{lo}, {hi}]")
        if lo > 0:
            raise invalid(f"a landing foot moves down or not at all: lower {lo} must be <= 0")
        return value

    @model_validator(mode="after")
    def _any(self) -> TouchdownSchema:
        if self.max_horizontal_speed is None and self.vertical_speed is None and self.max_angular_speed is None:
            raise invalid("expected at least one of max_horizontal_speed, vertical_speed, max_angular_speed")
        return self


def _positive_speed(value: float | None, what: str, unit: str) -> float | None:
    if value is not None and not value > 0:
        raise invalid(f"{what}: expected > 0 {unit}, got {value}")
    return value


class SelfCollisionSchema(Schema):
    pairs: list[Any]
    margin: float = 0.0
    spheres: int = 3

    @field_validator("pairs")
    @classmethod
    def _pairs(cls, pairs: list[Any]) -> list[Any]:
        if not pairs:
            raise invalid("expected at least one pair of link names")
        for i, pair in enumerate(pairs):
            if not (isinstance(pair, list) and len(pair) == 2 and all(isinstance(n, str) and n for n in pair)):
                raise invalid(f"expected two link names [a, b], got {pair!r}", f"[{i}]")
            if pair[0] == pair[1]:
                raise invalid(f"a link cannot collide with itself: {pair!r}", f"[{i}]")
        return pairs

    @field_validator("margin")
    @classmethod
    def _margin(cls, value: float) -> float:
        if value < 0:
            raise invalid(f"a distance between links: expected >= 0 m, got {value}")
        return value

    @field_validator("spheres")
    @classmethod
    def _spheres(cls, value: int) -> int:
        if not 1 <= value <= 8:
            raise invalid(f"spheres per link: expected an integer in [1, 8], got {value}")
        return value


class SolverSchema(Schema):
    ipopt: dict[str, Any] = {}


class GuessSchema(Schema):
    pose: dict[str, Any] = {}

    @field_validator("pose")
    @classmethod
    def _angles(cls, pose: dict[str, Any]) -> dict[str, Any]:
        for key, value in pose.items():
            if not is_number(value):
                raise invalid(f"expected a joint angle in radians, got {value!r}", str(key))
        return pose


def _cost_weights(value: Any) -> Any:
    if not isinstance(value, Mapping):
        raise expected("Mapping", value)
    unknown = sorted(str(k) for k in value if k not in COST_TERMS)
    if unknown:
        raise invalid(f"unknown key (allowed: {', '.join(sorted(COST_TERMS))})", unknown[0])
    for key, weight in value.items():
        if not is_number(weight):
            raise invalid(f"expected float, got {type(weight).__name__} {weight!r}", str(key))
    weights = {str(k): float(w) for k, w in value.items()}
    if any(w < 0 for w in weights.values()):
        raise invalid("cost weights must be non-negative")
    return weights


def _interval_counts(value: Any) -> Any:
    if not isinstance(value, Mapping):
        raise expected("Mapping", value)
    for key, count in value.items():
        if not isinstance(count, int) or isinstance(count, bool):
            raise invalid(f"expected int, got {type(count).__name__} {count!r}", str(key))
        if count < 1:
            raise invalid(f"a number of intervals: expected an integer >= 1, got {count!r}", str(key))
    return dict(value)


def _period(value: Any) -> Any:
    if not isinstance(value, str | int | float):
        raise expected("str or int or float", value)
    if isinstance(value, bool) or (isinstance(value, str) and value not in {p.value for p in Period}):
        choices = ", ".join(p.value for p in Period)
        raise invalid(f"expected one of {choices} or a duration in seconds, got {value!r}")
    if isinstance(value, str):
        return value
    return float(value)


def _non_negative_height(value: float) -> float:
    if value < 0:
        raise invalid(f"a height above the ground: expected >= 0, got {value}")
    return value


class ProblemSchema(Schema):
    """A whole problem file, in the order its keys are checked."""

    name: str
    robot: str
    stance: str
    domains: list[DomainSchema]
    mirror: bool = True
    outputs: OutputsSchema
    friction: Annotated[FrictionModel, choice(FrictionModel)] = FrictionModel.PYRAMID
    clearance: Annotated[ClearanceSchema | None, not_null("Mapping")] = None
    output_bounds: dict[str, Pair] = {}
    joint_bounds: dict[str, Pair] = {}
    lateral_spacing: Annotated[LateralSpacingSchema | None, not_null("Mapping")] = None
    costs: Annotated[dict[str, float], BeforeValidator(_cost_weights)] = {"torque": 1.0}
    speeds: Floats
    solver: SolverSchema = SolverSchema()
    output: Annotated[str | None, not_null("str")] = None
    guess: GuessSchema = GuessSchema()
    ground_margin: float = 0.0
    period: Annotated[str | float, BeforeValidator(_period)] = "free"
    touchdown: Annotated[TouchdownSchema | None, not_null("Mapping")] = None
    self_collision: Annotated[SelfCollisionSchema | None, not_null("Mapping")] = None
    standing: Annotated[str | None, not_null("str")] = None
    integrator: Annotated[Integrator, choice(Integrator)] = Integrator.TRAPEZOIDAL
    cold_start: Annotated[ColdStart, choice(ColdStart)] = ColdStart.DIRECT
    relaxed_intervals: Annotated[dict[str, int] | None, BeforeValidator(_interval_counts)] = None
    warm_start: Annotated[WarmStart, choice(WarmStart)] = WarmStart.PRIMAL
    continuation: Annotated[Continuation, choice(Continuation)] = Continuation.SEQUENTIAL
    variable_scaling: Annotated[VariableScaling, choice(VariableScaling)] = VariableScaling.NONE

    @field_validator("ground_margin")
    @classmethod
    def _ground_margin(cls, value: float) -> float:
        return _non_negative_height(value)


def validate_problem(mapping: dict[str, Any], file: Path) -> ProblemSchema:
    """The problem file's mapping, validated against :class:`ProblemSchema`."""
    try:
        return ProblemSchema.model_validate(mapping)
    except ValidationError as exc:
        raise config_error(file, exc) from None
