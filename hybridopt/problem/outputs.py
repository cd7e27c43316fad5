"""The output kinds a problem file may name, and the keys each kind needs: the one place that lists them."""

from __future__ import annotations

from dataclasses import dataclass

# per kind, the keys it needs, in the order of a default output name (tuples: names must not depend on the hash seed)
OUTPUT_KINDS = {
    "joint": ("joint",),
    "com": ("axis",),
    "frame_position": ("frame", "axis"),
    "frame_rpy": ("frame", "angle"),
}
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
