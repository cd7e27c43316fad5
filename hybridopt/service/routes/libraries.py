"""The routes of the served libraries: the list, each library's metadata and file, a gait in the download formats,
the reference sampled in time, and a gait's figure and meshcat page.
"""

from __future__ import annotations

import asyncio
import math
from collections.abc import Callable
from typing import Annotated, Any, Literal

import orjson
from fastapi import FastAPI, HTTPException, Query, Request
from fastapi.responses import FileResponse, Response

from hybridopt.gaitlib import GaitLibraryError
from hybridopt.service.catalog import Entry, UnknownLibraryError, check_name
from hybridopt.service.formats import binary_answer, binary_parts, dumps, gait_h5, gait_json, gait_npz
from hybridopt.service.references import SamplingError, check_speed, sample_reference
from hybridopt.service.services import Services
from hybridopt.service.streaming import stream

STREAM_ABOVE = 2 * 2**20  # answers larger than this go out in chunks
LOOP_SAMPLES = 2000  # references up to this many samples are made on the event loop, longer ones in a thread


def _with_speed(body: bytes, speed: float) -> bytes:
    """A JSON object's bytes with ``"speed"`` as its first member (one copy of the body)."""
    return b"".join((b'{"speed":', orjson.dumps(speed), b",", memoryview(body)[1:]))


def gait_of(entry: Entry, gait: str) -> str:
    """The gait a path names in ``entry``'s library: a plain name, not the standing pose, and there (404 if not)."""
    check_name(gait, "gait")
    if gait == "standing" and entry.library.standing is not None:
        raise HTTPException(400, "the standing pose is not served as a gait")
    if gait not in entry.library:
        raise HTTPException(404, f"no gait {gait!r} in {entry.name}; gaits: {', '.join(entry.library.names)}")
    return gait


