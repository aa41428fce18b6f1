"""Where a link goes: ``udp:``, ``udpin:`` and ``tcp:HOST:PORT`` addresses, parsed and checked.

* ``udp:HOST:PORT`` - send to the vehicle's ``HOST:PORT`` from an ephemeral
  local port (``udpout``-like; the vehicle answers the address it heard from,
  as the simulated fleet in ``sitl_stub`` and ArduPilot do);
* ``udpin:HOST:PORT`` - listen on ``HOST:PORT`` and answer the address a
  datagram last came from (nothing is sent before the first datagram);
* ``tcp:HOST:PORT`` - TCP client (ArduPilot SITL serves ``tcp:127.0.0.1:5760``
  and ``5760 + 10 * i`` for instance ``i``); reconnects after a drop.

Apart from the link itself because the CLI and the web panel check addresses typed by a
user (one clear line naming ``url``) long before any socket is opened.

Examples
--------
>>> LinkUrl.parse("udp:127.0.0.1:14550")
LinkUrl(scheme='udp', host='127.0.0.1', port=14550)
>>> str(LinkUrl.parse("tcp:localhost:5760"))
'tcp:localhost:5760'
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
    """

    scheme: str
    host: str
    port: int

    @classmethod
    def parse(cls, text: str) -> LinkUrl:
        """Parse ``SCHEME:HOST:PORT``; raises ``ValueError`` naming ``url`` on bad input."""
        if not isinstance(text, str):
            raise ValueError(f"url: {_URL_HELP}, got {text!r}")
        scheme, sep, rest = text.strip().partition(":")
        host, sep2, port_text = rest.rpartition(":")
        scheme = scheme.lower()
        if not sep or not sep2 or scheme not in _SCHEMES or not host:
            raise ValueError(f"url: {_URL_HELP}, got {text!r}")
        if host.startswith("[") and host.endswith("]"):
            host = host[1:-1]
        try:
            port = int(port_text)
        except ValueError:
            raise ValueError(f"url: port: expected an integer in [1, 65535], got {port_text!r} in {text!r}") from None
        low = 0 if scheme == "udpin" else 1
        if not low <= port <= 65535:
            raise ValueError(f"url: port: expected an integer in [{low}, 65535], got {port} in {text!r}")
        return cls("udp" if scheme == "udpout" else scheme, host, port)

    def __str__(self) -> str:
        host = f"[{self.host}]" if ":" in self.host else self.host
        return f"{self.scheme}:{host}:{self.port}"
