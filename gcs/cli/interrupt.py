"""Ctrl-C for a closed-loop run: the first SIGINT ends the run, whatever the run was awaiting.

``asyncio.run`` turns SIGINT into one ``cancel()`` of the main task, and a single cancellation can
be lost: Python 3.11's ``asyncio.wait_for`` swallows it when the awaited operation completes at the
same moment (the full suite saw a ``demo --headless`` fly on to its detection after a Ctrl-C, once
in ~1500 tests).  :func:`run_interruptible` installs its own SIGINT handler on the running loop, and
on Ctrl-C cancels the run, then again every 0.2 s for as long as the run is neither done nor winding
down (``stopping()``: it has seen the cancellation and is telling the vehicles to loiter and writing
its record - that must not be cut short), then raises ``KeyboardInterrupt`` (the caller prints one
line and exits 130).

Examples
--------
>>> import asyncio
>>> async def search() -> str:
...     await asyncio.sleep(0)
...     return "found"
>>> asyncio.run(run_interruptible(search()))
'found'
"""

from __future__ import annotations

import asyncio
import signal
from collections.abc import Callable, Coroutine
from typing import Any, TypeVar

__all__ = ["RECANCEL_S", "run_interruptible"]

T = TypeVar("T")

RECANCEL_S = 0.2
"""How often a run that has not ended yet is cancelled again after Ctrl-C."""


async def run_interruptible(coro: Coroutine[Any, Any, T], stopping: Callable[[], bool] = lambda: False) -> T:
    """Await ``coro``; on SIGINT cancel it until it is done (or ``stopping()``) and raise ``KeyboardInterrupt``."""
    loop = asyncio.get_running_loop()
    task = asyncio.ensure_future(coro)
    interrupted = asyncio.Event()
    try:
        loop.add_signal_handler(signal.SIGINT, interrupted.set)
    except (NotImplementedError, RuntimeError, ValueError):  # not the main thread, or no signals here
        return await task
    waiter = asyncio.ensure_future(interrupted.wait())
    try:
        await asyncio.wait({task, waiter}, return_when=asyncio.FIRST_COMPLETED)
        if not interrupted.is_set():
            return task.result()
        task.cancel()
        while not task.done():
            await asyncio.wait({task}, timeout=RECANCEL_S)
            if not task.done() and not stopping():
                task.cancel()  # the cancellation was lost: the run is not winding down
        if not task.cancelled() and task.exception() is not None and not isinstance(
                task.exception(), asyncio.CancelledError | KeyboardInterrupt):
            raise task.exception()  # type: ignore[misc]
        raise KeyboardInterrupt
    finally:
        waiter.cancel()
        loop.remove_signal_handler(signal.SIGINT)
        if not task.done():
            task.cancel()
