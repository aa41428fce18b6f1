"""MAVLink telemetry logs (``.tlog``), as written by MAVProxy, QGroundControl and Mission Planner.

Format: a plain concatenation of records, each an 8-byte **big-endian**
unsigned integer of microseconds since the UNIX epoch followed by the raw
bytes of one MAVLink packet (v1 or v2, as on the wire).  There is no file
header.  ``pymavlink.mavutil.mavlink_connection("x.tlog")`` reads it back
(set ``MAVLINK20=1`` before importing ``mavutil`` so MAVLink 2 packets parse),
and so does :func:`read_tlog` here.

The writer is deliberately small and synchronous: records are buffered by the
file object and reach the disk on :meth:`TlogWriter.flush` /
:meth:`TlogWriter.close` (and when the buffer fills).

Examples
--------
>>> import os, tempfile
>>> from pymavlink.dialects.v20 import ardupilotmega as mavlink2
>>> mav = mavlink2.MAVLink(None, srcSystem=255, srcComponent=190)
>>> packet = mavlink2.MAVLink_heartbeat_message(6, 8, 0, 0, 4, 3).pack(mav)
>>> path = os.path.join(tempfile.mkdtemp(), "demo.tlog")
>>> with TlogWriter(path) as log:
...     log.write(packet, timestamp_s=1_700_000_000.25)
>>> [(r.timestamp_s, r.message.get_type()) for r in read_tlog(path)]
[(1700000000.25, 'HEARTBEAT')]
"""

from __future__ import annotations

import math
import os
import struct
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import IO, Any

from pymavlink.dialects.v20 import ardupilotmega as mavlink2

__all__ = ["TlogRecord", "TlogWriter", "read_tlog"]

_STAMP = struct.Struct(">Q")
_U64_MAX = 2**64 - 1


class TlogWriter:
    """Append-only writer of one ``.tlog`` file.

    Parameters
    ----------
    path : str or os.PathLike
        File to create (an existing file is replaced); missing parent folders
        are created.
    clock : callable, optional
        Wall clock in UNIX seconds used when :meth:`write` gets no timestamp
        (default :func:`time.time`).

    Raises
    ------
    OSError
        If the file cannot be created.
    """

    def __init__(self, path: str | os.PathLike[str], *, clock: Callable[[], float] = time.time) -> None:
        self._path = Path(path)
        self._path.parent.mkdir(parents=True, exist_ok=True)
        self._clock = clock
        self._file: IO[bytes] | None = open(self._path, "wb")  # noqa: SIM115 (closed in close())
        self._records = 0

    @property
    def path(self) -> Path:
        """The file being written."""
        return self._path

    @property
    def records(self) -> int:
        """Number of packets written so far."""
        return self._records

    @property
    def closed(self) -> bool:
        """``True`` after :meth:`close`."""
        return self._file is None

    def write(self, packet: bytes, timestamp_s: float | None = None) -> None:
        """Append one packet.

        Parameters
        ----------
        packet : bytes
            Raw bytes of exactly one MAVLink packet.
        timestamp_s : float, optional
            UNIX time in seconds; the clock's time when omitted.

        Raises
        ------
        ValueError
            If the writer is closed, ``packet`` is empty, or ``timestamp_s`` is
            not a finite non-negative number.
        """
        if self._file is None:
            raise ValueError(f"{self._path}: tlog writer is closed")
        if not packet:
            raise ValueError("packet: expected the bytes of one MAVLink packet, got nothing")
        stamp = self._clock() if timestamp_s is None else timestamp_s
        if isinstance(stamp, bool) or not isinstance(stamp, int | float) or not math.isfinite(stamp):
            raise ValueError(f"timestamp_s: expected finite UNIX seconds, got {stamp!r}")
        micros = round(stamp * 1e6)
        if not 0 <= micros <= _U64_MAX:
            raise ValueError(f"timestamp_s: expected UNIX seconds >= 0, got {stamp!r}")
        self._file.write(_STAMP.pack(micros))
        self._file.write(bytes(packet))
        self._records += 1

    def flush(self) -> None:
        """Push buffered records to the operating system."""
        if self._file is not None:
            self._file.flush()

    def close(self) -> None:
        """Flush and close the file (idempotent)."""
        if self._file is not None:
            try:
                self._file.flush()
            finally:
                self._file.close()
                self._file = None

    def __enter__(self) -> TlogWriter:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


@dataclass(frozen=True)
class TlogRecord:
    """One record read back by :func:`read_tlog`.

    Attributes
    ----------
    timestamp_s : float
        UNIX time of the record in seconds.
    message : Any
        The parsed pymavlink message.
    """

    timestamp_s: float
    message: Any


def read_tlog(path: str | os.PathLike[str]) -> Iterator[TlogRecord]:
    """Parse a ``.tlog`` written by :class:`TlogWriter` (or any GCS).

    Records whose packet does not parse (unknown message, bad CRC, truncated
    tail) are skipped; parsing never raises on bad content.

    Parameters
    ----------
    path : str or os.PathLike
        The file.

    Yields
    ------
    TlogRecord
        In file order.
    """
    data = Path(path).read_bytes()
    parser = mavlink2.MAVLink(None)
    parser.robust_parsing = True
    pos = 0
    while pos + _STAMP.size < len(data):
        (micros,) = _STAMP.unpack_from(data, pos)
        pos += _STAMP.size
        length = _packet_length(data, pos)
        if length is None or pos + length > len(data):
            return
        packet = data[pos : pos + length]
        pos += length
        try:
            msgs = parser.parse_buffer(packet) or []
        except Exception:
            msgs = []
        if parser.buf_len() > 0:
            parser = mavlink2.MAVLink(None)
            parser.robust_parsing = True
        for msg in msgs:
            if msg.get_type() != "BAD_DATA":
                yield TlogRecord(micros / 1e6, msg)


def _packet_length(data: bytes, pos: int) -> int | None:
    """Length of the MAVLink packet starting at ``data[pos]`` (``None`` if not a packet start)."""
    if pos + 2 > len(data):
        return None
    magic, payload = data[pos], data[pos + 1]
    if magic == mavlink2.PROTOCOL_MARKER_V1:
        return 6 + payload + 2
    if magic == mavlink2.PROTOCOL_MARKER_V2:
        if pos + 3 > len(data):
            return None
        signed = data[pos + 2] & mavlink2.MAVLINK_IFLAG_SIGNED
        return 10 + payload + 2 + (13 if signed else 0)
    return None
