"""Fast MAVLink 2 framing for the link's hot path, byte for byte what pymavlink does.

pymavlink's own parser walks a datagram through a byte-level state machine
and builds each message through generic, table-driven code (~8 us per
``MISSION_ITEM_INT`` here; packing ~3 us): at 1200 messages per 3 x 200-item
upload + verify that was a third of the GCS's CPU (issue 16).  This module
packs and unpacks with one precomputed ``struct.Struct`` and the CRC extra
byte per message id and the C CRC pymavlink itself uses (``fastcrc``), and
produces the very objects pymavlink would: instances of the dialect's
``MAVLink_*_message`` classes with the same attributes (header, payload,
``msgbuf``, CRC), so every listener, the ``.tlog`` and the admission filter see
no difference.  ``tests/test_link_codec.py`` checks it against pymavlink for
every message it handles (random field values, trailing-zero truncation,
CRC, headers).

What it handles: **unsigned MAVLink 2 frames** of messages without arrays or
strings (the mission protocol's messages, heartbeats and most telemetry).
Everything else - MAVLink 1, signed frames, unknown ids, arrays, a bad CRC or
length, a truncated frame - is left to pymavlink from that byte on
(:func:`decode_frames` stops there; :func:`encode` returns ``None``), so
garbage and errors are reported exactly as before.  A link that signs never
uses it (the caller's choice: ``Transport(fast_decode=False)``).

Bounded: a datagram is walked once, each frame at most 280 bytes; the layout
table holds at most one entry per message id of the dialect.
"""

from __future__ import annotations

import struct
from operator import attrgetter
from typing import Any

from pymavlink.dialects.v20 import ardupilotmega as mavlink2

__all__ = ["decode_frames", "encode", "layout_of", "supported"]

_MAGIC_V2 = 0xFD
_HEADER = struct.Struct("<BBBBBBBHB")  # magic, len, incompat, compat, seq, sys, comp, id (low 16), id (high 8)
_HEADER_LEN = 10
_CRC = struct.Struct("<H")
_CRC_FN: Any = getattr(mavlink2, "mcrf4xx", None)  # pymavlink's C CRC-16/MCRF4XX (``fastcrc``), None without it
_HEADER_CLASS: Any = mavlink2.MAVLink_header
_ENABLED = _CRC_FN is not None and not getattr(mavlink2, "MAVLINK_IGNORE_CRC", 0)


class _Layout:
    """What one message id needs: class, struct, CRC extra, field names in wire order, constant attributes."""

    __slots__ = ("cls", "crc_extra", "getter", "msg_id", "names", "size", "template", "unpack")

    def __init__(self, cls: Any) -> None:
        self.cls = cls
        self.msg_id: int = cls.id
        self.unpack = cls.unpacker.unpack
        self.size: int = cls.unpacker.size
        self.crc_extra = bytes([cls.crc_extra])
        self.names: tuple[str, ...] = tuple(cls.ordered_fieldnames)
        getter = attrgetter(*self.names)
        self.getter = getter if len(self.names) > 1 else (lambda msg: (getter(msg),))
        # the attributes MAVLink_message.__init__ and the generated __init__ set, besides the fields
        self.template: dict[str, Any] = {
            "_fieldnames": cls.fieldnames,
            "_type": cls.msgname,
            "_signed": False,
            "_link_id": None,
            "_instances": None,
            "_instance_field": cls.instance_field,
            "_instance_offset": cls.instance_offset,
        }


def _eligible(cls: Any) -> bool:
    """Fixed layout only: no arrays, no strings, no multi-instance field (their ``__init__`` does more)."""
    lengths = list(cls.lengths)
    return (
        bool(lengths)
        and sum(lengths) == len(lengths)
        and not any(t.startswith("char") for t in cls.fieldtypes)
        and cls.instance_field is None
        and len(cls.ordered_fieldnames) == len(cls.fieldnames)
    )


_LAYOUTS: dict[int, _Layout] = {}
for _msg_id, _cls in mavlink2.mavlink_map.items():
    if _eligible(_cls):
        _LAYOUTS[_msg_id] = _Layout(_cls)
_BY_CLASS: dict[type, _Layout] = {layout.cls: layout for layout in _LAYOUTS.values()}


def supported(msg_id: int) -> bool:
    """``True`` when frames of ``msg_id`` are packed and parsed here (else by pymavlink)."""
    return _ENABLED and msg_id in _LAYOUTS


