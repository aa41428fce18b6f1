"""The error answers of every route in the OpenAPI document (FastAPI only lists 200 and 422 by itself).

Which status a route can give follows from the middleware and the service, so
it is derived here from one table instead of being repeated on each decorator:

* 400 every route: a ``Host`` that is not this server (:class:`web.security.HostAllowList`);
* 401 routes with the bearer scheme, when the server has a token (:func:`web.deps.require_token`);
* 403 commands (not GET): an ``Origin`` of another site (:class:`web.security.SameOrigin`);
* 404 routes with a path parameter or an id in the body (:class:`web.errors.NotFound`);
* 409 the routes in :data:`CONFLICTS` (:class:`web.errors.Conflict`);
* 413 commands: a body over ``Settings.max_body_bytes`` (:class:`web.security.BodyLimit`);
* 422 every route: bad parameters or body, or a resource budget exceeded (:mod:`web.budget`);
* 504 the routes in :data:`VEHICLE_WAITS` (a vehicle did not answer).
"""

from __future__ import annotations

from typing import Any

from fastapi import FastAPI
from fastapi.openapi.utils import get_openapi

CONFLICTS = frozenset({
    ("post", "/scenarios"), ("post", "/plans"), ("delete", "/plans/{plan_id}"), ("get", "/plans/{plan_id}/result"),
    ("post", "/missions"), ("get", "/missions/onboard/{vehicle}"), ("post", "/run"), ("post", "/run/pause"),
    ("post", "/run/resume"), ("post", "/run/abort"),
})
"""Routes that answer 409 (a run or upload active, a plan not done, an id taken, a registry full)."""
VEHICLE_WAITS = frozenset({("get", "/missions/onboard/{vehicle}"), ("post", "/run/pause"), ("post", "/run/resume"),
                           ("post", "/run/abort")})
"""Routes that wait for the vehicles and answer 504 when they do not."""
ID_IN_BODY = frozenset({("post", "/plans"), ("post", "/missions"), ("post", "/run"), ("get", "/belief")})
"""Routes without a path parameter that still answer 404 (an unknown scenario or plan id, no run yet)."""

ERROR_SCHEMA: dict[str, Any] = {
    "title": "Error",
    "type": "object",
    "required": ["detail"],
    "properties": {"detail": {"anyOf": [
        {"type": "string", "description": "one line: what was refused and what was expected"},
        {"type": "array", "items": {"type": "object", "required": ["loc", "msg", "type"], "properties": {
            "loc": {"type": "array", "items": {"anyOf": [{"type": "string"}, {"type": "integer"}]}},
            "msg": {"type": "string"}, "type": {"type": "string"}}}},
    ]}},
}

_TEXT = {
    "400": "Host header is not this server (DNS rebinding refused)",
    "401": "missing or wrong bearer token (the server has one)",
    "403": "cross-origin command refused (Origin of another site)",
    "404": "unknown id or name",
    "409": "valid but not now (a run or upload active, a plan not done, an id taken)",
    "413": "request body too large",
    "422": "invalid parameters or body, or over a resource budget (names the field and the limit)",
    "504": "a vehicle did not answer in time",
}


def error_codes(method: str, path: str, secured: bool) -> list[str]:
    """The error statuses of one operation (see the module docstring).

    Examples
    --------
    >>> error_codes("post", "/run/abort", True)
    ['400', '401', '403', '409', '413', '422', '504']
    >>> error_codes("get", "/config", False)
    ['400', '422']
    """
    codes = {"400", "422"}
    if secured:
        codes.add("401")
    if method != "get":
        codes |= {"403", "413"}
    if "{" in path or (method, path) in ID_IN_BODY:
        codes.add("404")
    if (method, path) in CONFLICTS:
        codes.add("409")
    if (method, path) in VEHICLE_WAITS:
        codes.add("504")
    return sorted(codes)


def document_errors(app: FastAPI) -> dict[str, Any]:
    """``app.openapi()`` with every operation's error answers (cached on the app like FastAPI's own)."""
    if app.openapi_schema is not None:
        return app.openapi_schema
    spec = get_openapi(title=app.title, version=app.version, description=app.description, routes=app.routes)
    components = spec.setdefault("components", {})
    components.setdefault("schemas", {})["Error"] = ERROR_SCHEMA
    ref = {"$ref": "#/components/schemas/Error"}
    for path, ops in spec.get("paths", {}).items():
        for method, op in ops.items():
            responses = op.setdefault("responses", {})
            for code in error_codes(method, path, bool(op.get("security"))):
                if code == "422" and code in responses:
                    responses[code]["content"] = {"application/json": {"schema": ref}}
                    continue
                responses[code] = {"description": _TEXT[code], "content": {"application/json": {"schema": ref}}}
    app.openapi_schema = spec
    return spec
