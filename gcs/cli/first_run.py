"""The first run's wait, said aloud: numba compiles the planner kernels once (20-40 s), then caches them.

Without a word ``mts-gcs demo --headless`` looked hung for ~20 s on a fresh install.  The kernels
are compiled with ``cache=True``: numba writes ``*.nbi`` index files next to the source
(``planner/__pycache__``) or under ``NUMBA_CACHE_DIR``; when none for :data:`KERNEL_MODULE` is
there, this run compiles and :func:`announce_compile` prints one line before it starts;
:func:`compile_first` (``demo``, ``fly``) also compiles them before any vehicle flies.
"""

from __future__ import annotations

import os
import sys
from pathlib import Path
from typing import TextIO

__all__ = ["KERNEL_MODULE", "announce_compile", "compile_first", "kernels_cached"]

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


def compile_first(stream: TextIO | None = None) -> bool:
    """Before a closed-loop run: when the kernels are not cached, compile them now, in this process.

    On a first run the planner worker would otherwise compile for 20-40 s while the vehicles fly,
    taking a core from the GCS and the simulated fleet: the first ``mts-gcs demo --headless`` of a
    fresh install flew follower 2 ~1.6 km out of formation (p95 276 % of d_LF; 2.7 % once cached).
    Compiled here, before any vehicle starts, the worker then loads the kernels from numba's cache.
    Returns whether it compiled.
    """
    from gcs.study.warm import warm_planner_kernels

    out = stream or sys.stderr
    if not announce_compile(out):
        return False
    took_s = warm_planner_kernels()
    print(f"mts-gcs: planner kernels compiled in {took_s:.0f} s", file=out, flush=True)
    return True
