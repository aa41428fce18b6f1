"""GCS-side mission upload, ported from MAVSDK's mavlink_mission_transfer_client_test."""

from __future__ import annotations

import math
from dataclasses import replace
from typing import Any

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink2
from test_protocol_link import GCS, VEHICLE, expire_timers, make_items, stamp, types, wire

from gcs.protocol import MissionType, MissionUpload, Result, TransferConfig, UploadState, item_from_message

CFG = TransferConfig()


def upload(n: int = 3, mission_type: int = MissionType.MISSION, **kwargs: Any) -> MissionUpload:
    return MissionUpload(
        make_items(n, mission_type),
        target_system=VEHICLE[0],
        target_component=VEHICLE[1],
        mission_type=mission_type,
        **kwargs,
    )


def request(seq: int, mission_type: int = 0, *, legacy: bool = False, src: tuple[int, int] = VEHICLE) -> Any:
    cls = mavlink2.MAVLink_mission_request_message if legacy else mavlink2.MAVLink_mission_request_int_message
    return wire(cls(GCS[0], GCS[1], seq, mission_type), src)


def ack(code: int, mission_type: int = 0, src: tuple[int, int] = VEHICLE) -> Any:
    return wire(mavlink2.MAVLink_mission_ack_message(GCS[0], GCS[1], code, mission_type), src)


def test_upload_sends_count_addressed_to_the_vehicle_with_mission_type() -> None:
    up = upload(2, MissionType.FENCE)
    out = up.start(0.0)
    assert types(out) == ["MISSION_COUNT"]
    count = wire(out[0], GCS)
    assert (count.target_system, count.target_component) == VEHICLE
    assert (count.count, count.mission_type) == (2, MissionType.FENCE)
    assert up.state is UploadState.SEND_COUNT
    assert up.next_deadline() == pytest.approx(CFG.timeout_s)


def test_upload_succeeds_with_all_items_and_ack() -> None:
    up = upload(3)
    up.start(0.0)
    sent = []
    for seq in range(3):
        out = up.on_message(request(seq), 0.1 * (seq + 1))
        assert types(out) == ["MISSION_ITEM_INT"]
        sent.append(item_from_message(wire(out[0], GCS)))
    assert up.state is UploadState.WAIT_ACK
    assert up.on_message(ack(mavlink2.MAV_MISSION_ACCEPTED), 0.5) == []
    assert up.done and up.result is Result.SUCCESS
    assert sent == list(up.items)
    assert up.progress == 1.0
    assert up.next_deadline() is None


def test_upload_resends_count_then_times_out_after_retries() -> None:
    up = upload(2)
    first = up.start(0.0)
    out, now = expire_timers(up)
    assert types(first + out) == ["MISSION_COUNT"] * (CFG.retries + 1)
    assert up.result is Result.TIMEOUT
    assert now == pytest.approx((CFG.retries + 1) * CFG.timeout_s)
    assert up.on_timer(now + 100.0) == []


def test_upload_timer_before_deadline_does_nothing() -> None:
    up = upload(2)
    up.start(0.0)
    assert up.on_timer(CFG.timeout_s - 1e-6) == []
    assert types(up.on_timer(CFG.timeout_s)) == ["MISSION_COUNT"]


def test_upload_resends_item_on_duplicate_request() -> None:
    up = upload(3)
    up.start(0.0)
    first = up.on_message(request(0), 0.1)
    again = up.on_message(request(0), 0.2)
    assert types(again) == ["MISSION_ITEM_INT"]
    assert wire(again[0], GCS).seq == 0
    assert item_from_message(wire(first[0], GCS)) == item_from_message(wire(again[0], GCS))
    assert not up.done


def test_upload_ignores_invalid_sequence_ack_to_a_duplicate_item_as_arduplane_keeps_receiving() -> None:
    # ArduPlane SITL: it re-requests item 1 while ours is in flight, we answer both, it stores the
    # first, answers the duplicate with MISSION_ACK(INVALID_SEQUENCE) and goes on requesting item 2
    up = upload(3)
    up.start(0.0)
    up.on_message(request(0), 0.1)
    up.on_message(request(1), 0.2)
    up.on_message(request(1), 0.3)
    assert up.on_message(ack(mavlink2.MAV_MISSION_INVALID_SEQUENCE), 0.4) == []
    assert not up.done
    assert types(up.on_message(request(2), 0.5)) == ["MISSION_ITEM_INT"]
    up.on_message(ack(mavlink2.MAV_MISSION_ACCEPTED), 0.6)
    assert up.result is Result.SUCCESS


