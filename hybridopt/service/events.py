"""A job's progress as server-sent events: ``row`` for each progress row as it is stored, ``state`` on each change of
state, ``end`` once the job is over, and a comment now and then so that proxies keep an idle stream open."""

from __future__ import annotations

import asyncio
import json
from collections.abc import AsyncIterator
from typing import Any

from fastapi import Request

from hybridopt.service.store import FINAL, JobStore

POLL_S = 0.25
KEEPALIVE_S = 10.0


async def job_events(store: JobStore, record: dict[str, Any], request: Request) -> AsyncIterator[bytes]:
    job_id = record["id"]
    last_seq, last_state = -1, None
    idle = 0.0
    while True:
        rows = await asyncio.to_thread(store.rows, job_id, last_seq)
        job = await asyncio.to_thread(store.get, job_id)
        for row in rows:
            last_seq = row["seq"]
            yield f"id: {last_seq}\nevent: row\ndata: {json.dumps(row)}\n\n".encode()
        if job is not None and job.state != last_state:
            last_state = job.state
            yield f"event: state\ndata: {json.dumps(job.as_dict())}\n\n".encode()
        if job is None or job.state in FINAL:
            yield b"event: end\ndata: {}\n\n"
            return
        if await request.is_disconnected():
            return
        await asyncio.sleep(POLL_S)
        idle += POLL_S
        if idle >= KEEPALIVE_S:
            idle = 0.0
            yield b": keep-alive\n\n"
