"""One-line texts for the operating-system errors a user meets (a refused connection, a busy port).

Python's own texts (``[Errno 111] Connect call failed ('127.0.0.1', 5760)``) name neither the URL the
user typed nor what to do; these say ``cannot connect to tcp:127.0.0.1:5760: connection refused``.

Examples
--------
>>> import errno
>>> connect_error("tcp:127.0.0.1:5760", ConnectionRefusedError(errno.ECONNREFUSED, "Connect call failed"))
'cannot connect to tcp:127.0.0.1:5760: connection refused'
>>> bind_error("udp", "127.0.0.1", 14550, OSError(errno.EADDRINUSE, "x"))
'cannot listen on udp 127.0.0.1:14550: address already in use (another program has that port)'
"""

from __future__ import annotations

import errno
import os

__all__ = ["bind_error", "connect_error", "os_error_reason"]


def os_error_reason(exc: OSError) -> str:
    """The lower-case reason of ``exc`` (``connection refused``) without ``[Errno N]`` or addresses."""
    code = exc.errno
    if isinstance(code, int) and code > 0:
        try:
            return os.strerror(code).lower()
        except ValueError:
            pass
    text = exc.strerror if isinstance(exc.strerror, str) and exc.strerror else str(exc)
    return " ".join(text.split()).lower() or type(exc).__name__


def connect_error(url: object, exc: OSError) -> str:
    """``cannot connect to URL: REASON`` for a link that could not be opened."""
    if exc.errno == errno.EADDRINUSE:
        return f"cannot listen on {url}: address already in use (another program has that port)"
    return f"cannot connect to {url}: {os_error_reason(exc)}"


def bind_error(kind: str, host: str, port: int, exc: OSError) -> str:
    """``cannot listen on KIND HOST:PORT: REASON`` for a server socket that could not be bound."""
    hint = " (another program has that port)" if exc.errno == errno.EADDRINUSE else ""
    return f"cannot listen on {kind} {host}:{port}: {os_error_reason(exc)}{hint}"