def test_upload_resends_item_on_duplicate_request_then_gives_up() -> None:
    up = upload(3)
    up.start(0.0)
    up.on_message(request(0), 0.1)
    up.on_message(request(1), 0.2)
    for k in range(CFG.retries):
        assert types(up.on_message(request(1), 0.3 + 0.1 * k)) == ["MISSION_ITEM_INT"]
    assert up.on_message(request(1), 1.0) == []
    assert up.result is Result.TIMEOUT


def test_upload_follows_vehicle_going_back_to_an_earlier_item() -> None:
    up = upload(4)
    up.start(0.0)
    for seq in (0, 1, 2):
        up.on_message(request(seq), 0.1)
    back = up.on_message(request(1), 0.2)
    assert wire(back[0], GCS).seq == 1
    assert up.state is UploadState.SEND_ITEMS
    assert wire(up.on_message(request(2), 0.3)[0], GCS).seq == 2
    assert wire(up.on_message(request(3), 0.3)[0], GCS).seq == 3
    up.on_message(ack(0), 0.4)
    assert up.result is Result.SUCCESS


def test_upload_never_resends_items_but_the_last_on_timer_and_times_out_after_silence() -> None:
    up = upload(3)
    up.start(0.0)
    up.on_message(request(0), 0.0)
    timer_output, now = expire_timers(up)
    assert timer_output == []
    assert up.result is Result.TIMEOUT
    assert now == pytest.approx((CFG.retries + 1) * CFG.timeout_s)


def test_upload_resends_the_last_item_on_each_timeout_while_waiting_for_the_final_ack() -> None:
    up = upload(2)
    up.start(0.0)
    up.on_message(request(0), 0.0)
    assert not up.all_items_sent
    up.on_message(request(1), 0.0)
    assert up.state is UploadState.WAIT_ACK and up.all_items_sent
    out, now = expire_timers(up)
    assert types(out) == ["MISSION_ITEM_INT"] * CFG.retries
    assert [item_from_message(wire(m, GCS)) for m in out] == [up.items[1]] * CFG.retries
    assert up.result is Result.TIMEOUT and up.all_items_sent
    assert now == pytest.approx((CFG.retries + 1) * CFG.timeout_s)  # a silent vehicle costs what it did


def test_upload_finishes_one_timeout_after_the_last_item_when_the_resent_item_is_acked() -> None:
    up = upload(3)
    up.start(0.0)
    for seq in range(3):
        up.on_message(request(seq), 0.1)
    resent = up.on_timer(0.1 + CFG.timeout_s)
    assert [wire(m, GCS).seq for m in resent] == [2]
    assert up.on_message(ack(mavlink2.MAV_MISSION_ACCEPTED), 0.2 + CFG.timeout_s) == []
    assert up.result is Result.SUCCESS and up.progress == 1.0


@pytest.mark.parametrize("code", [mavlink2.MAV_MISSION_ERROR, mavlink2.MAV_MISSION_INVALID_SEQUENCE])
def test_upload_error_ack_answering_a_resent_last_item_means_the_final_ack_was_lost(code: int) -> None:
    # ArduPilot answers an item that comes when no upload runs with MAV_MISSION_ERROR.
    up = upload(2)
    up.start(0.0)
    up.on_message(request(0), 0.0)
    up.on_message(request(1), 0.0)
    assert types(up.on_timer(CFG.timeout_s)) == ["MISSION_ITEM_INT"]
    assert up.on_message(ack(code), CFG.timeout_s + 0.05) == []
    assert up.result is Result.TIMEOUT and up.all_items_sent
    assert "final MISSION_ACK lost" in up.outcome.detail  # type: ignore[union-attr]
    assert f"type {code}" in up.outcome.detail  # type: ignore[union-attr]


