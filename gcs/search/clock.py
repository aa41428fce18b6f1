"""The one clock of the closed loop: the running asyncio loop's ``time()``.

On a normal event loop that is :func:`time.monotonic` (wall time, as before).  On
a loop with simulated time (lockstep tests) it is the simulated clock the vehicles
share, so every decision the run takes by time - event stamps, link-loss spans,
plan + upload cycle times, waits - follows the simulation, never the machine's
speed.  Outside a running loop (constructors, tests of pure parts) it falls back
to :func:`time.monotonic`.

>>> isinstance(loop_time(), float)
True
"""

from __future__ import annotations

import asyncio
import time


def loop_time() -> float:
    """Seconds on the running loop's clock (``time.monotonic()`` when no loop runs)."""
    try:
        return asyncio.get_running_loop().time()
    except RuntimeError:
        return time.monotonic()
