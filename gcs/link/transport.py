"""Bytes to and from one vehicle: the UDP or TCP socket of a link and the MAVLink parser behind it.

``udp`` sends to the vehicle's address from an ephemeral local port bound to loopback (or to
the URL's ``?bind=``) and drops every datagram that does not come from that address;
``udpin`` listens and answers one peer, the address the link adopted (:meth:`Transport.adopt_peer`,
on the vehicle's heartbeat), never simply the last sender; ``tcp`` is a client that reconnects
:data:`TCP_RECONNECT_S` after a drop (:mod:`gcs.link.url`).  Datagrams from anyone else reach
the link tagged with their address (``udpin`` before and besides its peer) or not at all
(``udp``, counted in :attr:`Transport.foreign_datagrams`): a stranger on the same machine can
no longer answer for the vehicle (issue 14).  Parsing runs in pymavlink's
``robust_parsing`` mode and never raises: garbage, truncated packets and bad CRCs come out
as ``BAD_DATA`` messages or a count of broken chunks; each UDP datagram is parsed on its own
so a truncated packet never joins the next datagram.

The link (:class:`gcs.link.connection.MavLink`) owns what the messages mean (counters,
``.tlog``, heartbeats, listeners); this module owns only sockets and framing, so the link's
state keeping does not depend on which transport carries it.
"""

from __future__ import annotations

import asyncio
import ipaddress
import logging
import socket
from collections.abc import Callable
from typing import Any

from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from gcs.link.codec import decode_frames
from gcs.link.url import LinkUrl

__all__ = ["TCP_RECONNECT_S", "MessagesHandler", "Transport", "new_parser"]

_LOG = logging.getLogger(__name__)

#: Wait between TCP reconnection attempts (s).
TCP_RECONNECT_S = 1.0
_TCP_READ_BYTES = 65536

#: Receives what one chunk of bytes parsed into: the messages (``BAD_DATA`` ones included),
#: how many chunks were broken before them (a parser error or a truncated datagram) and the
#: sender's address when it is not the link's peer (``udpin`` only; ``None`` = from the peer).
MessagesHandler = Callable[[list[Any], int, Any], None]


def new_parser() -> Any:
    """A pymavlink ``MAVLink`` parser in ``robust_parsing`` mode (never raises on bad bytes)."""
    parser = mavlink2.MAVLink(None)
    parser.robust_parsing = True
    return parser


def _loopback(address: Any) -> bool:
    try:
        return ipaddress.ip_address(str(address[0]).split("%")[0]).is_loopback
    except ValueError:
        return False


class _Datagram(asyncio.DatagramProtocol):
    def __init__(self, transport: Transport) -> None:
        self._transport = transport

    def datagram_received(self, data: bytes, addr: Any) -> None:
        self._transport._on_datagram(data, addr)

    def error_received(self, exc: Exception) -> None:  # ICMP port unreachable: vehicle not there (yet)
        _LOG.debug("%s: udp error: %s", self._transport.name, exc)


