"""``create_app(settings, fleet)``: the FastAPI application (no module-level app, settings or service).

Routers per resource (:mod:`web.routes`), the run service (:mod:`web.service`)
started and stopped by the app's lifespan, the panel's static files at ``/``,
OpenAPI at ``/docs``.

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
from fastapi.staticfiles import StaticFiles
from starlette.exceptions import HTTPException as StarletteHTTPException
from starlette.types import ASGIApp, Receive, Scope, Send

from web.deps import ServiceDep
from web.errors import Invalid, ServiceError
from web.fleet import FleetProvider
from web.routes import belief, events, live, missions, plans, run, scenarios, vehicles
from web.schemas import ConfigPublic
from web.service import RunService
from web.settings import Settings

STATIC_DIR = Path(__file__).resolve().parent / "static"
_LOG = logging.getLogger(__name__)


class BodyLimit:
    """Refuse request bodies larger than ``max_bytes`` with 413 (by ``Content-Length`` or while reading)."""

    def __init__(self, app: ASGIApp, max_bytes: int) -> None:
        self.app = app
        self.max_bytes = max_bytes

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        for k, v in scope.get("headers", []):
            if k == b"content-length":
                try:
                    n = int(v)
                except ValueError:
                    n = -1
                if n < 0 or n > self.max_bytes:
                    await _too_large(self.max_bytes, n)(scope, receive, send)
                    return
        seen = 0

        async def limited() -> Any:
            nonlocal seen
            msg = await receive()
            if msg["type"] == "http.request":
                seen += len(msg.get("body", b""))
                if seen > self.max_bytes:
                    raise _BodyTooLarge
            return msg

        try:
            await self.app(scope, limited, send)
        except _BodyTooLarge:
            await _too_large(self.max_bytes, seen)(scope, receive, send)


class _BodyTooLarge(Exception):
    pass


SAFE_METHODS = frozenset({"GET", "HEAD", "OPTIONS"})


class SameOrigin:
    """Refuse what a web page of another site makes a browser send here (CSRF and WebSocket hijacking).

    A browser adds ``Origin`` to every cross-site POST and to every WebSocket
    handshake.  A bodiless ``POST /run/abort`` is a "simple" request (no CORS
    preflight), so without this any page open in the operator's browser could
    abort or pause a run on a token-less loopback server, or read ``/live``.
    Commands (not GET/HEAD/OPTIONS) and ``/live`` with an ``Origin`` that is
    neither this server's (``Origin`` host:port equal to ``Host``) nor in
    ``allowed`` are refused: HTTP with 403, the WebSocket handshake with 403 (a
    close before accept).  Requests without ``Origin`` (curl, scripts, the
    tests) are not affected; the token still applies to them.

    Examples
    --------
    >>> here = "127.0.0.1:8000"
    >>> SameOrigin.same("http://127.0.0.1:8000", here), SameOrigin.same("http://evil.example", here)
    (True, False)
    >>> SameOrigin.same("http://LOCALHOST", "localhost:80"), SameOrigin.same("null", "127.0.0.1:8000")
    (True, False)
    >>> SameOrigin.same("http://[::1]:8000", "[::1]:8000"), SameOrigin.same("https://a.example", "a.example")
    (True, False)
    """

    def __init__(self, app: ASGIApp, allowed: tuple[str, ...] = ()) -> None:
        self.app = app
        self.allowed = frozenset(allowed)

    @staticmethod
    def same(origin: str, host: str, scheme: str = "http") -> bool:
        """``origin`` names this server: same scheme (``ws`` as ``http``) and host:port as the ``Host`` header."""
        o_scheme, sep, netloc = origin.strip().lower().rstrip("/").partition("://")
        here = {"ws": "http", "wss": "https"}.get(scheme.lower(), scheme.lower())
        if not sep or o_scheme != here or not host:
            return False
        default = "443" if here == "https" else "80"

        def norm(hp: str) -> str:
            hp = hp.strip().lower()
            return hp if ":" in hp.rsplit("]", 1)[-1] else f"{hp}:{default}"

        return norm(netloc) == norm(host)

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        kind = scope["type"]
        if kind not in ("http", "websocket") or (kind == "http" and scope.get("method", "GET") in SAFE_METHODS):
            await self.app(scope, receive, send)
            return
        headers = {k: v for k, v in scope.get("headers", [])}
        origin = headers.get(b"origin")
        if origin is None:
            await self.app(scope, receive, send)
            return
        o = origin.decode("latin-1")
        host = headers.get(b"host", b"").decode("latin-1")
        if o.strip().lower().rstrip("/") in self.allowed or self.same(o, host, str(scope.get("scheme", "http"))):
            await self.app(scope, receive, send)
            return
        _LOG.warning("refused a %s from Origin %r", "WebSocket" if kind == "websocket" else scope.get("method"), o)
        if kind == "websocket":
            await send({"type": "websocket.close", "code": 1008, "reason": "cross-origin WebSocket refused"})
            return
        resp = JSONResponse({"detail": f"cross-origin request refused: Origin {o!r} is not this server; "
                                       "send commands from the panel it serves (or without an Origin header)"},
                            status_code=status.HTTP_403_FORBIDDEN)
        await resp(scope, receive, send)


def _too_large(limit: int, n: int) -> JSONResponse:
    what = f"{n} bytes" if n >= 0 else "an invalid Content-Length"
    return JSONResponse({"detail": f"request body: {what}, expected at most {limit} bytes"},
                        status_code=status.HTTP_413_CONTENT_TOO_LARGE)


def _validation_detail(errors: Any) -> list[dict[str, Any]]:
    out = []
    for e in errors:
        out.append({"loc": [p if isinstance(p, int) else str(p) for p in e.get("loc", ())],
                    "msg": str(e.get("msg", "")), "type": str(e.get("type", "value_error"))})
    return out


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

    app = FastAPI(title="mts-gcs", version="1", lifespan=lifespan,
                  description="Minimum-time search ground station: scenarios, plans, missions, vehicles, run "
                              "control, belief, events; live frames on the /live WebSocket.")
    app.state.settings = settings
    app.state.service = svc
    app.add_middleware(BodyLimit, max_bytes=settings.max_body_bytes)
    app.add_middleware(SameOrigin, allowed=settings.allowed_origins)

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
        return JSONResponse({"detail": exc.detail}, status_code=exc.status_code, headers=exc.headers)

    for r in (scenarios, plans, missions, vehicles, run, belief, events, live):
        app.include_router(r.router)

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

    app.mount("/static", StaticFiles(directory=STATIC_DIR), name="static")
    return app
