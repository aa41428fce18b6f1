"""Incoming messages as an asyncio queue: :class:`MessageSubscription`, the awaitable side of a link.

A link calls its listeners synchronously from the receive path (the mission transfer
driver needs that); code that would rather ``await`` the next message takes a
subscription, a bounded queue fed by one such listener.  A full queue drops the newest
message and counts it, so a slow reader never holds up the link or grows its memory.
"""

from __future__ import annotations

import asyncio
from collections.abc import Callable, Collection
from typing import Any

__all__ = ["MessageSubscription"]


class MessageSubscription:
    """An asyncio queue of incoming messages (see :meth:`gcs.link.connection.MavLink.subscribe`).

    When the queue is full the newest message is dropped and counted in
    :attr:`dropped`.  Use as a context manager, or call :meth:`close`.

    Parameters
    ----------
    add_listener : callable
        The link's ``add_listener``: registers a callback, returns its remover.
    maxsize : int
        Queue bound (0: unbounded).
    types : collection of str, optional
        Only messages of these ``get_type()`` names.
    """

    def __init__(
        self,
        add_listener: Callable[[Callable[[Any], None]], Callable[[], None]],
        maxsize: int,
        types: Collection[str] | None,
    ) -> None:
        self.queue: asyncio.Queue[Any] = asyncio.Queue(maxsize=maxsize)
        self._types = None if types is None else frozenset(types)
        self.dropped = 0
        self._remove = add_listener(self._put)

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
