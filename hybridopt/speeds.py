"""What a list of gait speeds must be, checked where speeds enter (problem files, ``--speeds``), before any solve.

A negative speed reaches IPOPT and fails there only after many iterations; two speeds that round to the same
gait name (``v0_450``: to 1 mm/s) silently keep only one gait; a walking or running gait at zero speed is not a
gait of the library. Only a problem without the left/right relabelling (a standing pose) holds still, at its one
speed 0.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

# faster than any legged machine or animal runs (a sprinter peaks near 12.4 m/s, a cheetah near 30): a larger
# number is a typo or a unit mistake, refused before it reaches IPOPT
MAX_SPEED = 40.0


def speed_label(speed: float) -> str:
    """The speed as gait names write it (to 1 mm/s, :func:`hybridopt.solve.continuation.gait_name`)."""
    return f"{speed:.3f}"


def speeds_problem(speeds: Sequence[float], standing: bool = False) -> str | None:
    """What is wrong with ``speeds`` (m/s), or None. ``standing``: the problem may be solved at the single speed 0
    (a problem without mirror relabelling, such as a standing pose)."""
    if not speeds:
        return "at least one speed is required"
    bad = [s for s in speeds if not math.isfinite(s) or s < 0]
    if bad:
        return f"each must be finite and positive (m/s), got {bad[0]}"
    too_fast = [s for s in speeds if s > MAX_SPEED]
    if too_fast:
        return f"each must be at most {MAX_SPEED:g} m/s, got {too_fast[0]:g}"
    if 0.0 in speeds and not (standing and len(speeds) == 1):
        if standing:
            return "a standing problem is solved at the single speed 0"
        return "speed 0 is not a gait (only a standing pose, a problem with 'mirror: false', stands at speed 0)"
    seen: dict[str, float] = {}
    for s in speeds:
        label = speed_label(s)
        if label in seen:
            name = "v" + label.replace(".", "_")
            same = "is given twice" if seen[label] == s else f"and {seen[label]} are the same gait ({name})"
            return f"speed {s} {same}: speeds must be distinct to 1 mm/s"
        seen[label] = s
    return None
