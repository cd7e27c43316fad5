"""The FastAPI application of ``hybridopt serve``: libraries, references, downloads, figures, jobs and the page.

Every error a request can cause is an HTTP 4xx answer whose ``detail`` names the problem; the names used in paths
are checked before any file is touched (:func:`hybridopt.service.catalog.check_name`). Writes (``POST``,
``DELETE``) need the bearer token when the server has one, compared in constant time.
"""

from __future__ import annotations

import asyncio
import hmac
import math
from collections import OrderedDict
from collections.abc import AsyncIterator, Iterator
from contextlib import asynccontextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Annotated, Any, Literal

import orjson
from fastapi import Depends, FastAPI, HTTPException, Query, Request
from fastapi.exception_handlers import request_validation_exception_handler
from fastapi.exceptions import RequestValidationError
from fastapi.openapi.docs import get_swagger_ui_html
from fastapi.responses import FileResponse, HTMLResponse, JSONResponse, Response, StreamingResponse
from fastapi.security import HTTPAuthorizationCredentials, HTTPBearer
from fastapi.staticfiles import StaticFiles
from pydantic import BaseModel, Field

from hybridopt.gaitlib import GaitLibraryError
from hybridopt.service.catalog import BadNameError, Catalog, Entry, UnknownLibraryError, check_name
from hybridopt.service.events import job_events
from hybridopt.service.formats import binary_answer, binary_parts, dumps, gait_h5, gait_json, gait_npz
from hybridopt.service.jobs import JobLimitError, JobManager, JobRequest, UnknownJobError
from hybridopt.service.problems import MAX_YAML_BYTES, ProblemError, ProblemTooLargeError, check_speeds, resolve_problem
from hybridopt.service.references import SamplingError, check_speed, sample_reference
from hybridopt.service.renders import NoRobotError, Renders
from hybridopt.service.store import QUEUED, RUNNING, JobStore

STATIC = Path(__file__).parent / "static"
MAX_BODY_BYTES = 2 * MAX_YAML_BYTES  # a job request: the problem text and a few fields
CHUNK = 64 * 1024
STREAM_ABOVE = 2 * 2**20  # answers larger than this go out in chunks
REFERENCE_CACHE_BYTES = 64 * 2**20  # answers kept, by size: one answer may be tens of MB
LOOP_SAMPLES = 2000  # references up to this many samples are made on the event loop, longer ones in a thread
BEARER = HTTPBearer(auto_error=False)


@dataclass
class Settings:
    """What ``hybridopt serve`` was told: the served directory, the robots directory, the token and the job
    engine's settings."""

    root: Path
    robots: Path
    token: str | None = None
    scheduler: str | None = None
    workers: int | None = None
    max_running: int = 1
    max_queued: int = 4


class JobBody(BaseModel):
    problem: str = Field(description="a problem name ROBOT/PROBLEM (e.g. rabbit/walk) or problem YAML text")
    speeds: list[Annotated[float, Field(ge=0, allow_inf_nan=False)]] | None = Field(
        default=None, description="solve these speeds (m/s) instead of the problem's; merged into the library"
    )
    start_from: str | None = Field(default=None, description="a served library to start the first speed from")
    name: str | None = Field(default=None, description="the library to publish (default: the problem's output)")
    robot: str | None = Field(
        default=None, description="for YAML text: the robots/ directory its relative paths resolve in"
    )


class BodyLimit:
    """413 for a request that announces a body over ``limit`` bytes, before anything reads it (plain ASGI: the
    decorator middleware would add its cost to every request)."""

    def __init__(self, app: Any, limit: int) -> None:
        self.app, self.limit = app, limit

    async def __call__(self, scope: dict, receive: Any, send: Any) -> None:
        if scope["type"] == "http":
            length = dict(scope["headers"]).get(b"content-length", b"")
            if length.isdigit() and int(length) > self.limit:
                detail = f"request body of {int(length)} bytes; at most {self.limit}"
                await JSONResponse({"detail": detail}, 413)(scope, receive, send)
                return
        await self.app(scope, receive, send)


class AnswerCache:
    """Least recently used answers, bounded by their total size in bytes rather than their count (a reference
    may be a few kB or, at the largest rate and period count, tens of MB). Keyed on a request's exact parameters
    and the library's sha256, so a kept answer is the one a fresh computation would give."""

    def __init__(self, max_bytes: int) -> None:
        self.max_bytes = max_bytes
        self.size = 0
        self._items: OrderedDict[tuple[Any, ...], tuple[Any, int]] = OrderedDict()

    def __len__(self) -> int:
        return len(self._items)

    def get(self, key: tuple[Any, ...]) -> Any:
        item = self._items.get(key)
        if item is None:
            return None
        self._items.move_to_end(key)
        return item[0]

    def put(self, key: tuple[Any, ...], value: Any, size: int) -> None:
        """Keep ``value`` (``size`` bytes), dropping the least recently used answers beyond the bound."""
        if size > self.max_bytes:
            return
        old = self._items.pop(key, None)
        if old is not None:
            self.size -= old[1]
        self._items[key] = (value, size)
        self.size += size
        while self.size > self.max_bytes:
            _, (_, dropped) = self._items.popitem(last=False)
            self.size -= dropped


