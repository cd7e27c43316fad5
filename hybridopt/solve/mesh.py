"""A problem on another mesh (the same domains with other interval counts), and a solution carried between meshes.

A cold start's first stage only has to find the shape of a motion, and a coarse mesh finds it for less: the G1
running problem's relaxed stage on 8 + 8 intervals instead of 16 + 20 builds in 8.5 s instead of 18.4 s and takes
0.13 s per iteration instead of 0.16 s (each beside the full NLP's build).
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pinocchio as pin

from hybridopt.problem import ProblemConfig
from hybridopt.transcription.multiple_shooting import GaitTranscription


def with_intervals(config: ProblemConfig, intervals: dict[str, int]) -> ProblemConfig:
    """``config`` with the named domains discretized into ``intervals[name]`` intervals (the others as they are)."""
    unknown = set(intervals) - {d.name for d in config.system.domains}
    if unknown:
        raise KeyError(f"{config.name}: no domain named {', '.join(sorted(unknown))}")
    domains = tuple(dataclasses.replace(d, intervals=intervals.get(d.name, d.intervals)) for d in config.system.domains)
    return dataclasses.replace(config, system=dataclasses.replace(config.system, domains=domains))


def resample(source: GaitTranscription, target: GaitTranscription, x: np.ndarray) -> np.ndarray:
    """The decision vector ``x`` of ``source`` on the mesh of ``target``.

    Per domain, the node values are interpolated piecewise linearly in the domain's phase (node k of n at k/(n−1):
    the same times for any duration), configurations on the configuration manifold (``pin.interpolate``, so a
    free-flyer's quaternion stays a unit quaternion). Blocks without nodes (durations, curve coefficients, step
    length, impact velocities and impulses) are copied. The result satisfies the dynamics only to the coarse mesh's
    accuracy: it is a start, not a solution."""
    model = target.robot.model
    out = target.nlp.initial_guess()
    sources = {var.name: var for var in source.vars.every()}
    for var in target.vars.every():
        if var.name not in sources:
            raise KeyError(f"{target.config.name}: the source mesh has no variable {var.name!r}")
        value = source.nlp.value(x, sources[var.name])
        if value.shape == var.shape:
            target.nlp.set_initial(out, var, value)
            continue
        if not var.per_node or value.shape[0] != var.shape[0]:
            raise ValueError(f"{var.name}: shape {value.shape} cannot be carried to {var.shape}")
        s_from, s_to = np.linspace(0.0, 1.0, value.shape[1]), np.linspace(0.0, 1.0, var.shape[1])
        if var.configuration:
            left = np.clip(np.searchsorted(s_from, s_to, side="right") - 1, 0, len(s_from) - 2)
            fraction = (s_to - s_from[left]) / (s_from[left + 1] - s_from[left])
            pairs = zip(left, fraction, strict=True)
            nodes = [pin.interpolate(model, value[:, j], value[:, j + 1], t) for j, t in pairs]
            target.nlp.set_initial(out, var, np.column_stack(nodes))
        else:
            target.nlp.set_initial(out, var, np.array([np.interp(s_to, s_from, row) for row in value]))
    return out
