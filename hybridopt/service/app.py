"""The FastAPI application of ``hybridopt serve``: libraries, references, downloads, figures, jobs and the page.

Every error a request can cause is an HTTP 4xx answer whose ``detail`` names the problem (a damaged file in the
served directory is the server's: a 500 that names the library); the names used in paths are checked before any
file is touched (:func:`hybridopt.service.catalog.check_name`). Writes (``POST``, ``DELETE``) need the bearer token
when the server has one, compared in constant time before their body is read (:class:`WriteTokenGate`).

The routes are :mod:`hybridopt.service.routes`', by resource, and the error answers
:mod:`hybridopt.service.http_errors`'; this module puts them together with the services' lifespan, the token check
and the body limit.
"""

from __future__ import annotations

import asyncio
import hmac
from collections.abc import AsyncIterator
from contextlib import asynccontextmanager
from typing import Annotated, Any

from fastapi import Depends, FastAPI, HTTPException
from fastapi.responses import JSONResponse
from fastapi.security import HTTPAuthorizationCredentials, HTTPBearer

from hybridopt.service.answer_cache import AnswerCache
from hybridopt.service.catalog import Entry
from hybridopt.service.http_errors import BodyLimit, add_error_handlers
from hybridopt.service.problems import MAX_YAML_BYTES
from hybridopt.service.routes.jobs import add_job_routes
from hybridopt.service.routes.libraries import add_library_routes
from hybridopt.service.routes.page import add_page_routes
from hybridopt.service.services import Services
from hybridopt.service.settings import Settings

__all__ = ["AnswerCache", "Settings", "create_app"]

MAX_BODY_BYTES = 2 * MAX_YAML_BYTES  # a job request: the problem text and a few fields
BEARER = HTTPBearer(auto_error=False)
WRITE_METHODS = frozenset({"POST", "PUT", "PATCH", "DELETE"})


def token_matches(authorization: str | None, token: str) -> bool:
    """Whether an ``Authorization`` header carries ``Bearer <token>`` (constant-time comparison)."""
    scheme, _, given = (authorization or "").partition(" ")
    given = given.strip() if scheme.lower() == "bearer" else ""
    return hmac.compare_digest(given.encode("utf-8"), token.encode("utf-8"))


class WriteTokenGate:
    """401 for a write without the server's token, from its headers alone: the body of a request that may not
    write is never read or parsed (plain ASGI, as :class:`hybridopt.service.http_errors.BodyLimit`)."""

    def __init__(self, app: Any, token: str) -> None:
        self.app, self.token = app, token

    async def __call__(self, scope: dict, receive: Any, send: Any) -> None:
        if scope["type"] == "http" and scope["method"] in WRITE_METHODS:
            authorization = dict(scope["headers"]).get(b"authorization", b"").decode("latin-1")
            if not token_matches(authorization, self.token):
                answer = JSONResponse(
                    {"detail": "a valid bearer token is required"}, 401, headers={"WWW-Authenticate": "Bearer"}
                )
                await answer(scope, receive, send)
                return
        await self.app(scope, receive, send)


def create_app(settings: Settings) -> FastAPI:
    """The application serving ``settings.root`` (its lifespan owns the job runner and the store)."""
    services: dict[str, Services] = {}

    @asynccontextmanager
    async def lifespan(app: FastAPI) -> AsyncIterator[None]:
        services["s"] = Services(settings)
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
    add_error_handlers(app)

    def svc() -> Services:
        return services["s"]

    def require_token(creds: Annotated[HTTPAuthorizationCredentials | None, Depends(BEARER)]) -> None:
        token = settings.token
        if token is None:
            return
        given = f"Bearer {creds.credentials}" if creds is not None else None
        if not token_matches(given, token):
            raise HTTPException(401, "a valid bearer token is required", headers={"WWW-Authenticate": "Bearer"})

    app.add_middleware(BodyLimit, limit=MAX_BODY_BYTES)
    if settings.token is not None:  # added last: it runs first, before the body limit reads anything
        app.add_middleware(WriteTokenGate, token=settings.token)

    def entry_of(lib: str) -> Entry:
        return svc().catalog.get(lib)

    add_page_routes(app, svc)
    add_library_routes(app, svc, entry_of)
    add_job_routes(app, svc, entry_of, settings, require_token)
    return app
