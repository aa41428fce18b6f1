"""The link's fast MAVLink 2 codec (:mod:`gcs.link.codec`) against pymavlink, byte for byte and field for field.

Every message class the codec handles is packed with random field values by
both (same source address, same sequence number) and the frames compared;
each frame is parsed by both and the resulting objects compared attribute for
attribute (header included).  Frames the codec must leave to pymavlink
(signed, MAVLink 1, unknown id, bad CRC, truncated, garbage) are shown to
stop it at the right byte.
"""

from __future__ import annotations

import math
import struct
from typing import Any

import numpy as np
import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from gcs.link import codec
from gcs.link.transport import new_parser

_HANDLED = sorted(codec._LAYOUTS)  # noqa: SLF001 - the table under test

_RANGES = {"uint8_t": (0, 255), "int8_t": (-128, 127), "uint16_t": (0, 65535), "int16_t": (-32768, 32767),
           "uint32_t": (0, 2**32 - 1), "int32_t": (-(2**31), 2**31 - 1), "uint64_t": (0, 2**64 - 1),
           "int64_t": (-(2**63), 2**63 - 1)}  # fmt: skip


def _random_fields(cls: Any, rng: np.random.Generator, zero_tail: bool) -> list[Any]:
    """Constructor arguments: random values of each field's type; with ``zero_tail`` the last wire fields 0."""
    by_name = dict(zip(cls.fieldnames, cls.fieldtypes, strict=True))
    values: dict[str, Any] = {}
    for name in cls.fieldnames:
        kind = by_name[name]
        if kind in ("float", "double"):
            value: Any = float(np.float32(rng.normal(0.0, 1e3))) if kind == "float" else float(rng.normal(0.0, 1e6))
        else:
            lo, hi = _RANGES[kind]
            value = int(rng.integers(lo, hi, endpoint=True, dtype=np.uint64 if lo == 0 and hi > 2**63 else np.int64))
        values[name] = value
    if zero_tail:  # trailing zero bytes on the wire: MAVLink 2 truncates them, the parser pads them back
        for name in cls.ordered_fieldnames[len(cls.ordered_fieldnames) // 2 :]:
            values[name] = 0.0 if by_name[name] in ("float", "double") else 0
    return [values[name] for name in cls.fieldnames]


def _same_attrs(a: Any, b: Any) -> None:
    va, vb = dict(vars(a)), dict(vars(b))
    ha, hb = va.pop("_header"), vb.pop("_header")
    assert vars(ha) == vars(hb)
    assert va.keys() == vb.keys()
    for key in va:
        x, y = va[key], vb[key]
        if isinstance(x, float) and math.isnan(x):
            assert isinstance(y, float) and math.isnan(y), key
        else:
            assert x == y and type(x) is type(y), (key, x, y)


@pytest.mark.parametrize("zero_tail", [False, True])
def test_packs_and_parses_every_handled_message_as_pymavlink_does(zero_tail: bool) -> None:
    rng = np.random.default_rng(16)
    ours = mavlink2.MAVLink(None, srcSystem=255, srcComponent=190)
    theirs = mavlink2.MAVLink(None, srcSystem=255, srcComponent=190)
    ours.seq = theirs.seq = 250  # wraps at 256 within the run
    assert len(_HANDLED) > 100 and mavlink2.MAVLINK_MSG_ID_MISSION_ITEM_INT in _HANDLED
    for msg_id in _HANDLED:
        cls = mavlink2.mavlink_map[msg_id]
        args = _random_fields(cls, rng, zero_tail)
        a, b = cls(*args), cls(*args)
        frame = codec.encode(ours, a)
        expected = b.pack(theirs)
        theirs.seq = (theirs.seq + 1) % 256
        assert frame == expected, cls.msgname
        assert ours.seq == theirs.seq
        _same_attrs(a, b)
        parsed, used = codec.decode_frames(frame)
        assert used == len(frame) and len(parsed) == 1
        _same_attrs(parsed[0], new_parser().parse_buffer(frame)[0])


def test_several_frames_in_one_datagram_parse_in_order() -> None:
    mav = mavlink2.MAVLink(None, srcSystem=1, srcComponent=1)
    msgs = [mavlink2.MAVLink_mission_request_int_message(255, 190, seq, 0) for seq in range(4)]
    data = b"".join(codec.encode(mav, m) or b"" for m in msgs)
    parsed, used = codec.decode_frames(data)
    assert used == len(data)
    assert [m.seq for m in parsed] == [0, 1, 2, 3]
    assert [m.get_seq() for m in parsed] == [0, 1, 2, 3]


def _item_frame(mav: Any) -> bytes:
    return bytes(mavlink2.MAVLink_mission_item_int_message(255, 190, 3, 6, 16, 0, 1, 0.0, 5.0, 0.0, 0.0,
                                                           -353632620, 1491652370, 100.0, 0).pack(mav))  # fmt: skip


def test_stops_where_pymavlink_must_take_over() -> None:
    mav = mavlink2.MAVLink(None, srcSystem=1, srcComponent=1)
    good = _item_frame(mav)
    bad_crc = bytearray(good)
    bad_crc[-1] ^= 0xFF
    signed = bytearray(good)
    signed[2] = mavlink2.MAVLINK_IFLAG_SIGNED
    unknown = bytearray(good)
    unknown[7:10] = (0xFE, 0xFF, 0x00)  # message id 65534: not in the dialect
    v1 = bytes(mavlink2.MAVLink_heartbeat_message(1, 3, 0, 0, 4, 3).pack(mav, force_mavlink1=True))
    for tail, name in ((bytes(bad_crc), "bad CRC"), (bytes(signed), "signed"), (bytes(unknown), "unknown id"),
                       (v1, "MAVLink 1"), (good[:-3], "truncated"), (b"\x00garbage", "garbage")):  # fmt: skip
        parsed, used = codec.decode_frames(good + tail)
        assert (used, len(parsed)) == (len(good), 1), name


def test_an_array_message_and_signing_are_left_to_pymavlink() -> None:
    mav = mavlink2.MAVLink(None, srcSystem=255, srcComponent=190)
    statustext = mavlink2.MAVLink_statustext_message(6, b"hello")
    assert codec.encode(mav, statustext) is None and mav.seq == 0
    assert not codec.supported(mavlink2.MAVLINK_MSG_ID_STATUSTEXT)
    mav.signing.sign_outgoing = True
    item = mavlink2.MAVLink_mission_request_int_message(1, 1, 0, 0)
    assert codec.encode(mav, item) is None and mav.seq == 0


def test_an_out_of_range_field_raises_as_pymavlink_does() -> None:
    mav = mavlink2.MAVLink(None, srcSystem=255, srcComponent=190)
    with pytest.raises(struct.error):
        codec.encode(mav, mavlink2.MAVLink_mission_request_int_message(1, 1, 70000, 0))
    with pytest.raises(struct.error):
        mavlink2.MAVLink_mission_request_int_message(1, 1, 70000, 0).pack(mav)


def test_a_longer_payload_than_the_dialect_knows_is_cut_as_pymavlink_cuts_it() -> None:
    """A newer sender's extension fields: pymavlink keeps the known prefix; so does the codec."""
    mav = mavlink2.MAVLink(None, srcSystem=1, srcComponent=1)
    cls = mavlink2.MAVLink_mission_ack_message
    payload = cls.unpacker.pack(255, 190, 0, 0) + b"\x07\x00\x00\x00\x09"  # + a 5-byte unknown extension
    header = struct.pack("<BBBBBBBHB", 0xFD, len(payload), 0, 0, 9, 1, 1, cls.id, 0)
    crc = mavlink2.x25crc(header[1:] + payload + bytes([cls.crc_extra])).crc
    frame = header + payload + struct.pack("<H", crc)
    parsed, used = codec.decode_frames(frame)
    assert used == len(frame)
    _same_attrs(parsed[0], new_parser().parse_buffer(frame)[0])
    del mav


def _chunks_of(*datagrams: bytes, stream: bool = False) -> list[tuple[list[str], int]]:
    """What a ``udp`` transport (or, with ``stream``, a TCP one) hands the link for each chunk."""
    from gcs.link.transport import Transport
    from gcs.link.url import LinkUrl

    chunks: list[tuple[list[str], int]] = []
    transport = Transport(LinkUrl.parse("udp:127.0.0.1:9"), "leader",
                          lambda msgs, broken, sender: chunks.append(([m.get_type() for m in msgs], broken)))  # fmt: skip
    for data in datagrams:
        transport._feed(data, stream=stream)  # noqa: SLF001 - the framing under test, no socket
    return chunks


def test_a_datagram_mixing_codec_and_pymavlink_frames_parses_in_order() -> None:
    mav = mavlink2.MAVLink(None, srcSystem=1, srcComponent=1)
    text = bytes(mavlink2.MAVLink_statustext_message(6, b"hello").pack(mav))  # an array message: pymavlink's
    item = _item_frame(mav)
    assert _chunks_of(item + text + item) == [(["MISSION_ITEM_INT", "STATUSTEXT", "MISSION_ITEM_INT"], 0)]


def test_a_truncated_tail_is_broken_and_never_joins_the_next_datagram() -> None:
    mav = mavlink2.MAVLink(None, srcSystem=1, srcComponent=1)
    item = _item_frame(mav)
    assert _chunks_of(item + item[:20], item) == [(["MISSION_ITEM_INT"], 1), (["MISSION_ITEM_INT"], 0)]


def test_a_frame_split_across_stream_reads_is_reassembled() -> None:
    mav = mavlink2.MAVLink(None, srcSystem=1, srcComponent=1)
    item = _item_frame(mav)
    data = item + item + item
    assert _chunks_of(data[:60], data[60:100], data[100:], stream=True) == [
        (["MISSION_ITEM_INT"], 0), (["MISSION_ITEM_INT"], 0), (["MISSION_ITEM_INT"], 0)]


def test_a_bad_crc_comes_out_as_pymavlinks_bad_data() -> None:
    mav = mavlink2.MAVLink(None, srcSystem=1, srcComponent=1)
    bad = bytearray(_item_frame(mav))
    bad[-1] ^= 0xFF
    assert _chunks_of(_item_frame(mav) + bytes(bad)) == [(["MISSION_ITEM_INT", "BAD_DATA"], 0)]
