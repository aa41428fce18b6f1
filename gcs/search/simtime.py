"""An asyncio event loop on a simulated clock: the stub fleet and the GCS in lockstep (tests, ``--sim-time``).

Why: with the stub at a wall-clock speed-up, how far the vehicles fly while the GCS plans,
uploads or parses depends on the machine's speed, so an end-to-end search on a loaded
machine is a different search (a loss-free e2e failed at load 6).  ArduPilot's SITL answers
this with lockstep: the simulator only advances when its peer is ready.  Here every party
(:class:`~sitl_stub.server.SitlFleet`, each :class:`~gcs.link.connection.MavLink`, the
closed loop :class:`~gcs.search.runner.SearchRun`) already takes its time from the running
loop (``loop.time()``, :func:`gcs.search.clock.loop_time`), so giving the loop a virtual
``time()`` is enough: the same production code, real sockets, real pymavlink.

Rules (:class:`SimTimeLoop`)
----------------------------
1. ``time()`` is virtual: it starts at ``start_s`` and only moves in rule 3.
2. Ready callbacks and I/O first: each iteration polls the selector with a zero timeout.  UDP on
   127.0.0.1 is queued in the receiving socket inside ``sendto``, so a datagram sent in this
   loop is readable at the next poll; the loop never jumps over a packet in flight.
3. Nothing ready, no I/O: virtual time jumps to the next scheduled timer (``call_at``,
   ``asyncio.sleep``, timeouts), taking zero wall time.
4. While a :meth:`run_in_executor` future is pending (the planner's worker process, a thread,
   ``getaddrinfo``) time does not move: the loop waits on real I/O until the future is done (its
   completion wakes the loop through the self-pipe).  Planning therefore takes zero simulated
   time, and no result depends on how fast the CPU computes it.
5. With nothing scheduled and nothing pending the loop blocks on real I/O, as any loop does.
6. ``limit_s``: past this virtual time the loop raises :class:`SimTimeLimit` (hang guard: a
   coroutine polling in a loop can otherwise run virtual time on for ever).

Limits
------
- Every party must run in this loop (or be an executor future of it).  Another process or
  thread talking over a socket (ArduPlane SITL, a ``mts-gcs`` subprocess, the web panel's
  engine thread fed by HTTP) is not in lockstep: virtual time races ahead of it.
- Only datagrams that are readable at once count as "in flight" (rule 2): loopback UDP is;
  a real network, a serial port or latency added outside the loop is not.
- ``time.time()``, ``time.monotonic()`` and ``time.perf_counter()`` stay wall clocks.  The GCS
  uses them only for records (``.tlog`` stamps unless given :meth:`SimTimeLoop.unix_time`,
  ``planning_time_s``, ``wall_time_s``), never for a decision.
- Determinism also needs every random draw seeded (the stub's faults: per-vehicle numpy
  Generators from ``SitlOptions.seed``; the planner: ``RunOptions.seed``).

>>> async def main() -> tuple[float, float]:
...     loop = asyncio.get_running_loop()
...     t0 = loop.time()
...     await asyncio.sleep(3600.0)  # an hour of simulated time, no wall time
...     return t0, loop.time() - t0
>>> run(main())
(0.0, 3600.0)
"""

from __future__ import annotations

import asyncio
import selectors
import time
from collections.abc import Callable, Coroutine
from typing import Any, TypeVar

__all__ = ["SimTimeLimit", "SimTimeLoop", "is_sim_time", "new_loop", "run"]

T = TypeVar("T")


class SimTimeLimit(RuntimeError):
    """Virtual time passed the loop's ``limit_s`` (a hang guard, rule 6)."""


class _LockstepSelector(selectors.DefaultSelector):
    """The loop's selector: polls without waiting, then moves virtual time (rules 2-5)."""

    def __init__(self) -> None:
        super().__init__()
        self.clock: SimTimeLoop | None = None

    def select(self, timeout: float | None = None) -> list[tuple[selectors.SelectorKey, int]]:
        ready: list[tuple[selectors.SelectorKey, int]] = super().select(0)
        clock = self.clock
        if ready or clock is None or (timeout is not None and timeout <= 0.0):
            return ready
        if clock.pending_real_work or timeout is None:
            return super().select(None)  # rules 4 and 5: time stands still until something real happens
        clock._advance(timeout)  # rule 3
        return []


class SimTimeLoop(asyncio.SelectorEventLoop):
    """A selector event loop whose ``time()`` is simulated (rules in the module docstring).

    Parameters
    ----------
    start_s : float
        Virtual time at creation.
    limit_s : float or None
        Raise :class:`SimTimeLimit` once virtual time would pass this (``None``: no limit).
    unix_epoch_s : float or None
        UNIX time that virtual ``start_s`` stands for in :meth:`unix_time` (default: the wall
        clock at creation, so ``.tlog`` stamps look like a run that started now).
    """

    def __init__(self, start_s: float = 0.0, limit_s: float | None = None,
                 unix_epoch_s: float | None = None) -> None:
        selector = _LockstepSelector()
        super().__init__(selector)
        self._now_s = float(start_s)
        self._start_s = float(start_s)
        self._limit_s = limit_s
        self._unix_epoch_s = time.time() if unix_epoch_s is None else float(unix_epoch_s)
        self._pending = 0
        self.jumps = 0  # how many times virtual time jumped (rule 3)
        self.real_waits = 0  # executor futures started (rule 4)
        selector.clock = self

    def time(self) -> float:
        """Virtual seconds (rule 1)."""
        return self._now_s

    def unix_time(self) -> float:
        """UNIX seconds on the virtual clock: a ``.tlog`` clock that follows the simulation."""
        return self._unix_epoch_s + (self._now_s - self._start_s)

    @property
    def pending_real_work(self) -> int:
        """Executor futures not yet done (virtual time stands still while > 0)."""
        return self._pending

    def _advance(self, dt_s: float) -> None:
        target = self._now_s + dt_s
        if self._limit_s is not None and target > self._limit_s:
            raise SimTimeLimit(f"simulated time would pass its limit of {self._limit_s:g} s "
                               f"(next timer at {target:.3f} s)")
        self._now_s = target
        self.jumps += 1

    def run_in_executor(self, executor: Any, func: Callable[..., T], *args: Any) -> asyncio.Future[T]:  # type: ignore[override]
        """As the base loop's, and virtual time stands still until the future is done (rule 4)."""
        fut = super().run_in_executor(executor, func, *args)
        self._pending += 1
        self.real_waits += 1
        fut.add_done_callback(self._real_work_done)
        return fut

    def _real_work_done(self, _fut: asyncio.Future[Any]) -> None:
        self._pending -= 1


def new_loop(start_s: float = 0.0, limit_s: float | None = None) -> SimTimeLoop:
    """A fresh :class:`SimTimeLoop` (e.g. for ``asyncio.Runner(loop_factory=...)``)."""
    return SimTimeLoop(start_s=start_s, limit_s=limit_s)


def run(main: Coroutine[Any, Any, T], *, start_s: float = 0.0, limit_s: float | None = None) -> T:
    """``asyncio.run(main)`` on a :class:`SimTimeLoop`: the whole run in simulated time."""
    with asyncio.Runner(loop_factory=lambda: new_loop(start_s, limit_s)) as runner:
        return runner.run(main)


def is_sim_time(loop: asyncio.AbstractEventLoop | None = None) -> bool:
    """Whether ``loop`` (default: the running loop) runs on simulated time."""
    if loop is None:
        try:
            loop = asyncio.get_running_loop()
        except RuntimeError:
            return False
    return isinstance(loop, SimTimeLoop)
