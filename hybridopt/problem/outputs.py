"""The output kinds a problem file may name (from the registry, :mod:`hybridopt.output_kinds`) and the keys each
kind needs."""

from __future__ import annotations

from dataclasses import dataclass

from hybridopt.output_kinds import OUTPUT_KINDS as _KINDS

# per kind, the keys it needs, in the order of a default output name (tuples: names must not depend on the hash seed)
OUTPUT_KINDS = {name: kind.keys for name, kind in _KINDS.items()}
AXES = ("x", "y", "z")
ANGLES = ("roll", "pitch", "yaw")


@dataclass(frozen=True)
class OutputSpec:
    """One virtual-constraint output. Positions (com, frame_position) are relative to the stance foot."""

    name: str
    kind: str
    joint: str = ""
    frame: str = ""
    axis: str = ""
    angle: str = ""


def unknown_kind_problem(kind: str) -> str | None:
    """What is wrong with an output ``kind``, or None when it is one of :data:`OUTPUT_KINDS`."""
    if kind in OUTPUT_KINDS:
        return None
    return f"unknown output kind {kind!r} (expected one of {', '.join(OUTPUT_KINDS)})"


def default_output_name(kind: str, values: dict[str, str]) -> str:
    """``kind:key1:key2``, the name of an output the file leaves unnamed."""
    return ":".join([kind, *(values[key] for key in OUTPUT_KINDS[kind])])