def layout_of(msg_id: int) -> _Layout | None:
    """The layout used for ``msg_id`` (tests), or ``None``."""
    return _LAYOUTS.get(msg_id)


def encode(mav: Any, msg: Any) -> bytes | None:
    """Pack ``msg`` as ``mav.send`` would (MAVLink 2, ``mav``'s source address and sequence number).

    Updates ``mav``'s sequence and counters and ``msg``'s header, payload,
    ``msgbuf`` and CRC exactly as pymavlink's ``MAVLink.send``; returns the
    frame.  ``None`` (nothing changed) when pymavlink must do it: signing on,
    a message this module does not handle, a send callback.

    Raises
    ------
    struct.error
        If a field does not fit its type (as pymavlink's own pack).
    """
    layout = _BY_CLASS.get(type(msg))
    if layout is None or not _ENABLED or mav.signing.sign_outgoing or mav.send_callback is not None:
        return None
    payload = layout.cls.unpacker.pack(*layout.getter(msg))
    stripped = payload.rstrip(b"\x00") or payload[:1]  # MAVLink 2 drops trailing zeros, keeps >= 1 byte
    seq = mav.seq
    msg_id = layout.msg_id
    header = _HEADER.pack(_MAGIC_V2, len(stripped), 0, 0, seq, mav.srcSystem, mav.srcComponent,
                          msg_id & 0xFFFF, msg_id >> 16)  # fmt: skip
    body = header + stripped
    crc = _CRC_FN(body[1:] + layout.crc_extra, 0xFFFF)
    frame: bytes = body + _CRC.pack(crc)
    head = _HEADER_CLASS.__new__(_HEADER_CLASS)
    head.__dict__.update(mlen=len(stripped), seq=seq, srcSystem=mav.srcSystem, srcComponent=mav.srcComponent,
                         msgId=msg_id, incompat_flags=0, compat_flags=0)  # fmt: skip
    msg._header = head
    msg._payload = stripped
    msg._msgbuf = bytearray(frame)
    msg._crc = crc
    mav.seq = (seq + 1) % 256
    mav.total_packets_sent += 1
    mav.total_bytes_sent += len(frame)
    return frame


def decode_frames(data: bytes) -> tuple[list[Any], int]:
    """Parse the complete, valid, unsigned MAVLink 2 frames of handled ids at the start of ``data``.

    Returns the messages (pymavlink objects, as its parser makes them) and
    the offset of the first byte not consumed: ``len(data)`` when all of it
    was, else where pymavlink must take over (another kind of frame, a bad
    CRC or length, a truncated frame, garbage).
    """
    out: list[Any] = []
    if not _ENABLED:
        return out, 0
    end = len(data)
    pos = 0
    layouts = _LAYOUTS
    while end - pos >= _HEADER_LEN + 2 and data[pos] == _MAGIC_V2 and data[pos + 2] == 0:
        mlen = data[pos + 1]
        stop = pos + _HEADER_LEN + mlen + 2
        if stop > end:
            break
        msg_id = data[pos + 7] | (data[pos + 8] << 8) | (data[pos + 9] << 16)
        layout = layouts.get(msg_id)
        if layout is None:
            break
        body_end = stop - 2
        crc = data[body_end] | (data[body_end + 1] << 8)
        if _CRC_FN(data[pos + 1 : body_end] + layout.crc_extra, 0xFFFF) != crc:
            break
        payload = data[pos + _HEADER_LEN : body_end]
        size = layout.size
        if mlen < size:
            payload = payload + bytes(size - mlen)
        elif mlen > size:
            payload = payload[:size]
        msgbuf = bytearray(data[pos:stop])
        msg = layout.cls.__new__(layout.cls)
        attrs = msg.__dict__
        head = _HEADER_CLASS.__new__(_HEADER_CLASS)
        head.__dict__.update(mlen=mlen, seq=data[pos + 4], srcSystem=data[pos + 5], srcComponent=data[pos + 6],
                             msgId=msg_id, incompat_flags=0, compat_flags=data[pos + 3])  # fmt: skip
        attrs["_header"] = head
        attrs["_payload"] = msgbuf[6:-2]  # pymavlink's slice (from byte 6, also for MAVLink 2)
        attrs["_msgbuf"] = msgbuf
        attrs["_crc"] = crc
        attrs.update(layout.template)
        attrs.update(zip(layout.names, layout.unpack(payload), strict=True))
        out.append(msg)
        pos = stop
    return out, pos
