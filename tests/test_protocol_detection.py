"""The detection report shared by the simulated vehicle (encoder) and the GCS (decoder)."""

from __future__ import annotations

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from gcs.protocol.detection import (
    DetectionDecoder,
    DetectionReport,
    decode_detections,
    detection_messages,
    parse_detection_text,
)


def _wire(msgs: list[object], system_id: int) -> list[object]:
    sender = mavlink2.MAVLink(None, srcSystem=system_id, srcComponent=1)
    return list(mavlink2.MAVLink(None).parse_buffer(b"".join(m.pack(sender) for m in msgs)))  # type: ignore[attr-defined]


def test_report_survives_the_wire_once_per_vehicle_and_stamp_despite_repeats() -> None:
    msgs = detection_messages(-3512.3, 880.04, -35.3612345, 149.1654321, 654321)
    received = _wire(msgs * 3, system_id=3)
    assert decode_detections(received) == [
        DetectionReport(3, 654321, pytest.approx(-35.3612345, abs=1e-7), pytest.approx(149.1654321, abs=1e-7),
                        -3512.3, 880.0)
    ]


def test_latitude_and_longitude_alone_make_a_report_without_the_text() -> None:
    _, lat, lon = detection_messages(1.0, 2.0, 10.0, 20.0, 5)
    decoder = DetectionDecoder()
    assert decoder.feed(lon) is None  # half a report is no report
    assert decoder.feed(lat) == DetectionReport(0, 5, 10.0, 20.0, None, None)
    assert decoder.feed(lat) is None and decoder.feed(lon) is None  # and it is reported once


def test_two_vehicles_reporting_at_the_same_stamp_are_two_reports() -> None:
    msgs = _wire(detection_messages(1.0, 2.0, 10.0, 20.0, 7), 1) + _wire(detection_messages(3.0, 4.0, 11.0, 21.0, 7), 2)
    assert [(r.system_id, r.lat_deg) for r in decode_detections(msgs)] == [(1, 10.0), (2, 11.0)]


def test_decoder_memory_stays_bounded_under_a_flood_of_distinct_stamps() -> None:
    decoder = DetectionDecoder(max_pending=8)
    for t in range(10_000):  # half reports that never complete, as a hostile or lossy sender might
        _, lat, lon = detection_messages(0.0, 0.0, 1.0, 2.0, t)
        decoder.feed(lat)
        if t % 2:
            decoder.feed(lon)
    assert len(decoder._pending) <= 8 and len(decoder._done) <= 8


def test_other_messages_and_texts_are_ignored() -> None:
    decoder = DetectionDecoder()
    other = [
        mavlink2.MAVLink_statustext_message(severity=6, text=b"Reached waypoint #3"),
        mavlink2.MAVLink_named_value_int_message(time_boot_ms=1, name=b"RSSI", value=3),
        mavlink2.MAVLink_heartbeat_message(1, 3, 0, 0, 0, 3),
    ]
    assert [decoder.feed(m) for m in other] == [None, None, None]
    assert parse_detection_text("MTS DETECT x=nan y=1 t=2") is None


def test_detection_text_fits_statustext_for_far_targets() -> None:
    text = detection_messages(-99999.9, 99999.9, 0.0, 0.0, 4_000_000_000)[0].text
    assert len(text) <= 50 and parse_detection_text(text) == (-99999.9, 99999.9, 4_000_000_000)


def test_decoder_refuses_a_zero_bound() -> None:
    with pytest.raises(ValueError, match="max_pending: expected >= 1, got 0"):
        DetectionDecoder(max_pending=0)
