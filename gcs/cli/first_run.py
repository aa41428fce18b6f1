"""The first run's wait, said aloud: numba compiles the planner kernels once (20-40 s), then caches them.

Without a word ``mts-gcs demo --headless`` looked hung for ~20 s on a fresh install.  The kernels
are compiled with ``cache=True``: numba writes ``*.nbi`` index files next to the source
(``planner/__pycache__``) or under ``NUMBA_CACHE_DIR``; when none for :data:`KERNEL_MODULE` is
there, this run compiles and :func:`announce_compile` prints one line before it starts.
"""

from __future__ import annotations

import os
import sys
from pathlib import Path
from typing import TextIO

__all__ = ["KERNEL_MODULE", "announce_compile", "kernels_cached"]

#: The module whose fused kernels take most of the compile time.
KERNEL_MODULE = "kernels"
_PLANNER_DIR = Path(__file__).resolve().parents[2] / "planner"


def kernels_cached(planner_dir: Path = _PLANNER_DIR) -> bool:
    """Whether numba's on-disk cache already holds the planner kernels (index files present)."""
    pattern = f"{KERNEL_MODULE}.*.nbi"
    root = os.environ.get("NUMBA_CACHE_DIR")
    if root:
        return any(Path(root).rglob(pattern))
    return any((planner_dir / "__pycache__").glob(pattern))


def announce_compile(stream: TextIO | None = None) -> bool:
    """Print ``compiling planner kernels (first run only)...`` when they are not cached; returns whether it did."""
    if kernels_cached():
        return False
    print("mts-gcs: compiling planner kernels (first run only, 20-40 s; cached afterwards)...",
          file=stream or sys.stderr, flush=True)
    return True