def test_upload_error_ack_to_the_last_item_is_a_failure_unless_it_answers_a_timer_resend() -> None:
    first = upload(2)
    first.start(0.0)
    first.on_message(request(0), 0.0)
    first.on_message(request(1), 0.0)
    first.on_message(ack(mavlink2.MAV_MISSION_ERROR), 0.1)  # answer to the item the vehicle asked for
    asked_again = upload(2)
    asked_again.start(0.0)
    asked_again.on_message(request(0), 0.0)
    asked_again.on_message(request(1), 0.0)
    asked_again.on_timer(CFG.timeout_s)
    asked_again.on_message(request(1), CFG.timeout_s + 0.1)  # still receiving: it wants the item
    asked_again.on_message(ack(mavlink2.MAV_MISSION_ERROR), CFG.timeout_s + 0.2)
    assert first.result is asked_again.result is Result.ERROR


def test_upload_request_resets_the_silence_timer() -> None:
    up = upload(3)
    up.start(0.0)
    up.on_message(request(0), 0.0)
    up.on_timer(CFG.timeout_s)
    up.on_message(request(1), 2.0)
    assert up.next_deadline() == pytest.approx(2.0 + CFG.timeout_s)


def test_upload_ack_arrives_too_early_is_protocol_error() -> None:
    up = upload(3)
    up.start(0.0)
    up.on_message(request(0), 0.1)
    up.on_message(ack(mavlink2.MAV_MISSION_ACCEPTED), 0.2)
    assert up.result is Result.PROTOCOL_ERROR
    assert "1 of 3" in up.outcome.detail  # type: ignore[union-attr]


def test_upload_ack_accepted_right_after_count_is_protocol_error() -> None:
    up = upload(2)
    up.start(0.0)
    up.on_message(ack(mavlink2.MAV_MISSION_ACCEPTED), 0.1)
    assert up.result is Result.PROTOCOL_ERROR


def test_upload_answers_legacy_mission_request_with_item_int() -> None:
    up = upload(2)
    up.start(0.0)
    out = up.on_message(request(0, legacy=True), 0.1)
    assert types(out) == ["MISSION_ITEM_INT"]
    out = up.on_message(request(1, legacy=True), 0.2)
    assert wire(out[0], GCS).seq == 1
    up.on_message(ack(0), 0.3)
    assert up.result is Result.SUCCESS


@pytest.mark.parametrize(
    ("code", "expected"),
    [
        (mavlink2.MAV_MISSION_NO_SPACE, Result.NO_SPACE),
        (mavlink2.MAV_MISSION_DENIED, Result.DENIED),
        (mavlink2.MAV_MISSION_UNSUPPORTED, Result.UNSUPPORTED),
        (mavlink2.MAV_MISSION_UNSUPPORTED_FRAME, Result.UNSUPPORTED_FRAME),
        (mavlink2.MAV_MISSION_INVALID_SEQUENCE, Result.INVALID_SEQUENCE),
        (mavlink2.MAV_MISSION_INVALID, Result.INVALID),
        (mavlink2.MAV_MISSION_INVALID_PARAM1, Result.INVALID_PARAM1),
        (mavlink2.MAV_MISSION_INVALID_PARAM5_X, Result.INVALID_PARAM5_X),
        (mavlink2.MAV_MISSION_INVALID_PARAM7, Result.INVALID_PARAM7),
        (mavlink2.MAV_MISSION_OPERATION_CANCELLED, Result.CANCELLED),
        (mavlink2.MAV_MISSION_ERROR, Result.ERROR),
    ],
)
def test_upload_maps_error_ack_to_result_at_any_time(code: int, expected: Result) -> None:
    early = upload(3)
    early.start(0.0)
    early.on_message(ack(code), 0.1)
    late = upload(3)
    late.start(0.0)
    late.on_message(request(0), 0.1)
    late.on_message(ack(code), 0.2)
    assert early.result is expected
    assert late.result is expected


def test_upload_maps_no_space_ack() -> None:
    up = upload(3)
    up.start(0.0)
    assert up.on_message(ack(mavlink2.MAV_MISSION_NO_SPACE), 0.1) == []
    assert up.result is Result.NO_SPACE
    assert up.next_deadline() is None


