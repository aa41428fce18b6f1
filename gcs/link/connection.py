"""asyncio MAVLink 2 link to one vehicle: transport, heartbeats, link state, subscribers, ``.tlog``.

One :class:`MavLink` talks to one vehicle over ``udp:``, ``udpin:`` or
``tcp:HOST:PORT`` (:mod:`gcs.link.url`); the socket and the parser behind it are
:mod:`gcs.link.transport`.  Framing: the link's own pymavlink ``MAVLink`` (MAVLink 2, system 255,
component 190 by default), unsigned fixed-layout frames by :mod:`gcs.link.codec` (byte for byte
the same); no ``mavutil``.  Bad bytes are counted and dropped, never raised.

While open, the link sends a GCS ``HEARTBEAT`` every ``heartbeat_period_s``
(1 s) and tracks the vehicle's: the first autopilot heartbeat (not from a GCS,
autopilot not ``MAV_AUTOPILOT_INVALID``) fixes ``target_system`` unless one was
given (:mod:`gcs.link.heartbeat`).  The :class:`~gcs.link.state.LinkState` is
``CONNECTING`` until that heartbeat, then ``UP``; ``LOST`` once ``lost_after_s`` (3 s)
pass without one, ``UP`` again at the next.  Every message in and out is written to the ``.tlog`` when one is
given (:mod:`gcs.link.tlog`).

Only the vehicle is heard (:mod:`gcs.link.admission`); with ``signing``
(:mod:`gcs.link.signing`) frames out are signed and unsigned or wrongly signed frames in dropped.

Incoming messages reach subscribers: plain callbacks (:meth:`MavLink.add_listener`,
called synchronously from the receive path, as the transfer driver needs) and
asyncio queues (:meth:`MavLink.subscribe`, :mod:`gcs.link.subscription`).

Commands (``COMMAND_LONG`` with its ``COMMAND_ACK``, modes, arming, telemetry rates)
are the :class:`~gcs.link.commands.LinkCommands` methods every link has.

Receive stamps: every incoming message is stamped once, before the ``.tlog``
write and the listeners, with the link's monotonic clock
(:attr:`MavLink.last_rx_s`) and the wall clock the ``.tlog`` records
(:attr:`MavLink.last_rx_unix_s`, the very number written in front of the
packet), so a listener can pair vehicles on the GCS's own time and a
recomputation from the ``.tlog`` uses the same time base.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import math
import os
import time
from collections.abc import Callable, Collection, Coroutine
from dataclasses import dataclass
from typing import Any

from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from gcs.link.admission import Admission
from gcs.link.codec import encode
from gcs.link.commands import LinkCommands
from gcs.link.heartbeat import VehicleHeartbeat, gcs_heartbeat, vehicle_heartbeat
from gcs.link.params import check_link_numbers
from gcs.link.signing import SigningConfig, SigningParser
from gcs.link.state import LinkState, StateListener, StateTracker
from gcs.link.subscription import MessageSubscription
from gcs.link.tlog import TlogWriter
from gcs.link.transport import Transport, new_parser
from gcs.link.url import LinkUrl

__all__ = ["LinkError", "LinkStats", "MavLink"]

_LOG = logging.getLogger(__name__)

_WATCHDOG_PERIOD_S = 0.1


class LinkError(RuntimeError):
    """The link cannot do what was asked (not open, no vehicle heartbeat yet)."""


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
    foreign : int
        Frames dropped because another address or system id sent them.
    unsigned, bad_signature : int
        Frames dropped by signing: without a signature / with a wrong one (another key, a replay).
    """

    sent: int
    received: int
    bad_packets: int
    unsent: int
    listener_errors: int
    foreign: int = 0
    unsigned: int = 0
    bad_signature: int = 0


class _PacketSink:
    """File-like target of ``MAVLink.send``: keeps the last packed bytes."""

    def __init__(self) -> None:
        self.packets: list[bytes] = []

    def write(self, data: bytes) -> None:
        self.packets.append(bytes(data))


