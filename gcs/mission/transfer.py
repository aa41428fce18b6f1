"""asyncio driver of the sans-IO mission protocol over a :class:`~gcs.link.connection.MavLink`.

The driver is aioquic-``transmit``-style: every input of the operation (its
``start``, each incoming message, each timer expiry, a cancel) returns the
messages to send; the driver sends them at once and re-arms a single timer
(``loop.call_at``) from :meth:`~gcs.protocol.Operation.next_deadline`.
Incoming messages are fed synchronously from the link's receive path, so a
request is answered without a task switch.

One transfer runs at a time per link: :func:`run_operation` holds the link's
``transfer_lock`` (an ``asyncio.Lock``) for the whole operation, so a second
caller waits for the first to finish.

Cancelling the awaiting task (``asyncio.CancelledError``) calls
``op.cancel(now)``, sends what it returns (``MISSION_ACK(CANCELLED)`` for an
upload, so the vehicle keeps its previous mission) and re-raises.

Examples
--------
An operation that ends at ``start`` (an invalid item number) needs no vehicle:

>>> import asyncio
>>> from gcs.link.connection import MavLink
>>> async def demo() -> str:
...     async with MavLink("udpin:127.0.0.1:0", target_system=1) as link:
...         outcome = await set_current(link, 70000)
...         return outcome.result.value
>>> asyncio.run(demo())
'current_invalid'
"""

from __future__ import annotations

import asyncio
import math
import weakref
from collections.abc import Sequence
from dataclasses import replace
from typing import Any

from gcs.link.connection import LinkError, MavLink
from gcs.protocol import (
    MissionClient,
    MissionItemInt,
    MissionType,
    Operation,
    ProgressCallback,
    Result,
    TransferConfig,
    TransferOutcome,
)
from gcs.protocol.rtt import RttEstimator

__all__ = ["client_for", "clear", "download", "link_rtt", "run_operation", "set_current", "upload"]

_MAV_AUTOPILOT_ARDUPILOTMEGA = 3  # takes an unrequested item it waits for: upload push is safe
_LINK_RTT: weakref.WeakKeyDictionary[MavLink, RttEstimator] = weakref.WeakKeyDictionary()


def link_rtt(link: MavLink) -> RttEstimator:
    """The round-trip estimate of ``link`` (one per link, created on first use, kept across transfers).

    Every operation :func:`client_for` builds for the link shares it, so an
    upload starts with the estimate the previous download left.
    """
    rtt = _LINK_RTT.get(link)
    if rtt is None:
        rtt = _LINK_RTT[link] = RttEstimator()
    return rtt


def _with_link_rtt(link: MavLink, config: TransferConfig | None) -> TransferConfig:
    config = config if config is not None else TransferConfig()
    if config.rtt is None and config.adaptive_timers:
        heartbeat = link.heartbeat
        ardupilot = heartbeat is not None and heartbeat.autopilot == _MAV_AUTOPILOT_ARDUPILOTMEGA
        config = replace(config, rtt=link_rtt(link), upload_push=config.upload_push or ardupilot)
    return config


class _Driver:
    """Runs one started operation: feeds it input, sends its output, keeps its timer."""

    def __init__(self, link: MavLink, op: Operation, on_progress: ProgressCallback | None) -> None:
        self._link = link
        self._op = op
        self._on_progress = on_progress
        self._reported = op.progress
        self._loop = asyncio.get_running_loop()
        self._timer: asyncio.TimerHandle | None = None
        self._timer_at = math.inf  # loop time the pending timer fires at
        self.finished: asyncio.Future[None] = self._loop.create_future()
        self._remove = link.add_listener(self._on_message)

    def start(self) -> None:
        self._step(lambda now: self._op.start(now))

    def cancel(self) -> None:
        if not self._op.done:
            self._step(lambda now: self._op.cancel(now))

    def stop(self) -> None:
        self._remove()
        if self._timer is not None:
            self._timer.cancel()
            self._timer = None

    def _on_message(self, msg: Any) -> None:
        if not self._op.done:
            self._step(lambda now: self._op.on_message(msg, now))

    def _on_timer(self) -> None:
        self._timer = None
        self._timer_at = math.inf
        if not self._op.done:
            self._step(lambda now: self._op.on_timer(now))  # the machine ignores an early tick

    def _step(self, feed: Any) -> None:
        if self.finished.done():
            return
        try:
            for msg in feed(self._link.now()):
                self._link.send(msg)
            self._report_progress()
            self._rearm()
        except Exception as exc:  # a bug or an unpackable message: end the await, not the link
            self.stop()
            self.finished.set_exception(exc)

    def _report_progress(self) -> None:
        progress = self._op.progress
        if self._on_progress is not None and progress > self._reported:
            self._reported = progress
            self._on_progress(progress)

    def _rearm(self) -> None:
        """Keep one timer: moved only when the deadline comes earlier; a timer that fires before the
        (later) deadline just calls ``on_timer``, which does nothing early, and re-arms.  Cancelling and
        re-scheduling on every message churned the loop's timer heap (~20 % of the GCS CPU)."""
        if self._op.done:
            if self._timer is not None:
                self._timer.cancel()
                self._timer = None
            if not self.finished.done():
                self.finished.set_result(None)
            return
        deadline = self._op.next_deadline()
        if deadline is None or not math.isfinite(deadline):
            return  # a pending timer may fire once more; on_timer ignores it
        at = self._loop.time() + max(0.0, deadline - self._link.now())
        if self._timer is not None and self._timer_at <= at + 1e-6:
            return
        if self._timer is not None:
            self._timer.cancel()
        self._timer_at = at
        self._timer = self._loop.call_at(at, self._on_timer)


