"""How a request's failures become HTTP answers: each error the services raise as its status with the message as
``detail``, a query or path parameter of the wrong form as a 400 naming it, a malformed body as a 422 listing its
fields, and a body over the limit as a 413 before the application reads it.
"""

from __future__ import annotations

from typing import Any

from fastapi import FastAPI, Request
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse

from hybridopt.gaitlib import GaitLibraryError
from hybridopt.service.catalog import BadNameError, UnknownLibraryError
from hybridopt.service.jobs import JobLimitError, UnknownJobError
from hybridopt.service.problems import ProblemError, ProblemTooLargeError
from hybridopt.service.references import SamplingError
from hybridopt.service.renders import NoRobotError

ERROR_STATUS = (
    (UnknownLibraryError, 404),
    (UnknownJobError, 404),
    (BadNameError, 400),
    (SamplingError, 400),
    (ProblemTooLargeError, 413),
    (ProblemError, 400),
    (JobLimitError, 429),
    (NoRobotError, 404),
    (GaitLibraryError, 500),
)


def add_error_handlers(app: FastAPI) -> None:
    """Answer each error of :data:`ERROR_STATUS` with its status, and bad parameters with a 400."""
    for exc_type, status in ERROR_STATUS:
        app.add_exception_handler(exc_type, _error(status))
    app.add_exception_handler(RequestValidationError, _bad_parameters)


class BodyLimit:
    """413 for a request whose body is over ``limit`` bytes, before the application reads any of it (plain ASGI:
    the decorator middleware would add its cost to every request).

    A body that announces its length is refused from its header; one sent in chunks (no ``Content-Length``) or
    longer than it announced is read here up to the limit, and refused as soon as it passes it, so a client cannot
    make the server hold more than ``limit`` bytes of a request. What was read is handed on unchanged.
    """

    def __init__(self, app: Any, limit: int) -> None:
        self.app, self.limit = app, limit

    async def __call__(self, scope: dict, receive: Any, send: Any) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        length = dict(scope["headers"]).get(b"content-length", b"")
        if length.isdigit() and int(length) > self.limit:
            await self._refuse(f"request body of {int(length)} bytes", scope, receive, send)
            return
        messages, size = [], 0
        while True:
            message = await receive()
            messages.append(message)
            if message["type"] != "http.request":
                break
            size += len(message.get("body", b""))
            if size > self.limit:
                await self._refuse(f"request body of more than {self.limit} bytes", scope, receive, send)
                return
            if not message.get("more_body", False):
                break

        async def replay() -> dict:
            return messages.pop(0) if messages else await receive()

        await self.app(scope, replay, send)

    async def _refuse(self, what: str, scope: dict, receive: Any, send: Any) -> None:
        await JSONResponse({"detail": f"{what}; at most {self.limit}"}, 413)(scope, receive, send)


def _error(status: int) -> Any:
    async def handler(request: Request, exc: Exception) -> JSONResponse:
        message = exc.args[0] if exc.args else type(exc).__name__
        return JSONResponse({"detail": str(message)}, status_code=status)

    return handler


async def _bad_parameters(request: Request, exc: RequestValidationError) -> JSONResponse:
    """A query or path parameter of the wrong form is a bad request (400) whose detail names each parameter and
    what it must be; a malformed body is a 422 listing each field and what it must be. Neither quotes the input
    back: it may be large, and numbers such as NaN have no JSON form."""
    errors = exc.errors()
    if errors and all(e.get("loc", ("",))[0] in ("query", "path") for e in errors):
        detail = "; ".join(f"{e['loc'][-1]}: {e['msg']}" for e in errors)
        return JSONResponse({"detail": detail}, status_code=400)
    fields = [
        {"loc": [str(part) for part in e.get("loc", ())], "msg": str(e.get("msg", "")), "type": str(e.get("type", ""))}
        for e in errors
    ]
    return JSONResponse({"detail": fields}, status_code=422)