def add_library_routes(app: FastAPI, svc: Callable[[], Services], entry_of: Callable[[str], Entry]) -> None:
    """The ``/libraries`` routes on ``app``; ``entry_of`` gives the served library a path names (404 if none)."""

    @app.get("/libraries")
    def libraries() -> list[dict[str, Any]]:
        """Every library: robot, gait count, speed range, the file's sha256 and its verification summary."""
        s = svc()
        out = []
        for name in s.catalog.names():
            try:
                out.append(s.catalog.summary(s.catalog.get(name)))
            except (UnknownLibraryError, GaitLibraryError) as exc:  # replaced or damaged meanwhile: say so, go on
                out.append({"name": name, "error": str(exc)})
        return out

    @app.get("/libraries/{lib}")
    def library(lib: str) -> dict[str, Any]:
        """The metadata: outputs, domains, joint names, conventions, the gaits and the torque limits."""
        return svc().catalog.metadata(entry_of(lib))

    @app.get("/libraries/{lib}/library.h5")
    def library_file(lib: str, request: Request) -> Response:
        """The library file itself, streamed, with its sha256 as ETag (what clients cache by)."""
        entry = entry_of(lib)
        etag = f'"{entry.sha256}"'
        if request.headers.get("if-none-match") == etag:
            return Response(status_code=304, headers={"ETag": etag})
        return FileResponse(
            entry.path,
            media_type="application/x-hdf5",
            filename=f"{entry.name}.h5",
            headers={"ETag": etag, "X-Content-SHA256": entry.sha256},
            stat_result=None,
        )

    @app.get("/libraries/{lib}/gaits/{gait}")
    def gait(lib: str, gait: str, format: Literal["json", "npz", "h5", "robot_rl"] = "json") -> Response:
        """One gait's node arrays and attributes: JSON, or npz, a one-gait h5 library, or robot_rl YAML (zip)."""
        entry = entry_of(lib)
        name = gait_of(entry, gait)
        data = entry.library.gait(name).data
        if format == "json":
            return Response(gait_json(name, data), media_type="application/json")
        if format == "npz":
            return stream(gait_npz(data), "application/octet-stream", f"{entry.name}_{name}.npz")
        if format == "h5":
            return stream(gait_h5(entry.library.header, name, data), "application/x-hdf5", f"{entry.name}_{name}.h5")
        return stream(svc().renders.robot_rl_zip(entry, name), "application/zip", f"{entry.name}_{name}_robot_rl.zip")

    @app.get("/libraries/{lib}/reference")
    async def reference(
        lib: str,
        speed: Annotated[float, Query(description="m/s, within the library's speed range")],
        rate: Annotated[float, Query(gt=0, le=2000, allow_inf_nan=False, description="samples per second")] = 200.0,
        periods: Annotated[float, Query(gt=0, le=100, allow_inf_nan=False, description="stored steps to sample")] = 2.0,
        interpolate: bool = False,
        format: Annotated[
            Literal["json", "binary"],
            Query(description="json, or binary: the same fields with the arrays as raw little-endian bytes"),
        ] = "json",
    ) -> Response:
        """The reference sampled in time: q, v, τ, outputs, domain and contacts of the nearest gait, or of the gait
        interpolated between the neighbours (``interpolate=true``); equal to the reader API's numbers.
        ``format=binary``: a 4-byte little-endian header length, a JSON header (the other fields, and for each
        array its dtype, shape and offset) and the arrays' bytes (``hybridopt.service.formats``).

        Served on the event loop (a short burst of numpy and orjson, which a thread hop would only slow down);
        only reading a new or changed library file goes to a thread."""
        if not math.isfinite(speed):
            raise SamplingError(f"speed {speed}: expected a finite number (m/s)")
        s = svc()
        entry = s.catalog.loaded(lib) or await asyncio.to_thread(entry_of, lib)
        # the nearest gait's reference is the same for every speed nearest to it but for the speed itself, which
        # is written into each answer: kept once per gait
        if interpolate:
            key: tuple[Any, ...] = (entry.sha256, speed, rate, periods, True, format)
        else:
            check_speed(entry.library, speed)
            key = (entry.sha256, entry.library.nearest(speed).name, rate, periods, False, format)
        cached = s.references.get(key)
        if cached is None:

            def make() -> Any:
                ref = sample_reference(entry.library, speed, rate=rate, periods=periods, interpolate=interpolate)
                if not interpolate:
                    del ref["speed"]
                ref = {"library": entry.name, "sha256": entry.sha256, **ref}
                return dumps(ref) if format == "json" else binary_parts(ref)

            samples = periods * rate * float(entry.library.nearest(speed).step_duration)
            cached = make() if samples <= LOOP_SAMPLES else await asyncio.to_thread(make)  # long: not on the loop
            s.references.put(key, cached, len(cached) if format == "json" else len(cached[1]))
        if format == "binary":
            fields, data = cached
            body = binary_answer(fields if interpolate else {"speed": speed, **fields}, data)
            media_type = "application/octet-stream"
        else:
            body = cached if interpolate else _with_speed(cached, speed)
            media_type = "application/json"
        if len(body) > STREAM_ABOVE:
            return stream(body, media_type)
        return Response(body, media_type=media_type)

    @app.get("/libraries/{lib}/gaits/{gait}/plot.png")
    def plot(lib: str, gait: str, kind: Literal["gait", "library"] = "gait") -> Response:
        """The gait figure (outputs vs Bézier, torques vs limits, contact forces), or with kind=library the
        library figure (``hybridopt plot``)."""
        entry = entry_of(lib)
        name = gait_of(entry, gait)
        return Response(svc().renders.plot_png(entry, name, kind), media_type="image/png")

    @app.get("/libraries/{lib}/gaits/{gait}/view")
    def view(lib: str, gait: str) -> Response:
        """The meshcat page of the gait (``hybridopt view --html``): two steps played in a loop."""
        entry = entry_of(lib)
        name = gait_of(entry, gait)
        return FileResponse(svc().renders.view_html(entry, name), media_type="text/html")