class Transport:
    """The socket of one link and its parser.

    Parameters
    ----------
    url : LinkUrl
        Where to connect or listen.
    name : str
        Label for logs.
    on_messages : callable
        Called with ``(messages, broken, sender)`` for every chunk of bytes received
        (see :data:`MessagesHandler`).
    parser_factory : callable
        Makes the (robust) parser; the link's adds its signing state (:mod:`gcs.link.signing`).
    fast_decode : bool
        Parse the frames :mod:`gcs.link.codec` handles with it, the rest with the parser
        (same messages either way; off for a signing link, whose parser checks signatures).
    """

    def __init__(self, url: LinkUrl, name: str, on_messages: MessagesHandler,
                 parser_factory: Callable[[], Any] = new_parser, *, fast_decode: bool = True) -> None:  # fmt: skip
        self.url = url
        self.name = name
        self._on_messages = on_messages
        self._new_parser = parser_factory
        self._parser = parser_factory()
        self._fast_decode = fast_decode
        #: datagrams dropped because they did not come from the vehicle's address (``udp``)
        self.foreign_datagrams = 0
        self._udp: asyncio.DatagramTransport | None = None
        self._tcp_writer: asyncio.StreamWriter | None = None
        self._tcp_reader: asyncio.StreamReader | None = None
        self._peer: Any = None
        self.local_address: Any = None

    async def open(self, loop: asyncio.AbstractEventLoop) -> None:
        """Bind the UDP socket or connect the TCP one (the TCP reader is :meth:`tcp_loop`).

        Raises
        ------
        OSError
            If the socket cannot be bound or the address does not resolve.
        """
        if self.url.scheme == "tcp":
            await self._tcp_connect()
        else:
            await self._udp_open(loop)

    async def _udp_open(self, loop: asyncio.AbstractEventLoop) -> None:
        infos = await loop.getaddrinfo(self.url.host, self.url.port, type=socket.SOCK_DGRAM)
        if not infos:
            raise OSError(f"{self.url}: host does not resolve")
        family, _, _, _, address = infos[0]
        if self.url.scheme == "udpin":
            transport, _ = await loop.create_datagram_endpoint(
                lambda: _Datagram(self), local_addr=(str(address[0]), int(address[1])), family=family
            )
            self._peer = None
        else:
            bind = self.url.bind
            if bind is None:
                if not _loopback(address):
                    raise OSError(
                        f"{self.url}: the vehicle is not on loopback and udp links bind to loopback; "
                        f"name the local address to bind: {self.url}?bind=0.0.0.0 (or an interface address)"
                    )
                bind = "::1" if family == socket.AF_INET6 else "127.0.0.1"
            transport, _ = await loop.create_datagram_endpoint(
                lambda: _Datagram(self), local_addr=(bind, 0), family=family
            )
            self._peer = address
        self._udp = transport
        self.local_address = transport.get_extra_info("sockname")

    async def _tcp_connect(self) -> asyncio.StreamReader:
        reader, writer = await asyncio.open_connection(self.url.host, self.url.port)
        self._tcp_writer = writer
        self.local_address = writer.get_extra_info("sockname")
        self._peer = writer.get_extra_info("peername")
        self._parser = self._new_parser()
        self._tcp_reader = reader
        return reader

    async def tcp_loop(self) -> None:
        """Read the TCP stream until cancelled, reconnecting after a drop."""
        reader: asyncio.StreamReader | None = self._tcp_reader
        while True:
            if reader is None:
                try:
                    reader = await self._tcp_connect()
                except OSError as exc:
                    _LOG.debug("%s: reconnect failed: %s", self.name, exc)
                    await asyncio.sleep(TCP_RECONNECT_S)
                    continue
            try:
                data = await reader.read(_TCP_READ_BYTES)
            except (OSError, asyncio.IncompleteReadError) as exc:
                _LOG.debug("%s: tcp read failed: %s", self.name, exc)
                data = b""
            if not data:
                self._drop_tcp()
                reader = None
                await asyncio.sleep(TCP_RECONNECT_S)
                continue
            self._feed(data, stream=True)

    def _drop_tcp(self) -> None:
        writer, self._tcp_writer = self._tcp_writer, None
        if writer is not None:
            writer.close()

    def close(self) -> None:
        """Close the socket (idempotent)."""
        if self._udp is not None:
            self._udp.close()
            self._udp = None
        self._drop_tcp()

    def transmit(self, packet: bytes) -> bool:
        """Send one packed message; ``False`` when there is nowhere to send it or the socket fails."""
        try:
            if self._udp is not None and self._peer is not None:
                self._udp.sendto(packet, self._peer)
            elif self._tcp_writer is not None:
                self._tcp_writer.write(packet)
            else:
                return False
        except OSError as exc:
            _LOG.debug("%s: send failed: %s", self.name, exc)
            return False
        return True

    @property
    def peer(self) -> Any:
        """The address this transport sends to and trusts (``None``: a ``udpin`` link that has none yet)."""
        return self._peer

    def adopt_peer(self, addr: Any) -> None:
        """``udpin``: answer ``addr`` from now on and treat its datagrams as the vehicle's."""
        if self.url.scheme == "udpin":
            self._peer = addr

    def _on_datagram(self, data: bytes, addr: Any) -> None:
        from_peer = self._peer is not None and tuple(addr[:2]) == tuple(self._peer[:2])
        if not from_peer and self.url.scheme != "udpin":
            self.foreign_datagrams += 1  # udp: only the vehicle's address answers for the vehicle
            return
        self._feed(data, stream=False, sender=None if from_peer else addr)

    def _feed(self, data: bytes, *, stream: bool, sender: Any = None) -> None:
        fast: list[Any] = []
        if self._fast_decode and self._parser.buf_len() == 0:  # nothing of an earlier chunk pending
            fast, used = decode_frames(data)
            if used == len(data):
                self._on_messages(fast, 0, sender)
                return
            data = data[used:]  # pymavlink from the first frame the codec does not take
        try:
            msgs = fast + (self._parser.parse_buffer(data) or [])
        except Exception:
            self._parser = self._new_parser()
            self._on_messages(fast, 1, sender)
            return
        broken = 0
        if not stream and self._parser.buf_len() > 0:
            broken = 1
            self._parser = self._new_parser()  # truncated packet: never join it to the next datagram
        self._on_messages(msgs, broken, sender)
