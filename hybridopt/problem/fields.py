"""The building blocks of the problem schema (:mod:`hybridopt.problem.schema`): field types that check and word
their own refusals, and the translation of pydantic's errors into :class:`~hybridopt.errors.ConfigError`.

A refusal is a ``PydanticCustomError`` of type ``config`` that carries the problem in the words users know and,
where it concerns a sub-key (an unknown key, a list item), that key; everything else pydantic reports (a missing
key, a wrong type) is worded here the way the problem files' messages always read."""

from __future__ import annotations

from collections.abc import Callable
from enum import Enum
from pathlib import Path
from typing import Annotated, Any

from pydantic import BeforeValidator, ValidationError
from pydantic_core import PydanticCustomError

from hybridopt.errors import ConfigError


def invalid(problem: str, key: str = "") -> PydanticCustomError:
    """A problem with the value being validated, or with its sub-key ``key``."""
    return PydanticCustomError("config", "{problem}", {"problem": problem, "key": key})


def is_number(value: Any) -> bool:
    """An int or a float: YAML's ``true`` is a bool, never a number."""
    return isinstance(value, int | float) and not isinstance(value, bool)


def expected(kind: str, value: Any) -> PydanticCustomError:
    """A value of the wrong type, named with the type it has and the value itself."""
    return invalid(f"expected {kind}, got {type(value).__name__} {value!r}")


def numbers(length: int | None) -> BeforeValidator:
    """A list of numbers (of ``length`` numbers unless None), as a tuple of floats."""

    def check(value: Any) -> Any:
        if not isinstance(value, list):
            raise expected("list", value)
        if not all(is_number(x) for x in value):
            raise invalid(f"expected a list of numbers, got {value!r}")
        if length is not None and len(value) != length:
            raise invalid(f"expected {length} numbers, got {len(value)}")
        return tuple(float(x) for x in value)

    return BeforeValidator(check)


def names(problem: str) -> BeforeValidator:
    """A list of names (strings); ``problem`` words the refusal of a list that holds anything else."""

    def check(value: Any) -> Any:
        if not isinstance(value, list):
            raise expected("list", value)
        if not all(isinstance(x, str) for x in value):
            raise invalid(problem)
        return value

    return BeforeValidator(check)


def choice(enum: type[Enum], message: Callable[[str, str], str] | None = None) -> BeforeValidator:
    """A string that must be a value of ``enum``; ``message(value, choices)`` words the refusal."""

    def check(value: Any) -> Any:
        if isinstance(value, enum):
            return value
        if not isinstance(value, str):
            raise expected("str", value)
        choices = ", ".join(str(e.value) for e in enum)
        if value not in {e.value for e in enum}:
            raise invalid(message(value, choices) if message else f"expected one of {choices}, got {value!r}")
        return enum(value)

    return BeforeValidator(check)


def not_null(kind: str) -> BeforeValidator:
    """An optional key that, when written, holds a ``kind``: a file may leave it out but not write ``null``."""

    def check(value: Any) -> Any:
        if value is None:
            raise expected(kind, value)
        return value

    return BeforeValidator(check)


def one_of(values: tuple[str, ...]) -> BeforeValidator:
    """A string that must be one of ``values`` (for keys whose values are no Enum: axes, angles)."""

    def check(value: Any) -> Any:
        if not isinstance(value, str):
            raise expected("str", value)
        if value not in values:
            raise invalid(f"expected one of {', '.join(values)}, got {value!r}")
        return value

    return BeforeValidator(check)


def unknown_choice(what: str) -> Callable[[str, str], str]:
    """The wording of a refused ``what`` (a guard, a reset) for :func:`choice`."""
    return lambda value, choices: f"unknown {what} {value!r} (expected one of {choices})"


Pair = Annotated[tuple[float, float], numbers(2)]
Floats = Annotated[tuple[float, ...], numbers(None)]


# pydantic's type errors, by the type the problem files' messages always named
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
    """pydantic's error location as a key path (``domains[0].exit.guard``), without the tags pydantic adds for
    validator functions and union members, and with the refusal's own sub-key ``tail``."""
    key = ""
    for part in loc:
        if isinstance(part, int):
            key += f"[{part}]"
        elif not part.startswith(("function-", "nullable", "json-or-python", "lax-or-strict")) and "[" not in part:
            key = f"{key}.{part}" if key else part
    if tail:
        key = key + tail if tail.startswith("[") else (f"{key}.{tail}" if key else tail)
    return key


def config_error(file: Path, exc: ValidationError) -> ConfigError:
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
