"""ASGI middleware that guards the API: Host allow-list, same-origin commands, body size, security headers.

Order (outermost first, see :func:`web.app.create_app`): :class:`SecurityHeaders`
(every response, refusals included), :class:`HostAllowList` (DNS rebinding),
:class:`SameOrigin` (CSRF, WebSocket hijacking), :class:`BodyLimit` (413).

Why a Host allow-list: a page on ``evil.example`` whose DNS name is re-pointed to
127.0.0.1 makes the browser send requests here with ``Host: evil.example`` and
``Origin: http://evil.example``; the Origin rule alone sees a same-origin request.
Only the loopback names (with this server's port) and the names given with
``serve --allowed-host`` are served; anything else gets 400 before any route runs.
"""

from __future__ import annotations

import logging
from collections.abc import Iterable

from fastapi import status
from fastapi.responses import JSONResponse
from starlette.types import ASGIApp, Message, Receive, Scope, Send

_LOG = logging.getLogger(__name__)

LOOPBACK_NAMES = ("127.0.0.1", "localhost", "[::1]")
"""Host names always served (on the server's own port)."""

SAFE_METHODS = frozenset({"GET", "HEAD", "OPTIONS"})


def split_host(value: str, default_port: int) -> tuple[str, int] | None:
    """``(name, port)`` of a ``Host`` header value (lower case, IPv6 in brackets), ``None`` when malformed.

    Examples
    --------
    >>> split_host("LocalHost:8000", 80), split_host("[::1]", 80), split_host("a.example:x", 80)
    (('localhost', 8000), ('[::1]', 80), None)
    >>> split_host("", 80) is None, split_host("a b", 80) is None, split_host("h:70000", 80) is None
    (True, True, True)
    """
    v = value.strip().lower()
    if not v or any(c.isspace() or c in "/\\@?#" for c in v):
        return None
    if v.startswith("["):
        end = v.find("]")
        if end < 0:
            return None
        name, rest = v[: end + 1], v[end + 1:]
        if rest and not rest.startswith(":"):
            return None
        port_text = rest[1:] if rest else ""
    else:
        name, _, port_text = v.partition(":")
        if ":" in port_text or not name:
            return None
    if not port_text:
        return name, default_port
    if not port_text.isdigit() or not 0 < int(port_text) < 65536:
        return None
    return name, int(port_text)


class HostAllowList:
    """Serve only requests whose ``Host`` names this server (DNS-rebinding defence; see module docstring).

    ``allowed`` entries are ``name`` (any port) or ``name:port``; the loopback names
    are allowed on the port the server listens on (``scope["server"]``).  HTTP
    requests with another ``Host`` get 400 with one line of JSON ``detail``; a
    WebSocket handshake gets 403 (closed before accept).

    Examples
    --------
    >>> h = HostAllowList(None, ("panel.example", "gw.example:8443"))  # type: ignore[arg-type]
    >>> [h.allows(x, 8000) for x in ("127.0.0.1:8000", "localhost:8001", "panel.example:1", "evil.example:8000")]
    [True, False, True, False]
    >>> h.allows("gw.example:8443", 8000), h.allows("gw.example", 8000)
    (True, False)
    """

    def __init__(self, app: ASGIApp, allowed: Iterable[str] = ()) -> None:
        self.app = app
        self.any_port: set[str] = set()
        self.exact: set[tuple[str, int]] = set()
        for entry in allowed:
            parsed = split_host(entry, 0)
            if parsed is None:
                raise ValueError(f"allowed host {entry!r}: expected NAME or NAME:PORT")
            if parsed[1] == 0:
                self.any_port.add(parsed[0])
            else:
                self.exact.add(parsed)

    def allows(self, host: str, server_port: int | None, default_port: int = 80) -> bool:
        """``True`` when the ``Host`` value ``host`` is this server's."""
        parsed = split_host(host, default_port)
        if parsed is None:
            return False
        name, port = parsed
        if name in LOOPBACK_NAMES and (server_port is None or port == server_port):
            return True
        return name in self.any_port or parsed in self.exact

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        kind = scope["type"]
        if kind not in ("http", "websocket"):
            await self.app(scope, receive, send)
            return
        host = ""
        for k, v in scope.get("headers", []):
            if k == b"host":
                host = v.decode("latin-1")
                break
        server = scope.get("server")
        server_port = int(server[1]) if server and server[1] is not None else None
        secure = str(scope.get("scheme", "http")) in ("https", "wss")
        if self.allows(host, server_port, 443 if secure else 80):
            await self.app(scope, receive, send)
            return
        _LOG.warning("refused a request with Host %r (not this server: DNS rebinding?)", host)
        if kind == "websocket":
            await send({"type": "websocket.close", "code": 1008, "reason": "Host not allowed"})
            return
        shown = host[:100] if host.isprintable() else repr(host[:100])
        resp = JSONResponse({"detail": f"Host header {shown!r} is not this server: expected 127.0.0.1, localhost "
                                       "or [::1] with the server's port, or a name given with --allowed-host"},
                            status_code=status.HTTP_400_BAD_REQUEST)
        await resp(scope, receive, send)


