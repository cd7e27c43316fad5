"""The routes of solve jobs: submit (a problem by name or as YAML text), list, one job's state and progress rows,
its server-sent events, and cancel. Submitting and cancelling need the bearer token when the server has one.
"""

from __future__ import annotations

import asyncio
from collections.abc import Callable
from typing import Annotated, Any

from fastapi import Depends, FastAPI, Request
from fastapi.responses import StreamingResponse
from pydantic import BaseModel, Field

from hybridopt.service.catalog import Entry, check_name
from hybridopt.service.events import job_events
from hybridopt.service.jobs import JobRequest, UnknownJobError
from hybridopt.service.problems import MAX_YAML_BYTES, ProblemTooLargeError, check_speeds, resolve_problem
from hybridopt.service.services import Services
from hybridopt.service.settings import Settings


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


def add_job_routes(
    app: FastAPI,
    svc: Callable[[], Services],
    entry_of: Callable[[str], Entry],
    settings: Settings,
    require_token: Callable[..., None],
) -> None:
    """The ``/jobs`` routes on ``app``; ``require_token`` guards the ones that write."""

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
