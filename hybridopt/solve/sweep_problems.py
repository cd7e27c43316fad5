"""A sweep's problems: the base problem file with the grid's non-speed keys set, one problem per combination of
their values.

Each variant is parsed and checked exactly as the file itself would be, and its text (which its library stores)
says where it came from, so every reader takes a sweep's library as an ordinary library of its own problem.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import yaml

from hybridopt.problem import ProblemConfig, load_problem
from hybridopt.solve.grid import SPEED, Axis, GridError
from hybridopt.yamlio import load_yaml_mapping

Variant = tuple[float, ...]  # the values of the axes other than speed: one problem, one library


def _set_key(mapping: dict[str, Any], key: str, value: float, file: Path) -> None:
    """Set the dotted ``key`` (list items by index) of a parsed problem file; every part but the last must exist."""
    parts = key.split(".")
    node: Any = mapping
    for depth, part in enumerate(parts):
        last = depth == len(parts) - 1
        where = ".".join(parts[: depth + 1])
        if isinstance(node, list):
            if not part.isdigit() or int(part) >= len(node):
                raise GridError(f"--grid {key}: {file.name} has no item {where} ({len(node)} items there)")
            index: Any = int(part)
        elif isinstance(node, dict):
            if part not in node and not last:
                raise GridError(f"--grid {key}: {file.name} has no key {where}")
            index = part
        else:
            raise GridError(f"--grid {key}: {'.'.join(parts[:depth])} in {file.name} is a value, not a mapping or list")
        if last:
            node[index] = int(value) if float(value).is_integer() else value  # as YAML reads a whole number
        else:
            node = node[index]


def variant_problem(path: Path, axes: list[Axis], values: Variant) -> ProblemConfig:
    """The problem file at ``path`` with the non-speed axes' keys set to ``values``, parsed and checked as the file
    itself would be; its text (stored in its library) says where it came from."""
    others = [a for a in axes if a.key != SPEED]
    if not others:
        return load_problem(path)
    mapping = load_yaml_mapping(path)
    for axis, value in zip(others, values, strict=True):
        _set_key(mapping, axis.key, value, path)
    setting = ", ".join(a.label(v) for a, v in zip(others, values, strict=True))
    text = f"# {path.name} with {setting} (hybridopt sweep)\n" + yaml.safe_dump(mapping, sort_keys=False)
    return load_problem(path, text=text)