def content_security_policy(tiles_url: str | None = None, docs: bool = False) -> str:
    """The CSP of every response: scripts, styles and connections only from this server, no framing.

    ``tiles_url`` (``serve --tiles``) adds its origin to ``img-src``.  No
    ``'unsafe-inline'`` for scripts: the panel has no inline script or handler.

    Examples
    --------
    >>> "script-src 'self';" in content_security_policy(), "frame-ancestors 'none'" in content_security_policy()
    (True, True)
    >>> "https://t.example" in content_security_policy("https://t.example/{z}/{x}/{y}.png")
    True
    """
    img = ["'self'", "data:", "blob:"]
    if tiles_url:
        scheme, _, rest = tiles_url.partition("://")
        img.append(f"{scheme}://{rest.split('/', 1)[0]}")
    return ("default-src 'none'; script-src 'self'; style-src 'self'; "
            f"img-src {' '.join(img)}; font-src 'self'; connect-src 'self'; manifest-src 'self'; "
            "base-uri 'none'; form-action 'self'; object-src 'none'; frame-ancestors 'none'")


class SecurityHeaders:
    """Add the security headers to every HTTP response (static files, API, errors, refusals).

    ``Content-Security-Policy`` (:func:`content_security_policy`),
    ``X-Content-Type-Options: nosniff``, ``X-Frame-Options: DENY`` (with CSP
    ``frame-ancestors 'none'``: the panel cannot be framed, no clickjacking of
    the abort button), ``Referrer-Policy: no-referrer``,
    ``Cross-Origin-Opener-Policy: same-origin``.
    """

    def __init__(self, app: ASGIApp, csp: str) -> None:
        self.app = app
        self.headers = [
            (b"content-security-policy", csp.encode()),
            (b"x-content-type-options", b"nosniff"),
            (b"x-frame-options", b"DENY"),
            (b"referrer-policy", b"no-referrer"),
            (b"cross-origin-opener-policy", b"same-origin"),
        ]
        self.names = {k for k, _ in self.headers}

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return

        async def with_headers(msg: Message) -> None:
            if msg["type"] == "http.response.start":
                kept = [(k, v) for k, v in msg.get("headers", []) if k.lower() not in self.names]
                msg = {**msg, "headers": kept + self.headers}
            await send(msg)

        await self.app(scope, receive, with_headers)


class BodyLimit:
    """Refuse request bodies larger than ``max_bytes`` with 413, by ``Content-Length`` or while they stream.

    A chunked body has no length: its bytes are counted as they arrive and the
    request is cut off at the first chunk past the limit (never buffered whole).
    The app's own answer to the cut-off body (e.g. a JSON parse error) is
    dropped and 413 sent instead.
    """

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
                    await too_large(self.max_bytes, n)(scope, receive, send)
                    return
        seen = 0
        over = False
        started = False

        async def limited() -> Message:
            nonlocal seen, over
            if over:
                return {"type": "http.disconnect"}
            msg = await receive()
            if msg["type"] == "http.request":
                seen += len(msg.get("body", b""))
                if seen > self.max_bytes:
                    over = True
                    raise BodyTooLarge
            return msg

        async def guarded(msg: Message) -> None:
            nonlocal started
            if over:
                return  # the app's answer to a cut-off body: replaced by 413 below
            started = True
            await send(msg)

        try:
            await self.app(scope, limited, guarded)
        except BodyTooLarge:
            pass
        if over and not started:
            await too_large(self.max_bytes, seen, streamed=True)(scope, receive, send)


class BodyTooLarge(Exception):
    """Raised inside the app's ``receive`` when a streamed body passes the limit."""


def too_large(limit: int, n: int, streamed: bool = False) -> JSONResponse:
    """The 413 answer (one line of ``detail``)."""
    what = (f"more than {limit} bytes (streamed, cut off at {n})" if streamed
            else f"{n} bytes" if n >= 0 else "an invalid Content-Length")
    return JSONResponse({"detail": f"request body: {what}, expected at most {limit} bytes"},
                        status_code=status.HTTP_413_CONTENT_TOO_LARGE, headers={"Connection": "close"})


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
    tests) are not affected; the token still applies to them.  The ``Host``
    itself was checked before (:class:`HostAllowList`): a rebound DNS name
    never gets here.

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
        headers: dict[bytes, bytes] = {k: v for k, v in scope.get("headers", [])}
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
        resp = JSONResponse({"detail": f"cross-origin request refused: Origin {o[:100]!r} is not this server; "
                                       "send commands from the panel it serves (or without an Origin header)"},
                            status_code=status.HTTP_403_FORBIDDEN)
        await resp(scope, receive, send)