class _Services:
    def __init__(self, settings: Settings) -> None:
        self.settings = settings
        self.store = JobStore(settings.root)
        self.catalog = Catalog(settings.root, settings.robots, self.store)
        self.renders = Renders(self.catalog)
        self.jobs = JobManager(
            settings.root,
            self.store,
            scheduler=settings.scheduler,
            workers=settings.workers,
            max_running=settings.max_running,
            max_queued=settings.max_queued,
        )
        self.references = AnswerCache(REFERENCE_CACHE_BYTES)

    def close(self) -> None:
        self.jobs.close()
        self.catalog.close()
        self.store.close()


def _with_speed(body: bytes, speed: float) -> bytes:
    """A JSON object's bytes with ``"speed"`` as its first member (one copy of the body)."""
    return b"".join((b'{"speed":', orjson.dumps(speed), b",", memoryview(body)[1:]))


def _error(status: int) -> Any:
    async def handler(request: Request, exc: Exception) -> JSONResponse:
        message = exc.args[0] if exc.args else type(exc).__name__
        return JSONResponse({"detail": str(message)}, status_code=status)

    return handler


async def _bad_parameters(request: Request, exc: RequestValidationError) -> JSONResponse:
    """A query or path parameter of the wrong form is a bad request (400) whose detail names each parameter and
    what it must be; a malformed body keeps FastAPI's 422 with its field-by-field list."""
    errors = exc.errors()
    if errors and all(e.get("loc", ("",))[0] in ("query", "path") for e in errors):
        detail = "; ".join(f"{e['loc'][-1]}: {e['msg']}" for e in errors)
        return JSONResponse({"detail": detail}, status_code=400)
    return await request_validation_exception_handler(request, exc)


