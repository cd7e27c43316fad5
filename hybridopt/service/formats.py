"""A gait in the service's download formats: JSON (orjson, numpy arrays written directly), npz (no pickles: strings
are unicode arrays) and a library file holding that gait alone (written by the library writer, so it validates and
reads back with the reader API); and the reference's binary answer.

The binary answer (``/reference?format=binary``) is the JSON answer with its numeric arrays taken out as raw
little-endian bytes: a 4-byte little-endian length, that many bytes of JSON (every other field, plus ``arrays``:
each array's ``dtype`` in numpy's notation, ``shape`` and byte ``offset`` in the data that follows), then the
data, each array starting at a multiple of 8 bytes from the body's start. The numbers are the JSON answer's bit for
bit; writing and reading them is a copy, where JSON costs a decimal conversion of every float on both sides (and
npz a zip archive's bookkeeping per array, which for a reference's two dozen small arrays costs more than JSON).
"""

from __future__ import annotations

import io
import struct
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


def binary_parts(value: dict[str, Any]) -> tuple[dict[str, Any], bytes]:
    """The binary answer of ``value`` in two parts: the header's fields (the arrays' entries included) and the
    arrays' data, so that a field such as the speed can be added per request without copying the data twice."""
    fields: dict[str, Any] = {}
    arrays: dict[str, dict[str, Any]] = {}
    chunks: list[bytes] = []
    offset = 0
    for key, v in value.items():
        if not (isinstance(v, np.ndarray) and v.dtype.kind in "biuf"):
            fields[key] = v.tolist() if isinstance(v, np.ndarray) else v
            continue
        a = np.ascontiguousarray(v, dtype=v.dtype.newbyteorder("<"))
        arrays[key] = {"dtype": a.dtype.str, "shape": list(a.shape), "offset": offset}
        data = a.tobytes()
        chunks.append(data + bytes(-len(data) % 8))
        offset += len(chunks[-1])
    return {**fields, "arrays": arrays}, b"".join(chunks)


def binary_answer(fields: dict[str, Any], data: bytes) -> bytes:
    """The body: header length, header (padded with spaces to a multiple of 8 bytes from the start), data."""
    header = orjson.dumps(fields, option=orjson.OPT_SERIALIZE_NUMPY)
    header += b" " * (-(4 + len(header)) % 8)
    return b"".join((struct.pack("<I", len(header)), header, data))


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
