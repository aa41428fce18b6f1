"""Whether a link is up: :class:`LinkState`, its transitions, change listeners and waiters.

``CLOSED`` until opened, ``CONNECTING`` until the vehicle's first heartbeat, ``UP`` while
heartbeats keep coming, ``LOST`` after ``lost_after_s`` of silence (the link,
:class:`gcs.link.connection.MavLink`, decides when; this module only keeps the value).
Every change is logged once, wakes the coroutines waiting in :meth:`StateTracker.wait`
and calls the listeners synchronously; a listener that raises is logged and counted,
never propagated, so a broken observer cannot stop the link.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
from collections.abc import Callable
from enum import Enum

__all__ = ["LinkState", "StateListener", "StateTracker"]

_LOG = logging.getLogger(__name__)


class LinkState(Enum):
    """State of a :class:`~gcs.link.connection.MavLink`."""

    CLOSED = "closed"  # not opened yet, or closed
    CONNECTING = "connecting"  # open, no vehicle heartbeat yet
    UP = "up"  # a vehicle heartbeat within the last lost_after_s
    LOST = "lost"  # no vehicle heartbeat for lost_after_s


#: Called as ``callback(old, new)`` on every change.
StateListener = Callable[[LinkState, LinkState], None]


class StateTracker:
    """The :class:`LinkState` of the link called ``name`` (see the module docstring)."""

    def __init__(self, name: str) -> None:
        self.name = name
        self.state = LinkState.CLOSED
        #: Exceptions raised by listeners so far.
        self.listener_errors = 0
        self._listeners: list[StateListener] = []
        self._changed: asyncio.Event | None = None

    def start(self) -> None:
        """Allow :meth:`wait` (called from the running loop when the link opens)."""
        self._changed = asyncio.Event()

    def add_listener(self, callback: StateListener) -> Callable[[], None]:
        """Call ``callback(old, new)`` on every state change; returns a remover."""
        self._listeners.append(callback)
        return lambda: self._remove(callback)

    def _remove(self, callback: StateListener) -> None:
        with contextlib.suppress(ValueError):
            self._listeners.remove(callback)

    def set(self, new: LinkState) -> None:
        """Move to ``new`` (nothing happens when already there)."""
        old = self.state
        if new is old:
            return
        self.state = new
        _LOG.info("%s: link %s -> %s", self.name, old.value, new.value)
        if self._changed is not None:
            self._changed.set()
            self._changed = asyncio.Event()
        for callback in list(self._listeners):
            try:
                callback(old, new)
            except Exception:
                self.listener_errors += 1
                _LOG.exception("%s: state listener failed", self.name)

    async def wait(self, state: LinkState, timeout_s: float | None = None) -> bool:
        """Wait until the state is ``state``; ``False`` on timeout (or before :meth:`start`)."""
        loop = asyncio.get_running_loop()
        deadline = None if timeout_s is None else loop.time() + timeout_s
        while self.state is not state:
            event = self._changed
            if event is None:
                return False
            remaining = None if deadline is None else deadline - loop.time()
            if remaining is not None and remaining <= 0:
                return False
            try:
                await asyncio.wait_for(event.wait(), timeout=remaining)
            except TimeoutError:
                return self.state is state
        return True
