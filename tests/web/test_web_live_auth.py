"""``/live`` needs the server's token like the commands do: a real uvicorn on 127.0.0.1, a ``websockets`` client.

Without the right token the server accepts the handshake and closes at once with
1008 (policy violation) before any frame; the token is taken from
``Authorization: Bearer``, the ``mts-gcs.bearer.<base64url>`` subprotocol (the
panel's way) or ``?token=``.  Without a server token (loopback) any client is
served, but not a page of another site (its browser sends that site's
``Origin``): that handshake is refused with 403, token or not.
"""

from __future__ import annotations

import asyncio
import json
from collections.abc import Iterator
from typing import Any

import pytest
from websockets.asyncio.client import connect
from websockets.exceptions import ConnectionClosed, InvalidStatus
from websockets.typing import Origin
from webtest_helpers import LiveServer

from web.deps import LIVE_SUBPROTOCOL, bearer_subprotocol
from web.fleet import SitlFleetProvider
from web.settings import Settings

TOKEN = "s3cret/tok+en"  # '/' and '+' differ between base64 and base64url


@pytest.fixture(scope="module")
def servers(tmp_path_factory: pytest.TempPathFactory) -> Iterator[dict[str, LiveServer]]:
    runs = tmp_path_factory.mktemp("runs")
    with (LiveServer(Settings(runs_dir=runs, run_figures=False, token=TOKEN), SitlFleetProvider(speedup=50.0)) as with_token,
          LiveServer(Settings(runs_dir=runs, run_figures=False), SitlFleetProvider(speedup=50.0)) as open_):
        yield {"token": with_token, "open": open_}


async def _first_frame(url: str, **kw: Any) -> tuple[dict[str, Any], str | None]:
    async with connect(url, open_timeout=10, close_timeout=2, **kw) as ws:
        frame = json.loads(await asyncio.wait_for(ws.recv(), 10))
        return frame, ws.subprotocol


async def _refusal(url: str, **kw: Any) -> tuple[int, str, int]:
    """Connect, read until closed; the close code, its reason and how many frames came before."""
    frames = 0
    async with connect(url, open_timeout=10, close_timeout=2, **kw) as ws:
        try:
            while True:
                await asyncio.wait_for(ws.recv(), 10)
                frames += 1
        except ConnectionClosed as exc:
            assert exc.rcvd is not None, "closed without a close frame"
            return exc.rcvd.code, exc.rcvd.reason, frames
    raise AssertionError("unreachable")


@pytest.mark.parametrize("how", ["nothing", "wrong bearer", "basic scheme", "wrong subprotocol",
                                 "raw token as subprotocol", "wrong query", "empty query"])
def test_live_without_the_right_token_is_closed_with_1008_before_any_frame(servers: dict[str, LiveServer],
                                                                           how: str) -> None:
    srv = servers["token"]
    kw: dict[str, Any] = {}
    url = srv.ws_url
    if how == "wrong bearer":
        kw["additional_headers"] = {"Authorization": "Bearer wrong-token"}
    elif how == "basic scheme":
        kw["additional_headers"] = {"Authorization": f"Basic {TOKEN}"}
    elif how == "wrong subprotocol":
        kw["subprotocols"] = [LIVE_SUBPROTOCOL, bearer_subprotocol("wrong-token")]
    elif how == "raw token as subprotocol":
        kw["subprotocols"] = [LIVE_SUBPROTOCOL, "mts-gcs.bearer.s3cret-tok-en"]
    elif how == "wrong query":
        url += "?token=wrong-token"
    elif how == "empty query":
        url += "?token="
    code, reason, frames = asyncio.run(_refusal(url, **kw))
    assert (code, frames) == (1008, 0)
    assert "missing or wrong token" in reason


@pytest.mark.parametrize("how", ["bearer header", "subprotocol", "query"])
def test_live_with_the_token_is_served_numbered_frames(servers: dict[str, LiveServer], how: str) -> None:
    from urllib.parse import quote

    srv = servers["token"]
    kw: dict[str, Any] = {}
    url = srv.ws_url
    if how == "bearer header":
        kw["additional_headers"] = {"Authorization": f"Bearer {TOKEN}"}
    elif how == "subprotocol":
        kw["subprotocols"] = [LIVE_SUBPROTOCOL, bearer_subprotocol(TOKEN)]
    else:
        url += "?token=" + quote(TOKEN, safe="")
    frame, sub = asyncio.run(_first_frame(url, **kw))
    assert frame["type"] == "frame" and frame["seq"] == 1
    assert [v["name"] for v in frame["vehicles"]] == ["leader", "follower_1", "follower_2"]
    # the panel's protocol is selected (a browser fails a handshake that selects none); never the token's
    assert sub == (LIVE_SUBPROTOCOL if how == "subprotocol" else None)


def test_live_without_a_server_token_serves_any_client_on_loopback(servers: dict[str, LiveServer]) -> None:
    frame, sub = asyncio.run(_first_frame(servers["open"].ws_url))
    assert frame["seq"] == 1 and frame["run"]["phase"] == "idle" and sub is None
    frame, sub = asyncio.run(_first_frame(servers["open"].ws_url, subprotocols=[LIVE_SUBPROTOCOL]))
    assert frame["seq"] == 1 and sub == LIVE_SUBPROTOCOL


def test_config_tells_the_panel_a_token_is_needed(servers: dict[str, LiveServer]) -> None:
    import httpx

    assert httpx.get(servers["token"].url + "config", timeout=5).json()["auth_required"] is True
    assert httpx.get(servers["open"].url + "config", timeout=5).json()["auth_required"] is False


async def _handshake(url: str, origin: str, **kw: Any) -> int:
    """101 and a frame when the server takes the connection, else the HTTP status it refused it with."""
    try:
        async with connect(url, origin=Origin(origin), open_timeout=10, **kw) as ws:
            json.loads(await asyncio.wait_for(ws.recv(), 10))
            return 101
    except InvalidStatus as exc:
        return exc.response.status_code


def test_live_from_another_sites_page_is_refused_at_the_handshake_even_without_a_server_token(
        servers: dict[str, LiveServer]) -> None:
    srv, tok = servers["open"], servers["token"]
    assert asyncio.run(_handshake(srv.ws_url, "http://evil.example")) == 403
    assert asyncio.run(_handshake(srv.ws_url, "null")) == 403
    assert asyncio.run(_handshake(srv.ws_url, f"http://127.0.0.1:{srv.port + 1}")) == 403
    assert asyncio.run(_handshake(srv.ws_url, f"http://127.0.0.1:{srv.port}")) == 101  # the panel's own page
    # a foreign page is refused even when it knows the token
    auth = {"subprotocols": [LIVE_SUBPROTOCOL, bearer_subprotocol(TOKEN)]}
    assert asyncio.run(_handshake(tok.ws_url, "http://evil.example", **auth)) == 403
    assert asyncio.run(_handshake(tok.ws_url, f"http://127.0.0.1:{tok.port}", **auth)) == 101