def test_upload_invalid_sequence_is_refused_before_sending() -> None:
    items = make_items(3)
    items[2] = replace(items[2], seq=5)
    up = MissionUpload(items, target_system=1, target_component=1)
    assert up.start(0.0) == []
    assert up.result is Result.INVALID_SEQUENCE
    assert "seq" in up.outcome.detail  # type: ignore[union-attr]


@pytest.mark.parametrize(
    ("index", "changes", "expected"),
    [
        (1, {"current": 1}, Result.CURRENT_INVALID),
        (1, {"mission_type": MissionType.FENCE}, Result.MISSION_TYPE_MISMATCH),
        (0, {"x": 91 * 10**7}, Result.INVALID_PARAM5_X),
        (0, {"y": -181 * 10**7}, Result.INVALID_PARAM6_Y),
        (2, {"param1": math.inf}, Result.INVALID_PARAM1),
        (2, {"param3": -math.inf}, Result.INVALID_PARAM3),
        (1, {"z": math.nan}, Result.INVALID_PARAM7),
        (1, {"frame": 300}, Result.UNSUPPORTED_FRAME),
        (1, {"command": -1}, Result.UNSUPPORTED),
        (1, {"autocontinue": 2}, Result.INVALID),
    ],
)
def test_upload_invalid_items_are_refused_before_sending(
    index: int, changes: dict[str, Any], expected: Result
) -> None:
    items = make_items(3)
    items[index] = replace(items[index], **changes)
    up = MissionUpload(items, target_system=1, target_component=1)
    assert up.start(0.0) == []
    assert up.result is expected
    assert up.progress == 0.0


def test_upload_allows_nan_params_meaning_default_and_large_local_coordinates() -> None:
    items = make_items(2)
    items[1] = replace(items[1], param4=math.nan, frame=mavlink2.MAV_FRAME_LOCAL_NED, x=2 * 10**9)
    up = MissionUpload(items, target_system=1, target_component=1)
    assert types(up.start(0.0)) == ["MISSION_COUNT"]


def test_upload_rejects_mission_type_of_transfer_that_is_unknown() -> None:
    up = MissionUpload([], target_system=1, target_component=1, mission_type=7)
    assert up.start(0.0) == []
    assert up.result is Result.MISSION_TYPE_MISMATCH


def test_upload_cancel_sends_operation_cancelled() -> None:
    up = upload(3)
    up.start(0.0)
    up.on_message(request(0), 0.1)
    out = up.cancel(0.2)
    assert types(out) == ["MISSION_ACK"]
    msg = wire(out[0], GCS)
    assert msg.type == mavlink2.MAV_MISSION_OPERATION_CANCELLED
    assert (msg.target_system, msg.target_component, msg.mission_type) == (*VEHICLE, 0)
    assert up.result is Result.CANCELLED
    assert up.cancel(0.3) == []
    assert up.on_message(request(1), 0.3) == []


def test_upload_cancel_before_start_sends_nothing() -> None:
    up = upload(3)
    assert up.cancel(0.0) == []
    assert up.result is Result.CANCELLED
    assert up.start(0.1) == []


def test_upload_ignores_messages_for_other_sysid_compid_and_mission_type() -> None:
    up = upload(2, own_system=GCS[0], own_component=GCS[1])
    up.start(0.0)
    foreign = [
        request(0, src=(2, 1)),
        request(0, src=(1, 2)),
        request(0, mission_type=MissionType.FENCE),
        ack(0, src=(7, 1)),
        ack(mavlink2.MAV_MISSION_DENIED, mission_type=MissionType.RALLY),
        wire(mavlink2.MAVLink_mission_request_int_message(254, GCS[1], 0, 0)),
        wire(mavlink2.MAVLink_mission_request_int_message(GCS[0], 12, 0, 0)),
        wire(mavlink2.MAVLink_heartbeat_message(1, 3, 0, 0, 4, 3)),
    ]
    for msg in foreign:
        assert up.on_message(msg, 0.1) == []
    assert up.state is UploadState.SEND_COUNT and not up.done
    broadcast = wire(mavlink2.MAVLink_mission_request_int_message(0, 0, 0, 0))
    assert types(up.on_message(broadcast, 0.2)) == ["MISSION_ITEM_INT"]


