"""The problem file's schema (pydantic): the shape, types and local ranges of every key.

Each model rejects unknown keys and reports every mistake as a :class:`~hybridopt.errors.ConfigError` naming the
file, the key path and the problem, in the words the hand-written checks used before, so the messages users and
tests know stay. Checks that relate keys to each other (output names, domain names, the period against the
durations) are in :mod:`hybridopt.problem.load`, which builds the typed configs from a validated file.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from enum import Enum
from pathlib import Path
from typing import Annotated, Any

from pydantic import BaseModel, BeforeValidator, ConfigDict, Field, ValidationError, field_validator, model_validator
from pydantic_core import PydanticCustomError

from hybridopt.errors import ConfigError
from hybridopt.hybrid import GuardKind, ResetKind
from hybridopt.problem.choices import (
    ColdStart,
    Continuation,
    FrictionModel,
    Integrator,
    StanceSide,
    VariableScaling,
    WarmStart,
)
from hybridopt.problem.outputs import ANGLES, AXES, OUTPUT_KINDS, unknown_kind_problem
from hybridopt.problem.specs import COST_TERMS


def invalid(problem: str, key: str = "") -> PydanticCustomError:
    """A problem with the value being validated, or with its sub-key ``key``."""
    return PydanticCustomError("config", "{problem}", {"problem": problem, "key": key})


def _is_number(value: Any) -> bool:
    return isinstance(value, int | float) and not isinstance(value, bool)


def _expected(kind: str, value: Any) -> PydanticCustomError:
    return invalid(f"expected {kind}, got {type(value).__name__} {value!r}")


def _numbers(length: int | None) -> BeforeValidator:
    def check(value: Any) -> Any:
        if not isinstance(value, list):
            raise _expected("list", value)
        if not all(_is_number(x) for x in value):
            raise invalid(f"expected a list of numbers, got {value!r}")
        if length is not None and len(value) != length:
            raise invalid(f"expected {length} numbers, got {len(value)}")
        return tuple(float(x) for x in value)

    return BeforeValidator(check)


def _names(problem: str) -> BeforeValidator:
    def check(value: Any) -> Any:
        if not isinstance(value, list):
            raise _expected("list", value)
        if not all(isinstance(x, str) for x in value):
            raise invalid(problem)
        return value

    return BeforeValidator(check)


def _choice(enum: type[Enum], message: Callable[[str, str], str] | None = None) -> BeforeValidator:
    """A string that must be a value of ``enum``; ``message(value, choices)`` words the refusal."""

    def check(value: Any) -> Any:
        if isinstance(value, enum):
            return value
        if not isinstance(value, str):
            raise _expected("str", value)
        choices = ", ".join(str(e.value) for e in enum)
        if value not in {e.value for e in enum}:
            raise invalid(message(value, choices) if message else f"expected one of {choices}, got {value!r}")
        return enum(value)

    return BeforeValidator(check)


def _one_of(values: tuple[str, ...]) -> BeforeValidator:
    def check(value: Any) -> Any:
        if not isinstance(value, str):
            raise _expected("str", value)
        if value not in values:
            raise invalid(f"expected one of {', '.join(values)}, got {value!r}")
        return value

    return BeforeValidator(check)


def _unknown(what: str) -> Callable[[str, str], str]:
    return lambda value, choices: f"unknown {what} {value!r} (expected one of {choices})"


Pair = Annotated[tuple[float, float], _numbers(2)]
Floats = Annotated[tuple[float, ...], _numbers(None)]


class Schema(BaseModel):
    """A mapping of a problem file: strict types (an int is a float, a bool is neither), no unknown keys."""

    model_config = ConfigDict(strict=True, extra="forbid", frozen=True, populate_by_name=False)

    @classmethod
    def allowed_keys(cls, data: Mapping[str, Any]) -> set[str]:
        return {f.alias or name for name, f in cls.model_fields.items()}

    @model_validator(mode="before")
    @classmethod
    def _known_keys(cls, data: Any) -> Any:
        if not isinstance(data, Mapping):
            raise invalid(f"expected a mapping, got {type(data).__name__}")
        allowed = cls.allowed_keys(data)
        unknown = sorted(str(k) for k in data if k not in allowed)
        if unknown:
            raise invalid(f"unknown key (allowed: {', '.join(sorted(allowed))})", unknown[0])
        return data


class ExitSchema(Schema):
    guard: Annotated[GuardKind | None, _choice(GuardKind, _unknown("guard"))] = None
    contact: str | None = None
    reset: Annotated[ResetKind, _choice(ResetKind, _unknown("reset"))]
    contacts: list[str] | None = None


class DomainSchema(Schema):
    name: str
    contacts: Annotated[list[str], _names("expected a list of contact names")]
    duration: Pair
    intervals: int
    fitted_outputs: Annotated[list[str], _names("expected a list of output names")] = []
    integrator: Annotated[Integrator | None, _choice(Integrator)] = None
    exit: ExitSchema


class OutputSchema(Schema):
    """One output: ``kind`` decides which of the other keys it needs (:data:`OUTPUT_KINDS`)."""

    kind: str
    name: str | None = None
    joint: str | None = None
    frame: str | None = None
    axis: Annotated[str | None, _one_of(AXES)] = None
    angle: Annotated[str | None, _one_of(ANGLES)] = None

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
    side: Annotated[StanceSide, _choice(StanceSide, lambda v, c: f"the stance side: 'left' or 'right', got {v!r}")] = (
        StanceSide.LEFT
    )


class TouchdownSchema(Schema):
    max_horizontal_speed: float | None = None
    vertical_speed: Annotated[tuple[float, float] | None, _numbers(2)] = None
    max_angular_speed: float | None = None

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
            if not _is_number(value):
                raise invalid(f"expected a joint angle in radians, got {value!r}", str(key))
        return pose


def _cost_weights(value: Any) -> Any:
    if not isinstance(value, Mapping):
        raise _expected("Mapping", value)
    unknown = sorted(str(k) for k in value if k not in COST_TERMS)
    if unknown:
        raise invalid(f"unknown key (allowed: {', '.join(sorted(COST_TERMS))})", unknown[0])
    for key, weight in value.items():
        if not _is_number(weight):
            raise invalid(f"expected float, got {type(weight).__name__} {weight!r}", str(key))
    weights = {str(k): float(w) for k, w in value.items()}
    if any(w < 0 for w in weights.values()):
        raise invalid("cost weights must be non-negative")
    return weights


def _interval_counts(value: Any) -> Any:
    if not isinstance(value, Mapping):
        raise _expected("Mapping", value)
    for key, count in value.items():
        if not isinstance(count, int) or isinstance(count, bool) or count < 1:
            raise invalid(f"a number of intervals: expected an integer >= 1, got {count!r}", str(key))
    return dict(value)


def _period(value: Any) -> Any:
    if isinstance(value, bool) or not (isinstance(value, str | int | float)):
        raise invalid(f"expected one of free, constant or a duration in seconds, got {value!r}")
    if isinstance(value, str):
        if value not in ("free", "constant"):
            raise invalid(f"expected one of free, constant or a duration in seconds, got {value!r}")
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
    friction: Annotated[FrictionModel, _choice(FrictionModel)] = FrictionModel.PYRAMID
    clearance: ClearanceSchema | None = None
    output_bounds: dict[str, Pair] = {}
    joint_bounds: dict[str, Pair] = {}
    lateral_spacing: LateralSpacingSchema | None = None
    costs: Annotated[dict[str, float], BeforeValidator(_cost_weights)] = {"torque": 1.0}
    speeds: Floats
    solver: SolverSchema = SolverSchema()
    output: str | None = None
    guess: GuessSchema = GuessSchema()
    ground_margin: float = 0.0
    period: Annotated[str | float, BeforeValidator(_period)] = "free"
    touchdown: TouchdownSchema | None = None
    self_collision: SelfCollisionSchema | None = None
    standing: str | None = None
    integrator: Annotated[Integrator, _choice(Integrator)] = Integrator.TRAPEZOIDAL
    cold_start: Annotated[ColdStart, _choice(ColdStart)] = ColdStart.DIRECT
    relaxed_intervals: Annotated[dict[str, int] | None, BeforeValidator(_interval_counts)] = None
    warm_start: Annotated[WarmStart, _choice(WarmStart)] = WarmStart.PRIMAL
    continuation: Annotated[Continuation, _choice(Continuation)] = Continuation.SEQUENTIAL
    variable_scaling: Annotated[VariableScaling, _choice(VariableScaling)] = VariableScaling.NONE

    @field_validator("ground_margin")
    @classmethod
    def _ground_margin(cls, value: float) -> float:
        return _non_negative_height(value)


_TYPE_NAMES = {
    "float_type": "float",
    "int_type": "int",
    "string_type": "str",
    "bool_type": "bool",
    "list_type": "list",
    "dict_type": "Mapping",
    "model_type": "Mapping",
    "tuple_type": "list",
}


def _key_path(loc: tuple[int | str, ...], tail: str) -> str:
    key = ""
    for part in loc:
        if isinstance(part, int):
            key += f"[{part}]"
        elif not part.startswith(("function-", "nullable", "json-or-python", "lax-or-strict")) and "[" not in part:
            key = f"{key}.{part}" if key else part
    if tail:
        key = key + tail if tail.startswith("[") else (f"{key}.{tail}" if key else tail)
    return key


def _config_error(file: Path, exc: ValidationError) -> ConfigError:
    """The first of pydantic's errors, worded as the file's key path and its problem."""
    error = exc.errors(include_url=False)[0]
    ctx = error.get("ctx") or {}
    if error["type"] == "config":
        return ConfigError(file, _key_path(error["loc"], ctx.get("key", "")), ctx["problem"])
    if error["type"] == "missing":
        return ConfigError(file, _key_path(error["loc"], ""), "required key is missing")
    if error["type"] in _TYPE_NAMES:
        value = error["input"]
        problem = f"expected {_TYPE_NAMES[error['type']]}, got {type(value).__name__} {value!r}"
        return ConfigError(file, _key_path(error["loc"], ""), problem)
    return ConfigError(file, _key_path(error["loc"], ""), error["msg"])


def validate_problem(mapping: dict[str, Any], file: Path) -> ProblemSchema:
    """The problem file's mapping, validated against :class:`ProblemSchema`."""
    try:
        return ProblemSchema.model_validate(mapping)
    except ValidationError as exc:
        raise _config_error(file, exc) from None
