"""The routes of the page and of the server itself: the web page and its static files, the API's documentation
(served from the vendored Swagger UI, so the page needs no internet), and ``/health``.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any

from fastapi import FastAPI
from fastapi.openapi.docs import get_swagger_ui_html
from fastapi.responses import FileResponse, HTMLResponse, Response
from fastapi.staticfiles import StaticFiles

from hybridopt.service.services import Services
from hybridopt.service.store import QUEUED, RUNNING

STATIC = Path(__file__).parents[1] / "static"


def add_page_routes(app: FastAPI, svc: Callable[[], Services]) -> None:
    """The page, its static files, the API's documentation and ``/health``, on ``app``."""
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
