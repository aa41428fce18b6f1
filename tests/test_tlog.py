"""``.tlog`` writing (gcs.link.tlog): pymavlink's own reader gets back the same messages in order."""

from __future__ import annotations

import os
import struct
from pathlib import Path
from typing import Any

import pytest

os.environ.setdefault("MAVLINK20", "1")
from pymavlink import mavutil  # noqa: E402
from pymavlink.dialects.v20 import ardupilotmega as mavlink2  # noqa: E402

from gcs.link.tlog import TlogWriter, read_tlog  # noqa: E402


def _packets() -> list[tuple[str, bytes]]:
    gcs = mavlink2.MAVLink(None, srcSystem=255, srcComponent=190)
    plane = mavlink2.MAVLink(None, srcSystem=1, srcComponent=1)
    msgs: list[tuple[Any, Any]] = [
        (gcs, mavlink2.MAVLink_heartbeat_message(6, 8, 0, 0, 4, 3)),
        (plane, mavlink2.MAVLink_heartbeat_message(1, 3, 65, 10, 4, 3)),
        (gcs, mavlink2.MAVLink_mission_count_message(1, 1, 2, 0)),
        (plane, mavlink2.MAVLink_mission_request_int_message(255, 190, 0, 0)),
        (gcs, mavlink2.MAVLink_mission_item_int_message(1, 1, 0, 6, 16, 0, 1, 0, 60, 0, 0, -353632620,
                                                         1491652370, 120.5, 0)),  # fmt: skip
        (plane, mavlink2.MAVLink_mission_ack_message(255, 190, 0, 0)),
    ]
    out = []
    for mav, msg in msgs:
        packet = msg.pack(mav)
        mav.seq = (mav.seq + 1) % 256
        out.append((msg.get_type(), packet))
    return out


def _mavutil_read(path: Path) -> list[Any]:
    mavutil.set_dialect("ardupilotmega")  # MAVLINK20 is set: the v2 dialect
    log = mavutil.mavlink_connection(str(path))
    try:
        msgs = []
        while (msg := log.recv_msg()) is not None:
            msgs.append(msg)
        return msgs
    finally:
        log.close()


def test_mavutil_reads_back_the_same_messages_in_order_with_their_timestamps(tmp_path: Path) -> None:
    packets = _packets()
    path = tmp_path / "flight.tlog"
    with TlogWriter(path) as log:
        for k, (_, packet) in enumerate(packets):
            log.write(packet, timestamp_s=1_700_000_000.0 + 0.25 * k)
        assert log.records == len(packets)
    msgs = _mavutil_read(path)
    assert [m.get_type() for m in msgs] == [kind for kind, _ in packets]
    assert [bytes(m.get_msgbuf()) for m in msgs] == [p for _, p in packets]
    assert [m._timestamp for m in msgs] == pytest.approx([1_700_000_000.0 + 0.25 * k for k in range(len(packets))])
    assert msgs[4].x == -353632620 and msgs[4].z == pytest.approx(120.5)


def test_each_record_is_an_8_byte_big_endian_microsecond_stamp_then_the_raw_packet(tmp_path: Path) -> None:
    _, packet = _packets()[0]
    path = tmp_path / "one.tlog"
    with TlogWriter(path) as log:
        log.write(packet, timestamp_s=1.5)
    data = path.read_bytes()
    assert data[:8] == struct.pack(">Q", 1_500_000)
    assert data[8:] == packet


def test_write_without_timestamp_uses_the_injected_wall_clock(tmp_path: Path) -> None:
    _, packet = _packets()[1]
    with TlogWriter(tmp_path / "clock.tlog", clock=lambda: 1234.000001) as log:
        log.write(packet)
    (record,) = list(read_tlog(tmp_path / "clock.tlog"))
    assert record.timestamp_s == pytest.approx(1234.000001)
    assert record.message.get_type() == "HEARTBEAT"


def test_flush_makes_records_visible_before_close(tmp_path: Path) -> None:
    path = tmp_path / "live.tlog"
    log = TlogWriter(path)
    try:
        for _, packet in _packets():
            log.write(packet, timestamp_s=10.0)
        log.flush()
        assert len(list(read_tlog(path))) == len(_packets())
    finally:
        log.close()
    log.close()  # idempotent
    assert log.closed


def test_missing_folders_are_created(tmp_path: Path) -> None:
    with TlogWriter(tmp_path / "a" / "b" / "x.tlog") as log:
        assert log.path.parent.is_dir()


@pytest.mark.parametrize(
    ("packet", "stamp", "field"),
    [(b"", 1.0, "packet"), (b"\xfd", float("nan"), "timestamp_s"), (b"\xfd", -1.0, "timestamp_s")],
)
def test_bad_writes_are_refused_naming_the_argument(tmp_path: Path, packet: bytes, stamp: float, field: str) -> None:
    with TlogWriter(tmp_path / "bad.tlog") as log, pytest.raises(ValueError, match=field):
        log.write(packet, timestamp_s=stamp)


def test_writing_after_close_is_refused(tmp_path: Path) -> None:
    log = TlogWriter(tmp_path / "closed.tlog")
    log.close()
    with pytest.raises(ValueError, match="closed"):
        log.write(_packets()[0][1], timestamp_s=1.0)


def test_reader_skips_a_truncated_tail_and_garbage_records(tmp_path: Path) -> None:
    packets = _packets()
    path = tmp_path / "damaged.tlog"
    with TlogWriter(path) as log:
        log.write(packets[0][1], timestamp_s=1.0)
        log.write(b"\xfd\x09garbage-not-a-packet", timestamp_s=2.0)
    with path.open("ab") as f:
        f.write(struct.pack(">Q", 3_000_000) + packets[1][1][:5])  # cut in the middle
    records = list(read_tlog(path))
    assert [r.message.get_type() for r in records] == ["HEARTBEAT"]