class MavLink(LinkCommands):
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
    signing : SigningConfig, optional
        Sign everything out and accept only signed frames in (:mod:`gcs.link.signing`).
    link_id : int, optional
        This link's signing link id (default: the config's next one).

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
        signing: SigningConfig | None = None,
        link_id: int | None = None,
    ) -> None:
        self.url = url if isinstance(url, LinkUrl) else LinkUrl.parse(url)
        self.name = name if name is not None else str(self.url)
        check_link_numbers(system_id, component_id, target_component, target_system, heartbeat_period_s,
                           lost_after_s)  # fmt: skip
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
        self._signing = signing
        self._signing_state = signing.new_state(link_id) if signing is not None else None
        if self._signing_state is not None:
            self._mav.signing = state = self._signing_state
            factory: Callable[[], Any] = lambda: SigningParser(state)  # noqa: E731
        else:
            factory = new_parser
        self._transport = Transport(self.url, self.name, self._receive, factory, fast_decode=signing is None)
        self._states = StateTracker(self.name)
        self._heartbeat: VehicleHeartbeat | None = None
        self._listeners: list[Callable[[Any], None]] = []
        self._tasks: list[asyncio.Task[None]] = []
        self._sent = 0
        self._received = 0
        self._unsent = 0
        self._listener_errors = 0
        self._admission = Admission()
        self._rx_s = math.nan
        self._rx_unix_s = math.nan

    # ------------------------------------------------------------------ info
    @property
    def state(self) -> LinkState:
        """Current :class:`~gcs.link.state.LinkState`."""
        return self._states.state

    @property
    def is_up(self) -> bool:
        """``True`` while the state is ``UP``."""
        return self._states.state is LinkState.UP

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
        return self._transport.local_address

    @property
    def stats(self) -> LinkStats:
        """Message counters."""
        errors = self._listener_errors + self._states.listener_errors
        adm = self._admission
        foreign = adm.foreign + self._transport.foreign_datagrams
        return LinkStats(self._sent, self._received, adm.bad, self._unsent, errors, foreign, adm.unsigned,
                         adm.bad_signature)  # fmt: skip

    @property
    def signed(self) -> bool:
        """``True`` when this link signs and checks signatures."""
        return self._signing_state is not None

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
        if self._states.state is not LinkState.CLOSED:
            raise LinkError(f"{self.name}: already open")
        loop = asyncio.get_running_loop()
        if self._clock_arg is None:
            self._clock = loop.time
        self._states.start()
        if self._tlog is None and self._tlog_arg is not None:
            self._tlog = TlogWriter(self._tlog_arg)  # type: ignore[arg-type]
        try:
            await self._transport.open(loop)
            if self.url.scheme == "tcp":
                self._start_task(self._transport.tcp_loop(), "tcp")
        except BaseException:
            self._transport.close()
            self._close_own_tlog()
            raise
        self._states.set(LinkState.CONNECTING)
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
        self._transport.close()
        self._close_own_tlog()
        self._note_signing(force=True)
        if self._tlog is not None:
            self._tlog.flush()
        self._states.set(LinkState.CLOSED)

    async def __aenter__(self) -> MavLink:
        await self.open()
        return self

    async def __aexit__(self, *exc: object) -> None:
        await self.close()

    def _close_own_tlog(self) -> None:
        if self._tlog is not None and not isinstance(self._tlog_arg, TlogWriter):
            self._tlog.close()
            self._tlog = None

    # ----------------------------------------------------------------- state
    def add_state_listener(self, callback: StateListener) -> Callable[[], None]:
        """Call ``callback(old, new)`` on every state change; returns a remover."""
        return self._states.add_listener(callback)

    def refresh_state(self) -> LinkState:
        """Re-evaluate ``UP``/``LOST`` against the clock now (the watchdog does this every 0.1 s)."""
        hb = self._heartbeat
        if self._states.state is LinkState.UP and hb is not None and self._clock() - hb.received_s > self.lost_after_s:
            self._states.set(LinkState.LOST)
        return self._states.state

    async def wait_state(self, state: LinkState, timeout_s: float | None = None) -> bool:
        """Wait until the link is in ``state``; ``False`` on timeout."""
        return await self._states.wait(state, timeout_s)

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
        while True:
            self.send(gcs_heartbeat())
            self._note_signing()
            await asyncio.sleep(self.heartbeat_period_s)

    def _note_signing(self, force: bool = False) -> None:
        if self._signing is not None and self._signing_state is not None:
            try:
                self._signing.note(self._signing_state, force=force)
            except OSError:
                _LOG.exception("%s: cannot persist the signing timestamp", self.name)

    # --------------------------------------------------------------- receive
    def _receive(self, msgs: list[Any], broken: int, sender: Any = None) -> None:
        """What one chunk of bytes parsed into (:class:`~gcs.link.transport.Transport` calls this).

        Filtered by :class:`~gcs.link.admission.Admission`; ``sender`` is a ``udpin`` datagram's
        address when it is not the adopted peer.
        """
        adm = self._admission
        for msg in adm.admit(msgs, broken, sender, self._target_system, self._adopts, self._transport.adopt_peer):
            if self._target_system is not None and msg.get_srcSystem() != self._target_system:
                adm.foreign += 1  # the heartbeat earlier in this chunk named another system
                continue
            self._deliver(msg)

    def _adopts(self, msg: Any) -> bool:
        if msg.get_type() != "HEARTBEAT" or (self._transport.peer is not None and self.is_up):
            return False
        return vehicle_heartbeat(msg, self._target_system, self.target_component, self._clock()) is not None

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
        heartbeat = vehicle_heartbeat(msg, self._target_system, self.target_component, self._clock())
        if heartbeat is None:
            return
        if self._target_system is None:
            self._target_system = heartbeat.system_id
        self._heartbeat = heartbeat
        self._states.set(LinkState.UP)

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
        return MessageSubscription(self.add_listener, maxsize, types)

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
            if (frame := encode(self._mav, msg)) is not None:  # None: pymavlink packs it (signing, arrays, ...)
                return self._transmit(frame)
            self._mav.send(msg)
        except Exception as exc:
            self._sink.packets.clear()
            raise ValueError(f"{self.name}: cannot pack {msg.get_type()}: {exc}") from exc
        packets, self._sink.packets = self._sink.packets, []
        return any([self._transmit(packet) for packet in packets])  # a list: every packet is sent

    def _transmit(self, packet: bytes) -> bool:
        if not self._transport.transmit(packet):
            self._unsent += 1
            return False
        self._sent += 1
        if self._tlog is not None and not self._tlog.closed:
            try:
                self._tlog.write(packet)
            except (OSError, ValueError):
                _LOG.exception("%s: cannot write the tlog", self.name)
        return True

    def _require_target(self) -> int:
        if self._target_system is None:
            raise LinkError(f"{self.name}: vehicle system id unknown (no heartbeat yet)")
        return self._target_system


def _no_clock() -> float:
    raise LinkError("link clock used before open(): pass clock= or open the link first")
