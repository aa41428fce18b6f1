"""Where a link goes: ``udp:``, ``udpin:`` and ``tcp:HOST:PORT`` addresses, parsed and checked.

* ``udp:HOST:PORT`` - send to the vehicle's ``HOST:PORT`` from an ephemeral
  local port (``udpout``-like; the vehicle answers the address it heard from,
  as the simulated fleet in ``sitl_stub`` and ArduPilot do);
* ``udpin:HOST:PORT`` - listen on ``HOST:PORT`` and answer the address a
  datagram last came from (nothing is sent before the first datagram);
* ``tcp:HOST:PORT`` - TCP client (ArduPilot SITL serves ``tcp:127.0.0.1:5760``
  and ``5760 + 10 * i`` for instance ``i``); reconnects after a drop.

A ``udp:`` link binds its local socket to loopback (``127.0.0.1`` / ``::1``) and answers only
datagrams from the vehicle's ``HOST:PORT``; a vehicle that is not on loopback needs the local
address said out loud, ``udp:HOST:PORT?bind=0.0.0.0`` (or an interface address), so that no
socket is opened on every interface by default (issue 14).  ``udpin:HOST:PORT`` binds where it
is told: ``udpin:0.0.0.0:14550`` is the explicit form for listening on every interface.

Apart from the link itself because the CLI and the web panel check addresses typed by a
user (one clear line naming ``url``) long before any socket is opened.

Examples
--------
>>> LinkUrl.parse("udp:127.0.0.1:14550")
LinkUrl(scheme='udp', host='127.0.0.1', port=14550, bind=None)
>>> str(LinkUrl.parse("tcp:localhost:5760"))
'tcp:localhost:5760'
>>> str(LinkUrl.parse("udp:10.0.0.7:14550?bind=0.0.0.0"))
'udp:10.0.0.7:14550?bind=0.0.0.0'
>>> LinkUrl.parse("serial:/dev/ttyUSB0")
Traceback (most recent call last):
...
ValueError: url: expected udp:HOST:PORT, udpin:HOST:PORT or tcp:HOST:PORT, got 'serial:/dev/ttyUSB0'
"""

from __future__ import annotations

from dataclasses import dataclass

__all__ = ["LinkUrl"]

_SCHEMES = ("udp", "udpout", "udpin", "tcp")
_URL_HELP = "expected udp:HOST:PORT, udpin:HOST:PORT or tcp:HOST:PORT"


@dataclass(frozen=True)
class LinkUrl:
    """A parsed link address.

    Attributes
    ----------
    scheme : str
        ``"udp"`` (send to the vehicle, ``udpout`` is accepted as an alias),
        ``"udpin"`` (listen) or ``"tcp"`` (client).
    host : str
        Host name or address.
    port : int
        Port; ``udpin`` also accepts 0 (any free port, see :attr:`gcs.link.connection.MavLink.local_address`).
    bind : str or None
        ``udp`` only: the local address to bind (``?bind=ADDR``); ``None`` = loopback, which only
        reaches a vehicle on loopback.
    """

    scheme: str
    host: str
    port: int
    bind: str | None = None

    @classmethod
    def parse(cls, text: str) -> LinkUrl:
        """Parse ``SCHEME:HOST:PORT``; raises ``ValueError`` naming ``url`` on bad input."""
        if not isinstance(text, str):
            raise ValueError(f"url: {_URL_HELP}, got {text!r}")
        text_in = text
        text, qmark, query = text.strip().partition("?")
        bind: str | None = None
        if qmark:
            key, eq, value = query.partition("=")
            if key != "bind" or not eq or not value.strip() or "?" in value:
                raise ValueError(f"url: expected ?bind=ADDR after the port, got {'?' + query!r} in {text_in!r}")
            bind = value.strip().strip("[]")
        scheme, sep, rest = text.partition(":")
        host, sep2, port_text = rest.rpartition(":")
        scheme = scheme.lower()
        if not sep or not sep2 or scheme not in _SCHEMES or not host:
            raise ValueError(f"url: {_URL_HELP}, got {text_in!r}")
        if host.startswith("[") and host.endswith("]"):
            host = host[1:-1]
        try:
            port = int(port_text)
        except ValueError:
            raise ValueError(
                f"url: port: expected an integer in [1, 65535], got {port_text!r} in {text_in!r}"
            ) from None
        low = 0 if scheme == "udpin" else 1
        if not low <= port <= 65535:
            raise ValueError(f"url: port: expected an integer in [{low}, 65535], got {port} in {text_in!r}")
        scheme = "udp" if scheme == "udpout" else scheme
        if bind is not None and scheme != "udp":
            raise ValueError(f"url: ?bind= is only for udp:HOST:PORT (udpin binds HOST itself), got {text_in!r}")
        return cls(scheme, host, port, bind)

    def __str__(self) -> str:
        host = f"[{self.host}]" if ":" in self.host else self.host
        suffix = f"?bind={self.bind}" if self.bind is not None else ""
        return f"{self.scheme}:{host}:{self.port}{suffix}"
