"""FastAPI dependencies as named ``Annotated`` aliases (handler signatures read like a spec)."""

from __future__ import annotations

import base64
import binascii
import secrets
from typing import Annotated

from fastapi import Depends, HTTPException, Request, WebSocket, status
from fastapi.security import HTTPAuthorizationCredentials, HTTPBearer

from web.service import RunService
from web.settings import Settings


def get_service(request: Request) -> RunService:
    service: RunService = request.app.state.service
    return service


def get_settings(request: Request) -> Settings:
    settings: Settings = request.app.state.settings
    return settings


ServiceDep = Annotated[RunService, Depends(get_service)]
SettingsDep = Annotated[Settings, Depends(get_settings)]


bearer_scheme = HTTPBearer(auto_error=False, scheme_name="bearer",
                            description="the server's token (serve --token-file, MTS_GCS_TOKEN or --token); "
                                        "required only when the server has one")
BearerDep = Annotated[HTTPAuthorizationCredentials | None, Depends(bearer_scheme)]


def require_token(request: Request, settings: SettingsDep, _creds: BearerDep) -> None:
    """``Authorization: Bearer <token>`` when the server has a token (401 otherwise).

    Used by every command and by every GET that reveals the hidden target, the planned
    or flown paths or the run (:data:`CommandAuth`, :data:`ReadAuth`); ``_creds`` only
    puts the bearer scheme in the OpenAPI document (the header is compared here).
    """
    if settings.token is None:
        return
    auth = request.headers.get("authorization", "")
    scheme, _, given = auth.partition(" ")
    if scheme.lower() != "bearer" or not secrets.compare_digest(given.strip().encode(), settings.token.encode()):
        raise HTTPException(
            status.HTTP_401_UNAUTHORIZED,
            detail="missing or wrong bearer token: send 'Authorization: Bearer <token>'",
            headers={"WWW-Authenticate": "Bearer"},
        )


CommandAuth = Depends(require_token)
ReadAuth = Depends(require_token)
"""The same check on GETs that reveal the target, paths or run state (all but the scenario list, config, health)."""

LIVE_SUBPROTOCOL = "mts-gcs.live"
"""The WebSocket subprotocol ``/live`` selects when a client offers it (browsers need one selected)."""
BEARER_SUBPROTOCOL_PREFIX = "mts-gcs.bearer."
"""A client may offer ``mts-gcs.bearer.<base64url(token) without padding>`` to send the token."""


def bearer_subprotocol(token: str) -> str:
    """The subprotocol carrying ``token`` (what the panel offers next to :data:`LIVE_SUBPROTOCOL`).

    Examples
    --------
    >>> bearer_subprotocol("s3cret/token")
    'mts-gcs.bearer.czNjcmV0L3Rva2Vu'
    >>> token_from_subprotocol(bearer_subprotocol("s3cret/token"))
    's3cret/token'
    """
    return BEARER_SUBPROTOCOL_PREFIX + base64.urlsafe_b64encode(token.encode()).decode().rstrip("=")


def token_from_subprotocol(protocol: str) -> str | None:
    """The token in a ``mts-gcs.bearer.*`` subprotocol, ``None`` for anything else or bad base64url.

    Examples
    --------
    >>> token_from_subprotocol("mts-gcs.live") is None, token_from_subprotocol("mts-gcs.bearer.%%") is None
    (True, True)
    """
    if not protocol.startswith(BEARER_SUBPROTOCOL_PREFIX):
        return None
    text = protocol[len(BEARER_SUBPROTOCOL_PREFIX):]
    try:
        raw = base64.b64decode(text + "=" * (-len(text) % 4), altchars=b"-_", validate=True)
        return raw.decode()
    except (binascii.Error, ValueError):
        return None


def live_tokens(ws: WebSocket) -> list[str]:
    """Every token a WebSocket client sent: ``Authorization: Bearer``, a bearer subprotocol, ``?token=``."""
    out = []
    scheme, _, given = ws.headers.get("authorization", "").partition(" ")
    if scheme.lower() == "bearer":
        out.append(given.strip())
    for proto in ws.scope.get("subprotocols", []):
        tok = token_from_subprotocol(str(proto))
        if tok is not None:
            out.append(tok)
    out.extend(ws.query_params.getlist("token"))
    return out


def live_authorized(ws: WebSocket, settings: Settings) -> bool:
    """``True`` when the server has no token or the client sent it (any of the ways in :func:`live_tokens`)."""
    if settings.token is None:
        return True
    want = settings.token.encode()
    ok = False
    for tok in live_tokens(ws):
        ok |= secrets.compare_digest(tok.encode(), want)
    return ok
