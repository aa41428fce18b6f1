"""``/live``: a WebSocket pushing frames at ``live_hz`` (vehicles, run, tracks, planned segments, belief, events).

Each frame carries a per-connection ``seq`` (1, 2, 3, ...) so a client can tell a
dropped frame; tracks, belief, planned segments and events are sent when they
change (the first frame has everything).

Authentication: when the server has a token, a client must send it in one of
three ways: ``Authorization: Bearer <token>`` (non-browser clients), the
subprotocol ``mts-gcs.bearer.<base64url(token)>`` offered next to
``mts-gcs.live`` (what the panel does: a browser cannot set headers on a
WebSocket), or ``?token=<token>`` (simple tools; the token then shows in URLs).
Without the right token the handshake completes and the server closes at once
with code 1008 (policy violation) and a reason, before any frame: a browser gets
the code, a refused handshake would only show 1006.  Without a server token
(loopback only) every client is served.  A handshake from a page of another site
(an ``Origin`` that is not this server nor in ``Settings.allowed_origins``) is
refused with 403 before this handler (:class:`web.app.SameOrigin`).
"""

from __future__ import annotations

import asyncio
import contextlib

from fastapi import APIRouter, WebSocket, WebSocketDisconnect, status

from web.deps import LIVE_SUBPROTOCOL, live_authorized
from web.records import LiveCursor
from web.service import RunService, dumps

router = APIRouter(tags=["live"])


@router.websocket("/live")
async def live(ws: WebSocket) -> None:
    service: RunService = ws.app.state.service
    await ws.accept(subprotocol=LIVE_SUBPROTOCOL if LIVE_SUBPROTOCOL in ws.scope.get("subprotocols", []) else None)
    if not live_authorized(ws, service.settings):
        await ws.close(code=status.WS_1008_POLICY_VIOLATION,
                       reason="missing or wrong token: send it as 'Authorization: Bearer', subprotocol or ?token=")
        return
    cur = LiveCursor()
    period = 1.0 / service.settings.live_hz
    loop = asyncio.get_running_loop()
    nxt = loop.time()

    async def drain() -> None:  # notice a closed socket; ignore what the client says
        while True:
            msg = await ws.receive()
            if msg["type"] == "websocket.disconnect":
                return

    reader = asyncio.ensure_future(drain())
    try:
        while not reader.done():
            await ws.send_text(dumps(service.live_frame(cur)))
            nxt += period
            delay = nxt - loop.time()
            if delay < -period:
                nxt, delay = loop.time(), 0.0
            await asyncio.wait({reader}, timeout=max(delay, 0.0))
    except (WebSocketDisconnect, RuntimeError, ConnectionError):
        pass
    finally:
        reader.cancel()
        with contextlib.suppress(BaseException):
            await reader
