"""The ``--workers`` / ``--scheduler`` / ``--memory-limit`` flags of a study command, and their settings.

Examples
--------
>>> import argparse
>>> ap = argparse.ArgumentParser()
>>> add_study_arguments(ap)
>>> study_settings(ap.parse_args(["--workers", "0"]), "mc").workers
0
>>> study_settings(ap.parse_args(["--scheduler", "tcp://127.0.0.1:8786"]), "mc").scheduler
'tcp://127.0.0.1:8786'
"""

from __future__ import annotations

import argparse
import os
import re

from gcs.cli import argtypes
from gcs.study.runner import StudySettings

__all__ = ["add_study_arguments", "memory_limit", "scheduler_address", "study_settings"]

_MEMORY = re.compile(r"^\d+(\.\d+)?\s*(B|KB|MB|GB|TB|KiB|MiB|GiB|TiB)$")
_ADDRESS = re.compile(r"^(tcp|tls|inproc|ws|wss)://[^\s/]+(:\d{1,5})?$")


def memory_limit(text: str) -> str:
    """A Dask memory size such as ``4GiB`` or ``500MB``."""
    if not _MEMORY.match(text.strip()):
        raise argparse.ArgumentTypeError(f"expected a size like 4GiB or 500MB, got {text!r}")
    return text.strip()


def scheduler_address(text: str) -> str:
    """A ``dask.distributed`` scheduler address such as ``tcp://10.0.0.5:8786``."""
    if not _ADDRESS.match(text.strip()):
        raise argparse.ArgumentTypeError(f"expected an address like tcp://HOST:PORT, got {text!r}")
    return text.strip()


def add_study_arguments(parser: argparse.ArgumentParser) -> None:
    """Add the flags that say where a study's independent plans run."""
    g = parser.add_argument_group("where the plans run (Dask)")
    g.add_argument("--workers", type=argtypes.integer(minimum=0), default=os.cpu_count() or 1,
                   help="local Dask worker processes, one thread each (default: the CPU count; 0 = in this "
                        "process, no Dask)")
    g.add_argument("--scheduler", type=scheduler_address, default=None, metavar="tcp://HOST:PORT",
                   help="run on an existing dask.distributed cluster instead of local workers")
    g.add_argument("--memory-limit", type=memory_limit, default="4GiB",
                   help="memory limit per local worker (default 4GiB)")


def study_settings(args: argparse.Namespace, desc: str, progress: bool = True) -> StudySettings:
    """The :class:`StudySettings` the flags of :func:`add_study_arguments` ask for."""
    return StudySettings(workers=args.workers, scheduler=args.scheduler, memory_limit=args.memory_limit,
                         progress=progress, desc=desc)
