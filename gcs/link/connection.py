"""asyncio MAVLink 2 link to one vehicle: transport, heartbeats, link state, subscribers, ``.tlog``.

One :class:`MavLink` talks to one vehicle over one of

* ``udp:HOST:PORT`` - send to the vehicle's ``HOST:PORT`` from an ephemeral
  local port (``udpout``-like; the vehicle answers the address it heard from,
  as the simulated fleet in ``sitl_stub`` and ArduPilot do);
* ``udpin:HOST:PORT`` - listen on ``HOST:PORT`` and answer the address a
  datagram last came from (nothing is sent before the first datagram);
* ``tcp:HOST:PORT`` - TCP client (ArduPilot SITL serves ``tcp:127.0.0.1:5760``
  and ``5760 + 10 * i`` for instance ``i``); reconnects after a drop.

Framing uses the link's own pymavlink ``MAVLink`` object (MAVLink 2, system
255, component 190 by default) writing into a bytes buffer; no ``mavutil``
connection objects.  Parsing runs in ``robust_parsing`` mode and never
raises: garbage, truncated packets and bad CRCs are counted and dropped; each
UDP datagram is parsed on its own so a truncated packet never joins the next
datagram.

While open, the link sends a GCS ``HEARTBEAT`` every ``heartbeat_period_s``
(1 s) and tracks the vehicle's: the first autopilot heartbeat (not from a GCS,
autopilot not ``MAV_AUTOPILOT_INVALID``) fixes ``target_system`` unless one was
given.  The :class:`LinkState` is ``CONNECTING`` until that heartbeat, then
``UP``; ``LOST`` once ``lost_after_s`` (3 s) pass without one, ``UP`` again at
the next.  Every message in and out is written to the ``.tlog`` when one is
given (:mod:`gcs.link.tlog`).

Incoming messages reach subscribers: plain callbacks (:meth:`MavLink.add_listener`,
called synchronously from the receive path, as the transfer driver needs) and
asyncio queues (:meth:`MavLink.subscribe`).

Small command helpers (:meth:`MavLink.send_command_long`, :meth:`MavLink.set_mode`,
:meth:`MavLink.arm`, :meth:`MavLink.disarm`) return the vehicle's
``COMMAND_ACK`` as a :class:`CommandAck`, retrying on timeout.

Telemetry rates: :meth:`MavLink.request_message_rates` asks for each message
with ``MAV_CMD_SET_MESSAGE_INTERVAL`` (511) and checks its ``COMMAND_ACK``; a
message refused, unsupported or unanswered falls back to the old
``REQUEST_DATA_STREAM`` (66) for the stream that carries it (ArduPilot's
``SRn_*`` groups).  Rates are in the vehicle's time: at a SITL speed-up ``S``
they arrive ``S`` times faster in wall time.

Receive stamps: every incoming message is stamped once, before the ``.tlog``
write and the listeners, with the link's monotonic clock
(:attr:`MavLink.last_rx_s`) and the wall clock the ``.tlog`` records
(:attr:`MavLink.last_rx_unix_s`, the very number written in front of the
packet), so a listener can pair vehicles on the GCS's own time and a
recomputation from the ``.tlog`` uses the same time base.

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

import asyncio
import contextlib
import logging
import math
import os
import socket
import time
from collections.abc import Callable, Collection, Coroutine, Mapping, Sequence
from dataclasses import dataclass
from enum import Enum
from types import MappingProxyType
from typing import Any

from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from gcs.link.tlog import TlogWriter

__all__ = [
    "ARDUPLANE_MODES",
    "CommandAck",
    "DATA_STREAM_OF",
    "LinkError",
    "LinkState",
    "LinkStats",
    "LinkUrl",
    "MavLink",
    "RateRequest",
    "MessageSubscription",
    "VehicleHeartbeat",
]

_LOG = logging.getLogger(__name__)

#: ArduPlane ``custom_mode`` numbers by mode name (ArduPlane ``mode.h``).
ARDUPLANE_MODES: Mapping[str, int] = MappingProxyType(
    {
        "MANUAL": 0,
        "CIRCLE": 1,
        "STABILIZE": 2,
        "TRAINING": 3,
        "ACRO": 4,
        "FBWA": 5,
        "FBWB": 6,
        "CRUISE": 7,
        "AUTOTUNE": 8,
        "AUTO": 10,
        "RTL": 11,
        "LOITER": 12,
        "TAKEOFF": 13,
        "AVOID_ADSB": 14,
        "GUIDED": 15,
        "QSTABILIZE": 17,
        "QHOVER": 18,
        "QLOITER": 19,
        "QLAND": 20,
        "QRTL": 21,
        "QAUTOTUNE": 22,
        "QACRO": 23,
        "THERMAL": 24,
        "LOITER_ALT_QLAND": 25,
    }
)
_MODE_NAMES = {number: name for name, number in ARDUPLANE_MODES.items()}

_SCHEMES = ("udp", "udpout", "udpin", "tcp")
_URL_HELP = "expected udp:HOST:PORT, udpin:HOST:PORT or tcp:HOST:PORT"
_MAV_RESULT_IN_PROGRESS = 5
_FORCE_ARM_MAGIC = 2989.0
_FORCE_DISARM_MAGIC = 21196.0
_WATCHDOG_PERIOD_S = 0.1
_TCP_RECONNECT_S = 1.0
_TCP_READ_BYTES = 65536


class LinkError(RuntimeError):
    """The link cannot do what was asked (not open, no vehicle heartbeat yet)."""


class LinkState(Enum):
    """State of a :class:`MavLink`."""

    CLOSED = "closed"  # not opened yet, or closed
    CONNECTING = "connecting"  # open, no vehicle heartbeat yet
    UP = "up"  # a vehicle heartbeat within the last lost_after_s
    LOST = "lost"  # no vehicle heartbeat for lost_after_s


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
        Port; ``udpin`` also accepts 0 (any free port, see :attr:`MavLink.local_address`).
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


@dataclass(frozen=True)
class VehicleHeartbeat:
    """Last ``HEARTBEAT`` of the vehicle.

    Attributes
    ----------
    system_id, component_id : int
        Sender of the heartbeat.
    type : int
        ``MAV_TYPE`` (1 = fixed wing).
    autopilot : int
        ``MAV_AUTOPILOT`` (3 = ArduPilot).
    base_mode : int
        ``MAV_MODE_FLAG`` bits.
    custom_mode : int
        Autopilot-specific mode number (ArduPlane: :data:`ARDUPLANE_MODES`).
    system_status : int
        ``MAV_STATE``.
    received_s : float
        Link clock time of reception.
    """

    system_id: int
    component_id: int
    type: int
    autopilot: int
    base_mode: int
    custom_mode: int
    system_status: int
    received_s: float

    @property
    def armed(self) -> bool:
        """``True`` when ``MAV_MODE_FLAG_SAFETY_ARMED`` is set."""
        return bool(self.base_mode & mavlink2.MAV_MODE_FLAG_SAFETY_ARMED)

    @property
    def mode_name(self) -> str:
        """ArduPlane mode name for ArduPilot fixed wings, else the mode number as text."""
        if self.autopilot == mavlink2.MAV_AUTOPILOT_ARDUPILOTMEGA and self.type == mavlink2.MAV_TYPE_FIXED_WING:
            return _MODE_NAMES.get(self.custom_mode, str(self.custom_mode))
        return str(self.custom_mode)


@dataclass(frozen=True)
class CommandAck:
    """Answer to a ``COMMAND_LONG``.

    Attributes
    ----------
    command : int
        ``MAV_CMD`` that was sent.
    result : int or None
        ``MAV_RESULT`` of the final ``COMMAND_ACK``; ``None`` when none came.
    attempts : int
        How many times the command was sent.
    detail : str
        Empty when acknowledged, else why not.
    """

    command: int
    result: int | None
    attempts: int
    detail: str = ""

    @property
    def accepted(self) -> bool:
        """``True`` for ``MAV_RESULT_ACCEPTED``."""
        return self.result is not None and self.result == int(mavlink2.MAV_RESULT_ACCEPTED)

    @property
    def result_name(self) -> str:
        """``MAV_RESULT`` name without prefix (``"ACCEPTED"``), or ``"NO_ACK"``."""
        if self.result is None:
            return "NO_ACK"
        entry = mavlink2.enums["MAV_RESULT"].get(self.result)
        return entry.name.removeprefix("MAV_RESULT_") if entry is not None else str(self.result)


#: ``REQUEST_DATA_STREAM`` stream carrying each message on ArduPilot (fallback of SET_MESSAGE_INTERVAL).
DATA_STREAM_OF: Mapping[str, int] = MappingProxyType(
    {
        "GLOBAL_POSITION_INT": int(mavlink2.MAV_DATA_STREAM_POSITION),
        "GPS_RAW_INT": int(mavlink2.MAV_DATA_STREAM_EXTENDED_STATUS),
        "MISSION_CURRENT": int(mavlink2.MAV_DATA_STREAM_EXTENDED_STATUS),
        "SYS_STATUS": int(mavlink2.MAV_DATA_STREAM_EXTENDED_STATUS),
        "ATTITUDE": int(mavlink2.MAV_DATA_STREAM_EXTRA1),
        "VFR_HUD": int(mavlink2.MAV_DATA_STREAM_EXTRA2),
        "SYSTEM_TIME": int(mavlink2.MAV_DATA_STREAM_EXTRA3),
    }
)


@dataclass(frozen=True)
class RateRequest:
    """Outcome of :meth:`MavLink.request_message_rates`.

    Attributes
    ----------
    requested_hz : mapping of str to float
        Rate asked per message name (vehicle time).
    results : mapping of str to str
        ``MAV_RESULT`` name of the ``SET_MESSAGE_INTERVAL`` answer per message
        (``"ACCEPTED"``, ``"UNSUPPORTED"``, ``"NO_ACK"``, ...).
    fallback_streams : mapping of int to float
        ``REQUEST_DATA_STREAM`` streams sent (stream id -> Hz) for the messages
        not accepted; empty when every message was accepted.
    """

    requested_hz: Mapping[str, float]
    results: Mapping[str, str]
    fallback_streams: Mapping[int, float]

    @property
    def all_accepted(self) -> bool:
        """Every message accepted by ``SET_MESSAGE_INTERVAL``."""
        return all(r == "ACCEPTED" for r in self.results.values())

    def summary(self) -> str:
        """One line for events and logs."""
        parts = [f"{name} {hz:g} Hz {self.results.get(name, '?')}" for name, hz in self.requested_hz.items()]
        text = "SET_MESSAGE_INTERVAL: " + ", ".join(parts)
        if self.fallback_streams:
            text += "; REQUEST_DATA_STREAM " + ", ".join(f"{k}@{v:g} Hz" for k, v in self.fallback_streams.items())
        return text


@dataclass(frozen=True)
class LinkStats:
    """Counters of a :class:`MavLink`.

    Attributes
    ----------
    sent, received : int
        Messages sent / parsed.
    bad_packets : int
        Datagrams or chunks holding bytes that did not parse.
    unsent : int
        Messages dropped because there was nowhere to send them (closed, or a
        ``udpin`` link that has not heard from anyone yet).
    listener_errors : int
        Exceptions raised by listeners (logged and swallowed).
    """

    sent: int
    received: int
    bad_packets: int
    unsent: int
    listener_errors: int


class MessageSubscription:
    """An asyncio queue of incoming messages (see :meth:`MavLink.subscribe`).

    When the queue is full the newest message is dropped and counted in
    :attr:`dropped`.  Use as a context manager, or call :meth:`close`.
    """

    def __init__(self, link: MavLink, maxsize: int, types: Collection[str] | None) -> None:
        self.queue: asyncio.Queue[Any] = asyncio.Queue(maxsize=maxsize)
        self._types = None if types is None else frozenset(types)
        self._link = link
        self.dropped = 0
        self._remove = link.add_listener(self._put)

    def _put(self, msg: Any) -> None:
        if self._types is not None and msg.get_type() not in self._types:
            return
        try:
            self.queue.put_nowait(msg)
        except asyncio.QueueFull:
            self.dropped += 1

    async def get(self, timeout_s: float | None = None) -> Any:
        """Next message; ``None`` after ``timeout_s`` seconds without one."""
        if timeout_s is None:
            return await self.queue.get()
        try:
            return await asyncio.wait_for(self.queue.get(), timeout=timeout_s)
        except TimeoutError:
            return None

    def close(self) -> None:
        """Stop receiving (idempotent)."""
        self._remove()

    def __enter__(self) -> MessageSubscription:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


class _PacketSink:
    """File-like target of ``MAVLink.send``: keeps the last packed bytes."""

    def __init__(self) -> None:
        self.packets: list[bytes] = []

    def write(self, data: bytes) -> None:
        self.packets.append(bytes(data))


class _Datagram(asyncio.DatagramProtocol):
    def __init__(self, link: MavLink) -> None:
        self._link = link

    def datagram_received(self, data: bytes, addr: Any) -> None:
        self._link._on_datagram(data, addr)

    def error_received(self, exc: Exception) -> None:  # ICMP port unreachable: vehicle not there (yet)
        _LOG.debug("%s: udp error: %s", self._link.name, exc)


def _new_parser() -> Any:
    parser = mavlink2.MAVLink(None)
    parser.robust_parsing = True
    return parser


class MavLink:
    """MAVLink 2 link to one vehicle (see the module docstring).

    Parameters
    ----------
    url : str or LinkUrl
        ``udp:HOST:PORT``, ``udpin:HOST:PORT`` or ``tcp:HOST:PORT``.
    name : str, optional
        Label for logs and reports (default: the URL).
    system_id, component_id : int
        This GCS's MAVLink address (255, 190: MAV_COMP_ID_MISSIONPLANNER).
    target_system : int, optional
        Vehicle system id; learnt from the first autopilot heartbeat if omitted.
    target_component : int
        Vehicle component addressed by commands and mission transfers (1).
    tlog : str, os.PathLike or TlogWriter, optional
        Write every message in and out there.  A path is opened by
        :meth:`open` and closed by :meth:`close`; a writer is left open.
    clock : callable, optional
        Monotonic seconds used for the link state and given to the protocol
        machines as ``now``; defaults to the running loop's ``time()``.
    heartbeat_period_s : float
        GCS heartbeat period (> 0).
    lost_after_s : float
        Silence after which the link is ``LOST`` (> 0).

    Examples
    --------
    >>> async def demo() -> str:
    ...     async with MavLink("udpin:127.0.0.1:0") as link:
    ...         return link.state.value
    >>> asyncio.run(demo())
    'connecting'
    """

    def __init__(
        self,
        url: str | LinkUrl,
        *,
        name: str | None = None,
        system_id: int = 255,
        component_id: int = 190,
        target_system: int | None = None,
        target_component: int = 1,
        tlog: str | os.PathLike[str] | TlogWriter | None = None,
        clock: Callable[[], float] | None = None,
        heartbeat_period_s: float = 1.0,
        lost_after_s: float = 3.0,
    ) -> None:
        self.url = url if isinstance(url, LinkUrl) else LinkUrl.parse(url)
        self.name = name if name is not None else str(self.url)
        for field, value, low in (
            ("system_id", system_id, 1),
            ("component_id", component_id, 0),
            ("target_component", target_component, 0),
        ):
            if isinstance(value, bool) or not isinstance(value, int) or not low <= value <= 255:
                raise ValueError(f"{field}: expected an int in [{low}, 255], got {value!r}")
        if target_system is not None and (
            isinstance(target_system, bool) or not isinstance(target_system, int) or not 1 <= target_system <= 255
        ):
            raise ValueError(f"target_system: expected None or an int in [1, 255], got {target_system!r}")
        for field, period in (("heartbeat_period_s", heartbeat_period_s), ("lost_after_s", lost_after_s)):
            if isinstance(period, bool) or not isinstance(period, int | float) or not math.isfinite(period):
                raise ValueError(f"{field}: expected a finite number of seconds > 0, got {period!r}")
            if period <= 0:
                raise ValueError(f"{field}: expected a finite number of seconds > 0, got {period!r}")
        self.system_id = system_id
        self.component_id = component_id
        self._target_system = target_system
        self.target_component = target_component
        self._tlog_arg = tlog
        self._tlog: TlogWriter | None = tlog if isinstance(tlog, TlogWriter) else None
        self._clock_arg = clock
        self._clock: Callable[[], float] = clock if clock is not None else _no_clock
        self.heartbeat_period_s = float(heartbeat_period_s)
        self.lost_after_s = float(lost_after_s)
        #: One mission transfer at a time on this link (:mod:`gcs.mission.transfer`).
        self.transfer_lock = asyncio.Lock()
        self._sink = _PacketSink()
        self._mav = mavlink2.MAVLink(self._sink, srcSystem=system_id, srcComponent=component_id)
        self._parser = _new_parser()
        self._state = LinkState.CLOSED
        self._heartbeat: VehicleHeartbeat | None = None
        self._listeners: list[Callable[[Any], None]] = []
        self._state_listeners: list[Callable[[LinkState, LinkState], None]] = []
        self._state_changed: asyncio.Event | None = None
        self._tasks: list[asyncio.Task[None]] = []
        self._udp: asyncio.DatagramTransport | None = None
        self._tcp_writer: asyncio.StreamWriter | None = None
        self._tcp_reader: asyncio.StreamReader | None = None
        self._peer: Any = None
        self._local: Any = None
        self._sent = 0
        self._received = 0
        self._bad = 0
        self._unsent = 0
        self._listener_errors = 0
        self._rx_s = math.nan
        self._rx_unix_s = math.nan

    # ------------------------------------------------------------------ info
    @property
    def state(self) -> LinkState:
        """Current :class:`LinkState`."""
        return self._state

    @property
    def is_up(self) -> bool:
        """``True`` while the state is ``UP``."""
        return self._state is LinkState.UP

    @property
    def heartbeat(self) -> VehicleHeartbeat | None:
        """The vehicle's last heartbeat, or ``None``."""
        return self._heartbeat

    @property
    def target_system(self) -> int | None:
        """Vehicle system id (given, or learnt from its heartbeat)."""
        return self._target_system

    @property
    def local_address(self) -> Any:
        """Local socket address once open (``(host, port)`` for IPv4)."""
        return self._local

    @property
    def stats(self) -> LinkStats:
        """Message counters."""
        return LinkStats(self._sent, self._received, self._bad, self._unsent, self._listener_errors)

    @property
    def tlog(self) -> TlogWriter | None:
        """The ``.tlog`` writer in use, if any."""
        return self._tlog

    def now(self) -> float:
        """Time on the link's clock (seconds)."""
        return self._clock()

    @property
    def last_rx_s(self) -> float:
        """Link-clock (monotonic) receive time of the message being delivered / last delivered (NaN before)."""
        return self._rx_s

    @property
    def last_rx_unix_s(self) -> float:
        """Wall receive time of that message: the stamp written to the ``.tlog`` (NaN before)."""
        return self._rx_unix_s

    # ------------------------------------------------------------- lifecycle
    async def open(self) -> None:
        """Open the transport and start the heartbeat and watchdog tasks.

        Raises
        ------
        OSError
            If the socket cannot be bound or the address does not resolve.
        LinkError
            If the link is already open.
        """
        if self._state is not LinkState.CLOSED:
            raise LinkError(f"{self.name}: already open")
        loop = asyncio.get_running_loop()
        if self._clock_arg is None:
            self._clock = loop.time
        self._state_changed = asyncio.Event()
        if self._tlog is None and self._tlog_arg is not None:
            self._tlog = TlogWriter(self._tlog_arg)  # type: ignore[arg-type]
        try:
            if self.url.scheme == "tcp":
                await self._tcp_connect()
                self._start_task(self._tcp_loop(), "tcp")
            else:
                await self._udp_open(loop)
        except BaseException:
            self._close_transport()
            self._close_own_tlog()
            raise
        self._set_state(LinkState.CONNECTING)
        self._start_task(self._heartbeat_loop(), "heartbeat")
        self._start_task(self._watchdog_loop(), "watchdog")

    def _start_task(self, coro: Coroutine[Any, Any, None], what: str) -> None:
        task = asyncio.create_task(coro, name=f"{self.name}-{what}")
        task.add_done_callback(self._task_done)
        self._tasks.append(task)

    def _task_done(self, task: asyncio.Task[None]) -> None:
        if not task.cancelled() and task.exception() is not None:
            _LOG.error("%s: task %s died", self.name, task.get_name(), exc_info=task.exception())

    async def close(self) -> None:
        """Stop the tasks, close the transport and the own ``.tlog`` (idempotent)."""
        tasks, self._tasks = self._tasks, []
        for task in tasks:
            task.cancel()
        for task in tasks:
            with contextlib.suppress(asyncio.CancelledError, Exception):
                await task
        self._close_transport()
        self._close_own_tlog()
        if self._tlog is not None:
            self._tlog.flush()
        self._set_state(LinkState.CLOSED)

    async def __aenter__(self) -> MavLink:
        await self.open()
        return self

    async def __aexit__(self, *exc: object) -> None:
        await self.close()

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
            wildcard = "::" if family == socket.AF_INET6 else "0.0.0.0"
            transport, _ = await loop.create_datagram_endpoint(
                lambda: _Datagram(self), local_addr=(wildcard, 0), family=family
            )
            self._peer = address
        self._udp = transport
        self._local = transport.get_extra_info("sockname")

    async def _tcp_connect(self) -> asyncio.StreamReader:
        reader, writer = await asyncio.open_connection(self.url.host, self.url.port)
        self._tcp_writer = writer
        self._local = writer.get_extra_info("sockname")
        self._peer = writer.get_extra_info("peername")
        self._parser = _new_parser()
        self._tcp_reader = reader
        return reader

    async def _tcp_loop(self) -> None:
        reader: asyncio.StreamReader | None = self._tcp_reader
        while True:
            if reader is None:
                try:
                    reader = await self._tcp_connect()
                except OSError as exc:
                    _LOG.debug("%s: reconnect failed: %s", self.name, exc)
                    await asyncio.sleep(_TCP_RECONNECT_S)
                    continue
            try:
                data = await reader.read(_TCP_READ_BYTES)
            except (OSError, asyncio.IncompleteReadError) as exc:
                _LOG.debug("%s: tcp read failed: %s", self.name, exc)
                data = b""
            if not data:
                self._drop_tcp()
                reader = None
                await asyncio.sleep(_TCP_RECONNECT_S)
                continue
            self._feed(data, stream=True)

    def _drop_tcp(self) -> None:
        writer, self._tcp_writer = self._tcp_writer, None
        if writer is not None:
            writer.close()

    def _close_transport(self) -> None:
        if self._udp is not None:
            self._udp.close()
            self._udp = None
        self._drop_tcp()

    def _close_own_tlog(self) -> None:
        if self._tlog is not None and not isinstance(self._tlog_arg, TlogWriter):
            self._tlog.close()
            self._tlog = None

    # ----------------------------------------------------------------- state
    def add_state_listener(self, callback: Callable[[LinkState, LinkState], None]) -> Callable[[], None]:
        """Call ``callback(old, new)`` on every state change; returns a remover."""
        self._state_listeners.append(callback)
        return lambda: self._remove(self._state_listeners, callback)

    def _set_state(self, new: LinkState) -> None:
        old = self._state
        if new is old:
            return
        self._state = new
        _LOG.info("%s: link %s -> %s", self.name, old.value, new.value)
        if self._state_changed is not None:
            self._state_changed.set()
            self._state_changed = asyncio.Event()
        for callback in list(self._state_listeners):
            try:
                callback(old, new)
            except Exception:
                self._listener_errors += 1
                _LOG.exception("%s: state listener failed", self.name)

    def refresh_state(self) -> LinkState:
        """Re-evaluate ``UP``/``LOST`` against the clock now (the watchdog does this every 0.1 s)."""
        hb = self._heartbeat
        if self._state is LinkState.UP and hb is not None and self._clock() - hb.received_s > self.lost_after_s:
            self._set_state(LinkState.LOST)
        return self._state

    async def wait_state(self, state: LinkState, timeout_s: float | None = None) -> bool:
        """Wait until the link is in ``state``; ``False`` on timeout."""
        loop = asyncio.get_running_loop()
        deadline = None if timeout_s is None else loop.time() + timeout_s
        while self._state is not state:
            event = self._state_changed
            if event is None:
                return False
            remaining = None if deadline is None else deadline - loop.time()
            if remaining is not None and remaining <= 0:
                return False
            try:
                await asyncio.wait_for(event.wait(), timeout=remaining)
            except TimeoutError:
                return self._state is state
        return True

    async def wait_heartbeat(self, timeout_s: float | None = None) -> VehicleHeartbeat:
        """Wait until the link is ``UP``; returns the vehicle's heartbeat.

        Raises
        ------
        LinkError
            If no vehicle heartbeat arrives within ``timeout_s``.
        """
        if not await self.wait_state(LinkState.UP, timeout_s) or self._heartbeat is None:
            raise LinkError(f"{self.name}: no vehicle heartbeat within {timeout_s} s")
        return self._heartbeat

    async def _watchdog_loop(self) -> None:
        while True:
            await asyncio.sleep(_WATCHDOG_PERIOD_S)
            self.refresh_state()

    async def _heartbeat_loop(self) -> None:
        msg_args = (mavlink2.MAV_TYPE_GCS, mavlink2.MAV_AUTOPILOT_INVALID, 0, 0, mavlink2.MAV_STATE_ACTIVE, 3)
        while True:
            self.send(mavlink2.MAVLink_heartbeat_message(*msg_args))
            await asyncio.sleep(self.heartbeat_period_s)

    # --------------------------------------------------------------- receive
    def _on_datagram(self, data: bytes, addr: Any) -> None:
        if self.url.scheme == "udpin":
            self._peer = addr
        self._feed(data, stream=False)

    def _feed(self, data: bytes, *, stream: bool) -> None:
        try:
            msgs = self._parser.parse_buffer(data) or []
        except Exception:
            self._bad += 1
            self._parser = _new_parser()
            return
        if not stream and self._parser.buf_len() > 0:
            self._bad += 1
            self._parser = _new_parser()  # truncated packet: never join it to the next datagram
        bad = False
        for msg in msgs:
            if msg.get_type() == "BAD_DATA":
                bad = True
                continue
            self._deliver(msg)
        if bad:
            self._bad += 1

    def _deliver(self, msg: Any) -> None:
        self._received += 1
        self._rx_s = self._clock()
        # the tlog's own wall clock (injectable in tests), so the stamp listeners see is the one on disk
        wall: Callable[[], float] = getattr(self._tlog, "_clock", time.time) if self._tlog is not None else time.time
        self._rx_unix_s = wall()
        if self._tlog is not None and not self._tlog.closed:
            try:
                self._tlog.write(msg.get_msgbuf(), timestamp_s=self._rx_unix_s)
            except (OSError, ValueError):
                _LOG.exception("%s: cannot write the tlog", self.name)
        if msg.get_type() == "HEARTBEAT":
            self._on_heartbeat(msg)
        for callback in list(self._listeners):
            try:
                callback(msg)
            except Exception:
                self._listener_errors += 1
                _LOG.exception("%s: listener failed on %s", self.name, msg.get_type())

    def _on_heartbeat(self, msg: Any) -> None:
        try:
            kind, autopilot = int(msg.type), int(msg.autopilot)
            system, component = int(msg.get_srcSystem()), int(msg.get_srcComponent())
        except (TypeError, ValueError, AttributeError):
            return
        if kind == mavlink2.MAV_TYPE_GCS or autopilot == mavlink2.MAV_AUTOPILOT_INVALID:
            return
        if component != self.target_component:
            return
        if self._target_system is None:
            self._target_system = system
        elif system != self._target_system:
            return
        self._heartbeat = VehicleHeartbeat(
            system_id=system,
            component_id=component,
            type=kind,
            autopilot=autopilot,
            base_mode=int(msg.base_mode),
            custom_mode=int(msg.custom_mode),
            system_status=int(msg.system_status),
            received_s=self._clock(),
        )
        self._set_state(LinkState.UP)

    # ----------------------------------------------------------- subscribers
    def add_listener(self, callback: Callable[[Any], None]) -> Callable[[], None]:
        """Call ``callback(msg)`` for every incoming message; returns a remover.

        Callbacks run synchronously in the receive path: keep them short.  An
        exception is logged and counted, never propagated.
        """
        self._listeners.append(callback)
        return lambda: self._remove(self._listeners, callback)

    def subscribe(self, maxsize: int = 0, types: Collection[str] | None = None) -> MessageSubscription:
        """Queue of incoming messages (optionally only of the given ``get_type()`` names)."""
        return MessageSubscription(self, maxsize, types)

    @staticmethod
    def _remove(listeners: list[Any], callback: Any) -> None:
        with contextlib.suppress(ValueError):
            listeners.remove(callback)

    async def wait_for(self, predicate: Callable[[Any], bool], timeout_s: float) -> Any:
        """First incoming message for which ``predicate`` is true; ``None`` after ``timeout_s``."""
        future: asyncio.Future[Any] = asyncio.get_running_loop().create_future()

        def check(msg: Any) -> None:
            if not future.done() and predicate(msg):
                future.set_result(msg)

        remove = self.add_listener(check)
        try:
            return await asyncio.wait_for(future, timeout=timeout_s)
        except TimeoutError:
            return None
        finally:
            remove()

    # ------------------------------------------------------------------ send
    def send(self, msg: Any) -> bool:
        """Pack and send one pymavlink message; ``False`` if there was nowhere to send it.

        Raises
        ------
        ValueError
            If the message cannot be packed (a field out of range).
        """
        try:
            self._mav.send(msg)
        except Exception as exc:
            self._sink.packets.clear()
            raise ValueError(f"{self.name}: cannot pack {msg.get_type()}: {exc}") from exc
        packets, self._sink.packets = self._sink.packets, []
        sent = False
        for packet in packets:
            sent = self._transmit(packet) or sent
        return sent

    def _transmit(self, packet: bytes) -> bool:
        try:
            if self._udp is not None and self._peer is not None:
                self._udp.sendto(packet, self._peer)
            elif self._tcp_writer is not None:
                self._tcp_writer.write(packet)
            else:
                self._unsent += 1
                return False
        except OSError as exc:
            _LOG.debug("%s: send failed: %s", self.name, exc)
            self._unsent += 1
            return False
        self._sent += 1
        if self._tlog is not None and not self._tlog.closed:
            try:
                self._tlog.write(packet)
            except (OSError, ValueError):
                _LOG.exception("%s: cannot write the tlog", self.name)
        return True

    # -------------------------------------------------------------- commands
    def _require_target(self) -> int:
        if self._target_system is None:
            raise LinkError(f"{self.name}: vehicle system id unknown (no heartbeat yet)")
        return self._target_system

    async def send_command_long(
        self,
        command: int,
        params: Sequence[float] = (),
        *,
        timeout_s: float = 1.0,
        retries: int = 3,
    ) -> CommandAck:
        """Send ``COMMAND_LONG`` until its ``COMMAND_ACK`` arrives.

        ``MAV_RESULT_IN_PROGRESS`` answers extend the wait without re-sending.

        Parameters
        ----------
        command : int
            ``MAV_CMD`` id.
        params : sequence of float
            ``param1..param7`` (missing ones are 0).
        timeout_s : float
            Wait per attempt.
        retries : int
            Re-sends after the first attempt (``confirmation`` counts them).

        Raises
        ------
        LinkError
            If the vehicle's system id is not known yet.
        ValueError
            If more than 7 params are given.
        """
        target = self._require_target()
        if len(params) > 7:
            raise ValueError(f"params: expected at most 7 values (param1..param7), got {len(params)}")
        values = [float(p) for p in params] + [0.0] * (7 - len(params))
        loop = asyncio.get_running_loop()
        acks: asyncio.Queue[int] = asyncio.Queue()

        def on_msg(msg: Any) -> None:
            if msg.get_type() != "COMMAND_ACK" or msg.get_srcSystem() != target:
                return
            if int(msg.command) != command or getattr(msg, "target_system", 0) not in (0, self.system_id):
                return
            acks.put_nowait(int(msg.result))

        remove = self.add_listener(on_msg)
        try:
            for attempt in range(retries + 1):
                self.send(
                    mavlink2.MAVLink_command_long_message(
                        target, self.target_component, command, min(attempt, 255), *values
                    )
                )
                deadline = loop.time() + timeout_s
                while True:
                    remaining = deadline - loop.time()
                    if remaining <= 0:
                        break
                    try:
                        result = await asyncio.wait_for(acks.get(), timeout=remaining)
                    except TimeoutError:
                        break
                    if result == _MAV_RESULT_IN_PROGRESS:
                        deadline = loop.time() + timeout_s
                        continue
                    return CommandAck(command, result, attempt + 1)
            return CommandAck(
                command, None, retries + 1, f"no COMMAND_ACK after {retries + 1} attempts of {timeout_s} s"
            )
        finally:
            remove()

    async def set_message_interval(
        self, message: str, rate_hz: float, *, timeout_s: float = 1.0, retries: int = 2
    ) -> CommandAck:
        """Ask for ``message`` (a pymavlink name, ``"GLOBAL_POSITION_INT"``) at ``rate_hz`` (vehicle time).

        ``rate_hz`` 0 restores the autopilot's default, < 0 stops the message.

        Raises
        ------
        ValueError
            If ``message`` is not a MAVLink message name or ``rate_hz`` is not finite.
        """
        msg_id = _message_id(message)
        if isinstance(rate_hz, bool) or not isinstance(rate_hz, int | float) or not math.isfinite(rate_hz):
            raise ValueError(f"rate_hz: expected a finite number of Hz, got {rate_hz!r}")
        interval_us = 0.0 if rate_hz == 0 else (-1.0 if rate_hz < 0 else 1e6 / float(rate_hz))
        return await self.send_command_long(
            mavlink2.MAV_CMD_SET_MESSAGE_INTERVAL, (float(msg_id), interval_us), timeout_s=timeout_s, retries=retries
        )

    def request_data_stream(self, stream_id: int, rate_hz: float) -> bool:
        """Send ``REQUEST_DATA_STREAM`` (deprecated but what older autopilots understand); no answer exists.

        Raises
        ------
        LinkError
            If the vehicle's system id is not known yet.
        """
        target = self._require_target()
        rate = int(min(max(round(rate_hz), 0), 65535))
        return self.send(mavlink2.MAVLink_request_data_stream_message(
            target, self.target_component, int(stream_id), rate, 1 if rate > 0 else 0))

    async def request_message_rates(
        self, rates_hz: Mapping[str, float], *, timeout_s: float = 1.0, retries: int = 2
    ) -> RateRequest:
        """Ask for every message of ``rates_hz`` (see the module docstring), one after the other.

        One at a time: a ``COMMAND_ACK`` names the command (511), not the message, so two
        requests in flight could not tell their answers apart.  Messages not accepted fall
        back to ``REQUEST_DATA_STREAM`` of their :data:`DATA_STREAM_OF` stream at the
        highest rate asked for in it.
        """
        names = list(rates_hz)
        acks = [await self.set_message_interval(n, rates_hz[n], timeout_s=timeout_s, retries=retries)
                for n in names]
        results = {n: a.result_name for n, a in zip(names, acks, strict=True)}
        streams: dict[int, float] = {}
        for n, ack in zip(names, acks, strict=True):
            stream = DATA_STREAM_OF.get(n)
            if not ack.accepted and stream is not None:
                streams[stream] = max(streams.get(stream, 0.0), float(rates_hz[n]))
        for stream, hz in streams.items():
            self.request_data_stream(stream, hz)
        return RateRequest(MappingProxyType(dict(rates_hz)), MappingProxyType(results), MappingProxyType(streams))

    async def set_mode(self, name: str, *, timeout_s: float = 1.0, retries: int = 3) -> CommandAck:
        """Switch to the ArduPlane mode ``name`` (``"AUTO"``, ``"GUIDED"``, ...) with ``MAV_CMD_DO_SET_MODE``.

        Raises
        ------
        ValueError
            If ``name`` is not an ArduPlane mode.
        """
        key = name.strip().upper() if isinstance(name, str) else ""
        if key not in ARDUPLANE_MODES:
            raise ValueError(f"mode: expected one of {', '.join(ARDUPLANE_MODES)}, got {name!r}")
        return await self.send_command_long(
            mavlink2.MAV_CMD_DO_SET_MODE,
            (mavlink2.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, ARDUPLANE_MODES[key]),
            timeout_s=timeout_s,
            retries=retries,
        )

    async def arm(self, *, force: bool = False, timeout_s: float = 1.0, retries: int = 3) -> CommandAck:
        """Arm (``MAV_CMD_COMPONENT_ARM_DISARM``; ``force`` skips the pre-arm checks)."""
        return await self.send_command_long(
            mavlink2.MAV_CMD_COMPONENT_ARM_DISARM,
            (1.0, _FORCE_ARM_MAGIC if force else 0.0),
            timeout_s=timeout_s,
            retries=retries,
        )

    async def disarm(self, *, force: bool = False, timeout_s: float = 1.0, retries: int = 3) -> CommandAck:
        """Disarm (``force`` also in the air)."""
        return await self.send_command_long(
            mavlink2.MAV_CMD_COMPONENT_ARM_DISARM,
            (0.0, _FORCE_DISARM_MAGIC if force else 0.0),
            timeout_s=timeout_s,
            retries=retries,
        )


def _message_id(name: str) -> int:
    key = name.strip().upper() if isinstance(name, str) else ""
    msg_id = getattr(mavlink2, f"MAVLINK_MSG_ID_{key}", None) if key else None
    if not isinstance(msg_id, int):
        raise ValueError(f"message: expected a MAVLink message name such as GLOBAL_POSITION_INT, got {name!r}")
    return msg_id


def _no_clock() -> float:
    raise LinkError("link clock used before open(): pass clock= or open the link first")