def test_upload_request_out_of_range_is_protocol_error_and_nacks() -> None:
    up = upload(2)
    up.start(0.0)
    out = up.on_message(request(2), 0.1)
    assert types(out) == ["MISSION_ACK"]
    assert wire(out[0], GCS).type == mavlink2.MAV_MISSION_INVALID_SEQUENCE
    assert up.result is Result.PROTOCOL_ERROR


def test_upload_stale_request_arriving_late_does_not_wedge_the_transfer() -> None:
    up = upload(5)
    up.start(0.0)
    for k, seq in enumerate((0, 1, 2, 3, 1, 4)):  # request 1 was duplicated and delivered late
        assert len(up.on_message(request(seq), 0.1 + 0.01 * k)) == 1
    up.on_message(ack(0), 0.2)
    assert up.result is Result.SUCCESS


def test_upload_follows_vehicle_restarting_at_zero_without_using_up_retries() -> None:
    up = upload(8)
    up.start(0.0)
    for seq in range(7):
        up.on_message(request(seq), 0.1)
    for seq in range(8):  # e.g. the vehicle got a duplicate MISSION_COUNT and restarted
        assert wire(up.on_message(request(seq), 0.2)[0], GCS).seq == seq
    up.on_message(ack(0), 0.3)
    assert up.result is Result.SUCCESS


def test_upload_request_skipping_ahead_is_ignored() -> None:
    up = upload(4)
    up.start(0.0)
    up.on_message(request(0), 0.1)
    assert up.on_message(request(3), 0.2) == []
    assert not up.done
    assert wire(up.on_message(request(1), 0.3)[0], GCS).seq == 1


def test_upload_progress_is_monotone_and_reaches_one() -> None:
    seen: list[float] = []
    up = upload(4, on_progress=seen.append)
    up.start(0.0)
    for seq in (0, 1, 1, 0, 1, 2, 3, 3):
        up.on_message(request(seq), 0.1)
    up.on_message(ack(0), 0.2)
    assert seen == sorted(seen) and len(set(seen)) == len(seen)
    assert seen[-1] == 1.0
    assert all(0.0 < p <= 1.0 for p in seen)
    assert seen[:-1] == pytest.approx([1 / 5, 2 / 5, 3 / 5, 4 / 5])


def test_upload_keeps_opaque_id_from_ack() -> None:
    up = upload(1)
    up.start(0.0)
    up.on_message(request(0), 0.1)
    final = mavlink2.MAVLink_mission_ack_message(GCS[0], GCS[1], 0, 0)
    final.opaque_id = 0xDEADBEEF  # newer dialects carry it on the wire
    up.on_message(stamp(final), 0.2)
    assert up.result is Result.SUCCESS
    assert up.outcome.opaque_id == 0xDEADBEEF  # type: ignore[union-attr]


def test_upload_without_opaque_id_reports_none() -> None:
    up = upload(1)
    up.start(0.0)
    up.on_message(request(0), 0.1)
    up.on_message(ack(0), 0.2)
    assert up.outcome is not None and up.outcome.opaque_id is None


def test_upload_of_empty_list_succeeds_on_ack() -> None:
    up = MissionUpload([], target_system=1, target_component=1)
    out = up.start(0.0)
    assert wire(out[0], GCS).count == 0
    assert up.on_message(request(0), 0.1) != []  # out of range: NACK + protocol error
    assert up.result is Result.PROTOCOL_ERROR
    up = MissionUpload([], target_system=1, target_component=1)
    up.start(0.0)
    up.on_message(ack(0), 0.1)
    assert up.result is Result.SUCCESS


def test_upload_with_custom_config_uses_its_timings() -> None:
    cfg = TransferConfig(timeout_s=0.5, item_timeout_s=0.1, retries=1)
    up = upload(2, config=cfg)
    up.start(10.0)
    assert up.next_deadline() == pytest.approx(10.5)
    assert types(up.on_timer(10.5)) == ["MISSION_COUNT"]
    assert up.on_timer(11.0) == []
    assert up.result is Result.TIMEOUT


def test_upload_rejects_bad_target_address() -> None:
    with pytest.raises(ValueError, match="target_system"):
        MissionUpload([], target_system=300, target_component=1)
