"""A gait in the service's download formats: JSON (orjson, numpy arrays written directly), npz (no pickles: strings
are unicode arrays) and a library file holding that gait alone (written by the library writer, so it validates and
reads back with the reader API)."""

from __future__ import annotations

import io
import tempfile
from pathlib import Path
from typing import Any

import numpy as np
import orjson

from hybridopt.gaitlib import GaitData, LibraryHeader, write_library

NODE_ARRAYS = (
    *("t", "domain_index", "q", "v", "a", "tau", "contact_wrench", "contact_point", "outputs", "outputs_dot"),
    *("bezier", "domain_durations"),
)


def dumps(value: dict[str, Any]) -> bytes:
    """JSON of a dict of numbers and numpy arrays: orjson writes arrays directly, each float in its shortest
    round-trip form (what a reader parses back bit for bit)."""
    ready = {
        k: (v.tolist() if v.dtype.kind in "USO" else np.ascontiguousarray(v)) if isinstance(v, np.ndarray) else v
        for k, v in value.items()
    }
    return orjson.dumps(ready, option=orjson.OPT_SERIALIZE_NUMPY)


def gait_arrays(data: GaitData) -> dict[str, np.ndarray]:
    """A gait's arrays as plain (non-object) numpy arrays: what npz holds and ``np.load`` reads without pickle."""
    arrays = {k: np.asarray(getattr(data, k)) for k in NODE_ARRAYS}
    arrays["contact_names"] = np.array(data.contact_names, dtype=str)
    arrays["contact_bodies"] = np.array(data.contact_bodies, dtype=str)
    arrays["domains"] = np.array(data.domains, dtype=str)
    for key in ("speed", "step_length", "step_duration"):
        arrays[key] = np.asarray(float(getattr(data, key)))
    return arrays


def gait_json(name: str, data: GaitData) -> bytes:
    """The gait's node arrays and attributes as JSON."""
    return dumps(_gait_dict(name, data))


def _gait_dict(name: str, data: GaitData) -> dict[str, Any]:
    return {
        "name": name,
        **gait_arrays(data),
        **{key: float(getattr(data, key)) for key in ("speed", "step_length", "step_duration")},
        "converged": bool(data.converged),
        "solver_status": data.solver_status,
        "iterations": int(data.iterations),
        "solve_time_s": float(data.solve_time_s),
        "objective": float(data.objective),
        "max_constraint_violation": float(data.max_constraint_violation),
    }


def gait_npz(data: GaitData) -> bytes:
    buf = io.BytesIO()
    np.savez(buf, **gait_arrays(data))
    return buf.getvalue()


def gait_h5(header: LibraryHeader, name: str, data: GaitData) -> bytes:
    """A library file holding this gait alone, written by the library writer (so it validates and reads back)."""
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / f"{name}.h5"
        write_library(path, header, {name: data})
        return path.read_bytes()
