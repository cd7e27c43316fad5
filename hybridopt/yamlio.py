"""Reading YAML with errors that name the file, key path and problem (see :class:`ConfigError`)."""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import Any

import yaml

from hybridopt.errors import ConfigError

_MISSING = object()


def load_yaml_mapping(path: str | Path) -> dict[str, Any]:
    path = Path(path)
    if not path.is_file():
        raise ConfigError(path, "", "file does not exist")
    return load_yaml_text(path.read_text(), path)


def load_yaml_text(text: str, path: str | Path) -> dict[str, Any]:
    """Parse YAML text that came from ``path`` (errors name it)."""
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f" (line {mark.line + 1}, column {mark.column + 1})" if mark is not None else ""
        raise ConfigError(path, "", f"not valid YAML{where}: {getattr(exc, 'problem', exc)}") from None
    if not isinstance(data, Mapping):
        raise ConfigError(path, "", f"expected a mapping at the top level, got {type(data).__name__}")
    return dict(data)


class Section:
    """A mapping in a config file that remembers where it came from, so every lookup can report its key path."""

    def __init__(self, data: Mapping[str, Any], file: str | Path | None, path: str = ""):
        if not isinstance(data, Mapping):
            raise ConfigError(file, path, f"expected a mapping, got {type(data).__name__}")
        self.data = dict(data)
        self.file = file
        self.path = path

    def key(self, name: str) -> str:
        if not name:
            return self.path
        return f"{self.path}.{name}" if self.path else name

    def error(self, name: str, problem: str) -> ConfigError:
        return ConfigError(self.file, self.key(name), problem)

    def __contains__(self, name: str) -> bool:
        return name in self.data

    def get(self, name: str, kind: type | tuple[type, ...] = object, default: Any = _MISSING) -> Any:
        if name not in self.data:
            if default is _MISSING:
                raise self.error(name, "required key is missing")
            return default
        value = self.data[name]
        if kind is float and isinstance(value, int) and not isinstance(value, bool):
            value = float(value)
        if not isinstance(value, kind) or (isinstance(value, bool) and kind in (int, float)):
            expected = kind.__name__ if isinstance(kind, type) else " or ".join(k.__name__ for k in kind)
            raise self.error(name, f"expected {expected}, got {type(value).__name__} {value!r}")
        return value

    def section(self, name: str, default: Any = _MISSING) -> Section:
        value = self.get(name, Mapping, default)
        return Section(value, self.file, self.key(name))

    def floats(self, name: str, length: int | None = None, default: Any = _MISSING) -> list[float]:
        value = self.get(name, list, default)
        if not all(isinstance(x, int | float) and not isinstance(x, bool) for x in value):
            raise self.error(name, f"expected a list of numbers, got {value!r}")
        if length is not None and len(value) != length:
            raise self.error(name, f"expected {length} numbers, got {len(value)}")
        return [float(x) for x in value]

    def reject_unknown(self, allowed: set[str]) -> None:
        unknown = sorted(set(self.data) - allowed)
        if unknown:
            raise self.error(unknown[0], f"unknown key (allowed: {', '.join(sorted(allowed))})")

    def items(self):
        return self.data.items()
