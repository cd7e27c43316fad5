"""The records a gait library holds (:class:`GaitData` per gait, :class:`LibraryHeader` per file) and the names
the HDF5 schema gives their parts.

The writer (:mod:`hybridopt.gaitlib`), the reader (:mod:`hybridopt.library_reader`) and the validation all take
the layout from here, so the three cannot disagree about what a group holds. Only numpy and h5py are imported.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from datetime import UTC, datetime

import h5py
import numpy as np

SCHEMA = "hybridopt.gaitlib"
SCHEMA_VERSION = 1
Q_CONVENTION = (
    "pinocchio: q = [p_world(3), quat x,y,z,w (4), joints]; "
    "v = [v_linear base frame (3), omega base frame (3), joint rates]"
)

# every string the schema stores (attributes and datasets) is UTF-8
STRING_DTYPE = h5py.string_dtype("utf-8")
# Node arrays of a gait group, in the order they are validated; an interpolated gait has none of them.
NODE_ARRAYS = (
    "t",
    "domain_index",
    "q",
    "v",
    "a",
    "tau",
    "contact_wrench",
    "contact_point",
    "outputs",
    "outputs_dot",
)
NODE_STRINGS = ("contact_names", "contact_bodies")
RESERVED = {*NODE_ARRAYS, *NODE_STRINGS, "bezier"}
FLOAT_ATTRS = (
    "speed",
    "step_length",
    "step_duration",
    "solve_time_s",
    "objective",
    "max_constraint_violation",
)
HEADER_ATTRS = (
    "robot",
    "robot_model_sha256",
    "hybridopt_version",
    "created",
    "problem_yaml",
    "q_convention",
)


@dataclass(kw_only=True)
class GaitData:
    """Everything one gait group holds (units SI; see library/README.md for every field).

    Node arrays are None only for a gait made by `GaitLibrary.interpolate`; the writer requires all of them.
    `extra` holds additional named arrays stored in the gait group, so new data can be added without a new
    schema version (readers of version 1 that do not know a name simply carry it along).
    """

    speed: float
    step_length: float
    step_duration: float
    domains: list[str]
    domain_durations: np.ndarray
    bezier: np.ndarray
    converged: bool
    solver_status: str
    iterations: int
    solve_time_s: float
    objective: float
    max_constraint_violation: float
    t: np.ndarray | None = None
    domain_index: np.ndarray | None = None
    q: np.ndarray | None = None
    v: np.ndarray | None = None
    a: np.ndarray | None = None
    tau: np.ndarray | None = None
    contact_wrench: np.ndarray | None = None
    contact_point: np.ndarray | None = None
    contact_names: list[str] | None = None
    contact_bodies: list[str] | None = None
    outputs: np.ndarray | None = None
    outputs_dot: np.ndarray | None = None
    extra: dict[str, np.ndarray] = field(default_factory=dict)


@dataclass(kw_only=True)
class LibraryHeader:
    """File-level metadata: provenance (robot, model hash, version, time, problem text) and the index maps
    (joint order of tau, where each actuated joint sits in v, the names and kinds of the outputs)."""

    robot: str
    robot_model_sha256: str
    hybridopt_version: str
    problem_yaml: str
    joint_names: list[str]
    actuated_v_index: np.ndarray
    output_names: list[str]
    output_kinds: list[str]
    created: str = field(default_factory=lambda: datetime.now(UTC).isoformat(timespec="seconds"))
    q_convention: str = Q_CONVENTION
    # gait name -> why it is missing: only a library written with some gaits failed (``sweep --allow-partial``)
    failed_gaits: dict[str, str] = field(default_factory=dict)
