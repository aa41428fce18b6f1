"""``create_app(settings, fleet)``: the FastAPI application (no module-level app, settings or service).

Routers per resource (:mod:`web.routes`), the run service (:mod:`web.service`)
started and stopped by the app's lifespan, the panel's static files at ``/``,
the OpenAPI document at ``/openapi.json`` and, with ``Settings.docs`` (``serve --docs``), Swagger UI at
``/docs`` from vendored assets.  Middleware: :mod:`web.security`.

Examples
--------
>>> from web.fleet import SitlFleetProvider
>>> from web.settings import Settings
>>> app = create_app(Settings(), SitlFleetProvider(speedup=10.0))
>>> sorted(p for p in app.openapi()["paths"] if p.startswith("/run"))
['/run', '/run/abort', '/run/pause', '/run/resume']
"""

from __future__ import annotations

import logging
from collections.abc import AsyncIterator
from contextlib import asynccontextmanager
from pathlib import Path
from typing import Any

from fastapi import FastAPI, Request, status
from fastapi.exceptions import RequestValidationError
from fastapi.responses import FileResponse, JSONResponse
from fastapi.routing import APIRoute
from fastapi.staticfiles import StaticFiles
from starlette.exceptions import HTTPException as StarletteHTTPException

from web.deps import ReadAuth, ServiceDep
from web.errors import Invalid, ServiceError
from web.fleet import FleetProvider
from web.openapi_errors import document_errors
from web.routes import belief, events, live, missions, plans, run, scenarios, vehicles
from web.schemas import ConfigPublic
from web.security import BodyLimit, HostAllowList, SameOrigin, SecurityHeaders, content_security_policy
from web.service import RunService
from web.settings import Settings

STATIC_DIR = Path(__file__).resolve().parent / "static"
_LOG = logging.getLogger(__name__)


def _validation_detail(errors: Any) -> list[dict[str, Any]]:
    out = []
    for e in errors:
        out.append({"loc": [p if isinstance(p, int) else str(p) for p in e.get("loc", ())],
                    "msg": str(e.get("msg", "")), "type": str(e.get("type", "value_error"))})
    return out


def _allowed_methods(app: FastAPI, request: Request) -> list[str]:
    """Every method of every route whose path matches (``GET /plans/{id}`` and ``DELETE /plans/{id}`` are two)."""
    methods: set[str] = set()
    for route in app.router.routes:
        if isinstance(route, APIRoute) and route.path_regex.match(request.url.path):
            methods |= route.methods
    if "GET" in methods:
        methods.add("HEAD")
    return sorted(methods)


def create_app(settings: Settings, fleet: FleetProvider, service: RunService | None = None) -> FastAPI:
    """Build the app.  ``service`` defaults to ``RunService(settings, fleet)`` (tests may pass their own)."""
    svc = service if service is not None else RunService(settings, fleet)

    @asynccontextmanager
    async def lifespan(app: FastAPI) -> AsyncIterator[None]:
        svc.start()
        try:
            yield
        finally:
            svc.stop()

    app = FastAPI(title="mts-gcs", version="1", lifespan=lifespan, docs_url=None, redoc_url=None,
                  description="Minimum-time search ground station: scenarios, plans, missions, vehicles, run "
                              "control, belief, events; live frames on the /live WebSocket.")
    app.state.settings = settings
    app.state.service = svc
    # added innermost first: SecurityHeaders(HostAllowList(SameOrigin(BodyLimit(app))))
    app.add_middleware(BodyLimit, max_bytes=settings.max_body_bytes)
    app.add_middleware(SameOrigin, allowed=settings.allowed_origins)
    app.add_middleware(HostAllowList, allowed=settings.served_hosts())
    app.add_middleware(SecurityHeaders, csp=content_security_policy(settings.tiles_url))

    @app.exception_handler(ServiceError)
    async def service_error(request: Request, exc: ServiceError) -> JSONResponse:
        if isinstance(exc, Invalid):
            detail: Any = [{"loc": list(loc), "msg": msg, "type": "value_error"} for loc, msg in exc.errors]
        else:
            detail = str(exc)
        return JSONResponse({"detail": detail}, status_code=exc.status)

    @app.exception_handler(RequestValidationError)
    async def request_invalid(request: Request, exc: RequestValidationError) -> JSONResponse:
        return JSONResponse({"detail": _validation_detail(exc.errors())},
                            status_code=status.HTTP_422_UNPROCESSABLE_CONTENT)

    @app.exception_handler(StarletteHTTPException)
    async def http_error(request: Request, exc: StarletteHTTPException) -> JSONResponse:
        if exc.status_code == 400 and "parsing the body" in str(exc.detail):  # e.g. bytes that are not UTF-8
            return JSONResponse({"detail": [{"loc": ["body"], "msg": "invalid JSON: the body is not UTF-8 JSON text",
                                             "type": "json_invalid"}]},
                                status_code=status.HTTP_422_UNPROCESSABLE_CONTENT)
        headers = dict(exc.headers or {})
        if exc.status_code == 405:  # Starlette lists the first matching route's methods only
            headers["Allow"] = ", ".join(_allowed_methods(app, request))
        return JSONResponse({"detail": exc.detail}, status_code=exc.status_code, headers=headers or None)

    for r in (plans, missions, vehicles, run, belief, events):  # all reveal paths, the run or detections
        app.include_router(r.router, dependencies=[ReadAuth])
    app.include_router(scenarios.router)  # the list is public, a scenario (its target) and its map are not
    app.include_router(live.router)  # the WebSocket checks the token itself (web.deps.live_authorized)
    app.openapi = lambda: document_errors(app)  # type: ignore[method-assign]

    @app.get("/config", response_model=ConfigPublic, tags=["config"])
    def get_config(service: ServiceDep) -> dict[str, Any]:
        """Whether commands need a token, the fleet, the live rate (the panel reads this first)."""
        return service.config_public()

    @app.get("/health", tags=["config"])
    def health() -> dict[str, str]:
        return {"status": "ok"}

    @app.get("/", include_in_schema=False)
    def index() -> FileResponse:
        return FileResponse(STATIC_DIR / "index.html", headers={"Cache-Control": "no-cache"})

    if settings.docs:
        @app.get("/docs", include_in_schema=False)
        def docs() -> FileResponse:
            """Swagger UI from the vendored ``swagger-ui-dist`` (no CDN; its start-up script is a file)."""
            return FileResponse(STATIC_DIR / "docs.html", headers={"Cache-Control": "no-cache"})

    app.mount("/static", StaticFiles(directory=STATIC_DIR), name="static")
    return app