async def run_operation(
    link: MavLink,
    op: Operation,
    timeout_s: float | None = None,
    *,
    on_progress: ProgressCallback | None = None,
) -> TransferOutcome:
    """Run one mission operation over ``link`` until it finishes.

    Parameters
    ----------
    link : MavLink
        An open link.
    op : Operation
        A not yet started :class:`~gcs.protocol.MissionUpload`,
        :class:`~gcs.protocol.MissionDownload`, ... bound to the vehicle's
        address.  Its own ``on_progress`` callback (given at construction)
        is called by the machine itself.
    timeout_s : float, optional
        Overall limit in seconds (the protocol has its own retry timeouts).
        When it expires the operation is cancelled on the wire and the
        outcome is :attr:`~gcs.protocol.Result.TIMEOUT`.
    on_progress : callable, optional
        Called with the progress in [0, 1] each time it grows.

    Returns
    -------
    TransferOutcome
        ``op.outcome``.

    Raises
    ------
    ValueError
        If ``op`` was already started or ``timeout_s`` is not > 0.
    asyncio.CancelledError
        Re-raised after ``op.cancel(now)`` was sent.
    """
    if op.started:
        raise ValueError("op: expected an operation that has not been started")
    if timeout_s is not None and not (math.isfinite(timeout_s) and timeout_s > 0):
        raise ValueError(f"timeout_s: expected None or a number of seconds > 0, got {timeout_s!r}")
    async with link.transfer_lock:
        driver = _Driver(link, op, on_progress)
        try:
            driver.start()
            if timeout_s is None:
                await asyncio.shield(driver.finished)
            else:
                try:
                    await asyncio.wait_for(asyncio.shield(driver.finished), timeout=timeout_s)
                except TimeoutError:
                    driver.cancel()
                    outcome = op.outcome
                    return TransferOutcome(
                        result=Result.TIMEOUT,
                        mission_type=op.mission_type,
                        items=outcome.items if outcome is not None else (),
                        detail=f"no result within {timeout_s:g} s (operation cancelled)",
                    )
        except asyncio.CancelledError:
            driver.cancel()
            raise
        finally:
            driver.stop()
            if not driver.finished.done():
                driver.finished.cancel()
    outcome = op.outcome
    assert outcome is not None
    return outcome


def client_for(link: MavLink, config: TransferConfig | None = None) -> MissionClient:
    """:class:`~gcs.protocol.MissionClient` addressed to the link's vehicle.

    Its operations use the link's :func:`link_rtt` estimate for their timers
    unless ``config.adaptive_timers`` is ``False`` (spec timers) or
    ``config.rtt`` names another estimator; with the estimate, an ArduPilot
    vehicle (heartbeat autopilot 3) also gets ``upload_push``.

    Raises
    ------
    LinkError
        If the vehicle's system id is not known yet (no heartbeat).
    """
    if link.target_system is None:
        raise LinkError(f"{link.name}: vehicle system id unknown (no heartbeat yet)")
    return MissionClient(
        target_system=link.target_system,
        target_component=link.target_component,
        config=_with_link_rtt(link, config),
        own_system=link.system_id,
        own_component=link.component_id,
    )


async def upload(
    link: MavLink,
    items: Sequence[MissionItemInt],
    *,
    mission_type: int = MissionType.MISSION,
    config: TransferConfig | None = None,
    on_progress: ProgressCallback | None = None,
    timeout_s: float | None = None,
) -> TransferOutcome:
    """Upload ``items`` (one attempt; see :mod:`gcs.mission.fleet_upload` for retries and verification)."""
    op = client_for(link, config).upload(items, mission_type=mission_type)
    return await run_operation(link, op, timeout_s, on_progress=on_progress)


async def download(
    link: MavLink,
    *,
    mission_type: int = MissionType.MISSION,
    config: TransferConfig | None = None,
    on_progress: ProgressCallback | None = None,
    timeout_s: float | None = None,
) -> TransferOutcome:
    """Download the vehicle's ``mission_type`` list (items in ``outcome.items``)."""
    op = client_for(link, config).download(mission_type=mission_type)
    return await run_operation(link, op, timeout_s, on_progress=on_progress)


async def clear(
    link: MavLink,
    *,
    mission_type: int = MissionType.MISSION,
    config: TransferConfig | None = None,
    timeout_s: float | None = None,
) -> TransferOutcome:
    """Clear the vehicle's ``mission_type`` list."""
    op = client_for(link, config).clear(mission_type=mission_type)
    return await run_operation(link, op, timeout_s)


async def set_current(
    link: MavLink, seq: int, *, config: TransferConfig | None = None, timeout_s: float | None = None
) -> TransferOutcome:
    """Make MISSION item ``seq`` the current one."""
    op = client_for(link, config).set_current(seq)
    return await run_operation(link, op, timeout_s)
