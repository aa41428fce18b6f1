"""Atomic file writes: readers see the old file or the new one, never half of one.

The data goes to a temporary file in the destination's folder (same file
system, so the final rename is atomic), is flushed and ``fsync``-ed, and the
temporary file then replaces the destination with :func:`os.replace`.  The
folder is ``fsync``-ed afterwards where the platform allows it, so the rename
itself survives a power cut.  If anything fails the temporary file is removed
and the destination is left untouched.

The new file keeps the permission bits of the file it replaces; a new file
gets ``0o644``.

Examples
--------
>>> import tempfile, pathlib
>>> folder = pathlib.Path(tempfile.mkdtemp())
>>> atomic_write_text(folder / "a.txt", "hello\\n")
>>> (folder / "a.txt").read_text()
'hello\\n'
"""

from __future__ import annotations

import contextlib
import os
import stat
import tempfile
from pathlib import Path

__all__ = ["atomic_write_bytes", "atomic_write_text"]

_NEW_FILE_MODE = 0o644


def atomic_write_bytes(path: str | os.PathLike[str], data: bytes) -> None:
    """Write ``data`` to ``path`` atomically.

    Parameters
    ----------
    path : str or os.PathLike
        Destination file.  Its folder must exist.
    data : bytes
        The complete new content.

    Raises
    ------
    ValueError
        If ``path`` names an existing folder, or its parent folder is missing.
    OSError
        If writing, syncing or renaming fails (the destination is unchanged).
    """
    target = Path(path)
    if target.is_dir():
        raise ValueError(f"{target}: expected a file path, got an existing folder")
    folder = target.parent if str(target.parent) else Path(".")
    if not folder.is_dir():
        raise ValueError(f"{target}: the parent folder {folder} does not exist")
    try:
        mode = stat.S_IMODE(target.stat().st_mode)
    except FileNotFoundError:
        mode = _NEW_FILE_MODE

    fd, tmp_name = tempfile.mkstemp(prefix=f".{target.name}.", suffix=".tmp", dir=folder)
    try:
        with os.fdopen(fd, "wb") as handle:
            handle.write(data)
            handle.flush()
            os.fsync(handle.fileno())
        os.chmod(tmp_name, mode)
        os.replace(tmp_name, target)
    except BaseException:
        with contextlib.suppress(OSError):
            os.unlink(tmp_name)
        raise
    _fsync_folder(folder)


def atomic_write_text(path: str | os.PathLike[str], text: str, encoding: str = "utf-8") -> None:
    """Write ``text`` to ``path`` atomically (see :func:`atomic_write_bytes`).

    Newlines are written as given (no platform translation).
    """
    atomic_write_bytes(path, text.encode(encoding))


def _fsync_folder(folder: Path) -> None:
    """Flush the folder entry so the rename is durable (best effort, POSIX only)."""
    if not hasattr(os, "O_DIRECTORY"):
        return
    try:
        dir_fd = os.open(folder, os.O_RDONLY | os.O_DIRECTORY)
    except OSError:
        return
    try:
        with contextlib.suppress(OSError):
            os.fsync(dir_fd)
    finally:
        os.close(dir_fd)