def create_app(settings: Settings) -> FastAPI:
    """The application serving ``settings.root`` (its lifespan owns the job runner and the store)."""
    services: dict[str, _Services] = {}

    @asynccontextmanager
    async def lifespan(app: FastAPI) -> AsyncIterator[None]:
        services["s"] = _Services(settings)
        try:
            yield
        finally:
            await asyncio.to_thread(services.pop("s").close)

    app = FastAPI(
        title="hybridopt gait-library service",
        description="Gait libraries, their references sampled in time, and solve jobs on the Dask engine.",
        lifespan=lifespan,
        docs_url=None,  # served below from the vendored Swagger UI: the page must not need the internet
        redoc_url=None,
    )
    for exc_type, status in (
        (UnknownLibraryError, 404),
        (UnknownJobError, 404),
        (BadNameError, 400),
        (SamplingError, 400),
        (ProblemTooLargeError, 413),
        (ProblemError, 400),
        (JobLimitError, 429),
        (NoRobotError, 404),
        (GaitLibraryError, 500),
    ):
        app.add_exception_handler(exc_type, _error(status))
    app.add_exception_handler(RequestValidationError, _bad_parameters)

    def svc() -> _Services:
        return services["s"]

    def require_token(creds: Annotated[HTTPAuthorizationCredentials | None, Depends(BEARER)]) -> None:
        token = settings.token
        if token is None:
            return
        given = creds.credentials if creds is not None else ""
        if not hmac.compare_digest(given.encode("utf-8"), token.encode("utf-8")):
            raise HTTPException(401, "a valid bearer token is required", headers={"WWW-Authenticate": "Bearer"})

    app.add_middleware(BodyLimit, limit=MAX_BODY_BYTES)

    def entry_of(lib: str) -> Entry:
        return svc().catalog.get(lib)

    def gait_of(entry: Entry, gait: str) -> str:
        check_name(gait, "gait")
        if gait == "standing" and entry.library.standing is not None:
            raise HTTPException(400, "the standing pose is not served as a gait")
        if gait not in entry.library:
            raise HTTPException(404, f"no gait {gait!r} in {entry.name}; gaits: {', '.join(entry.library.names)}")
        return gait

    # -------------------------------------------------------------------------------------------- page, health
    app.mount("/static", StaticFiles(directory=STATIC), name="static")

    @app.get("/", include_in_schema=False)
    def index() -> FileResponse:
        return FileResponse(STATIC / "index.html", media_type="text/html")

    @app.get("/docs", include_in_schema=False)
    def docs() -> HTMLResponse:
        return get_swagger_ui_html(
            openapi_url=app.openapi_url or "/openapi.json",
            title=f"{app.title}: API",
            swagger_js_url="/static/vendor/swagger-ui/swagger-ui-bundle.js",
            swagger_css_url="/static/vendor/swagger-ui/swagger-ui.css",
            swagger_favicon_url="/favicon.ico",
        )

    @app.get("/favicon.ico", include_in_schema=False)
    def favicon() -> Response:
        return Response(status_code=204)

    @app.get("/health")
    def health() -> dict[str, Any]:
        s = svc()
        return {
            "status": "ok",
            "libraries": len(s.catalog.names()),
            "jobs": {"running": s.store.count((RUNNING,)), "queued": s.store.count((QUEUED,))},
        }

    # -------------------------------------------------------------------------------------------- libraries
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
            return _stream(gait_npz(data), "application/octet-stream", f"{entry.name}_{name}.npz")
        if format == "h5":
            return _stream(gait_h5(entry.library.header, name, data), "application/x-hdf5", f"{entry.name}_{name}.h5")
        return _stream(svc().renders.robot_rl_zip(entry, name), "application/zip", f"{entry.name}_{name}_robot_rl.zip")

    @app.get("/libraries/{lib}/reference")
    async def reference(
        lib: str,
        speed: Annotated[float, Query(description="m/s, within the library's speed range")],
        rate: Annotated[float, Query(gt=0, le=2000, description="samples per second")] = 200.0,
        periods: Annotated[float, Query(gt=0, le=100, description="stored steps to sample")] = 2.0,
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
            return _stream(body, media_type)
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

    # -------------------------------------------------------------------------------------------- jobs
    @app.post("/jobs", status_code=202, dependencies=[Depends(require_token)])
    def submit(body: JobBody) -> dict[str, Any]:
        """Queue a solve of a problem (by name, or YAML text); answers the job's id at once."""
        s = svc()
        if len(body.problem.encode("utf-8")) > MAX_YAML_BYTES:
            raise ProblemTooLargeError(f"problem text is {len(body.problem.encode())} bytes; at most {MAX_YAML_BYTES}")
        problem = resolve_problem(body.problem, settings.robots, body.robot)
        check_speeds(problem.config, body.speeds)
        name = check_name(body.name if body.name is not None else problem.library_name)
        start_from = None
        if body.start_from is not None:
            start_from = entry_of(body.start_from).path
        label = body.problem.strip() if problem.file is not None else "<yaml>"
        job = s.jobs.submit(JobRequest(problem, label, name, body.speeds, start_from))
        return {"id": job.id, "state": job.state, "url": f"/jobs/{job.id}"}

    @app.get("/jobs")
    def jobs() -> list[dict[str, Any]]:
        return [j.as_dict() for j in svc().store.list()]

    def job_record(job_id: str) -> dict[str, Any]:
        check_name(job_id, "job")
        s = svc()
        job = s.store.get(job_id)
        if job is None:
            raise UnknownJobError(f"no job {job_id!r}")
        return {**job.as_dict(), "rows": s.store.rows(job_id)}

    @app.get("/jobs/{job_id}")
    def job(job_id: str) -> dict[str, Any]:
        """The job's state and its per-gait progress rows."""
        return job_record(job_id)

    @app.get("/jobs/{job_id}/events")
    async def events(job_id: str, request: Request) -> StreamingResponse:
        """Server-sent events: ``row`` for each progress row, ``state`` on each change, ``end`` when it is over."""
        record = await asyncio.to_thread(job_record, job_id)
        return StreamingResponse(
            job_events(svc().store, record, request),
            media_type="text/event-stream",
            headers={"Cache-Control": "no-cache"},
        )

    @app.delete("/jobs/{job_id}", dependencies=[Depends(require_token)])
    def cancel(job_id: str) -> dict[str, Any]:
        """Cancel a queued or running job: its process is stopped and nothing is published."""
        check_name(job_id, "job")
        svc().jobs.cancel(job_id)
        return job_record(job_id)

    return app


def _chunks(data: bytes) -> Iterator[bytes]:
    for i in range(0, len(data), CHUNK):
        yield data[i : i + CHUNK]


def _stream(data: bytes, media_type: str, filename: str | None = None) -> StreamingResponse:
    headers = {"Content-Length": str(len(data))}
    if filename:
        headers["Content-Disposition"] = f'attachment; filename="{filename}"'
    return StreamingResponse(_chunks(data), media_type=media_type, headers=headers)
