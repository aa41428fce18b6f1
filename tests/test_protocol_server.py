"""MissionServer (vehicle role), alone and joined to the GCS client over a (lossy) fake link."""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink2
from test_protocol_link import GCS, VEHICLE, FakeLink, drop_first, make_items, sent, types, wire

from gcs.protocol import (
    MissionClient,
    MissionServer,
    MissionType,
    Result,
    ServerState,
    TransferConfig,
    mission_opaque_id,
)
from gcs.protocol.messages import item_to_message

CFG = TransferConfig()


def pair(server: MissionServer | None = None, **link: Any) -> tuple[MissionClient, MissionServer, FakeLink]:
    server = server if server is not None else MissionServer(system_id=VEHICLE[0], component_id=VEHICLE[1])
    client = MissionClient(
        target_system=VEHICLE[0], target_component=VEHICLE[1], own_system=GCS[0], own_component=GCS[1]
    )
    return client, server, FakeLink(gcs=client, vehicle=server, **link)


def run_op(client: MissionClient, link: FakeLink, op: Any, now: float = 0.0) -> float:
    link.send_to_vehicle(client.start(op, now))
    return link.run(now, done=lambda: op.done)


def from_gcs(msg: Any) -> Any:
    return wire(msg, GCS)


def count(n: int, mission_type: int = 0, src: tuple[int, int] = GCS) -> Any:
    return wire(mavlink2.MAVLink_mission_count_message(*VEHICLE, n, mission_type), src)


def test_server_upload_then_download_round_trip_over_the_link() -> None:
    client, server, link = pair()
    items = make_items(5)
    up = client.upload(items)
    run_op(client, link, up)
    assert up.result is Result.SUCCESS
    assert server.mission(MissionType.MISSION) == tuple(items)
    down = client.download()
    run_op(client, link, down, 10.0)
    assert down.result is Result.SUCCESS
    assert down.outcome is not None and down.outcome.items == tuple(items)
    assert server.state is ServerState.IDLE and server.next_deadline() is None


def test_fence_upload_and_download_round_trip() -> None:
    client, server, link = pair()
    fence = make_items(4, MissionType.FENCE)
    mission = make_items(3)
    run_op(client, link, client.upload(mission))
    up = client.upload(fence, mission_type=MissionType.FENCE)
    run_op(client, link, up, 5.0)
    down = client.download(mission_type=MissionType.FENCE)
    run_op(client, link, down, 10.0)
    assert up.result is Result.SUCCESS and down.result is Result.SUCCESS
    assert down.outcome.items == tuple(fence)  # type: ignore[union-attr]
    assert server.mission(MissionType.FENCE) == tuple(fence)
    assert server.mission(MissionType.MISSION) == tuple(mission)  # untouched


def test_server_requests_with_legacy_mission_request_when_configured() -> None:
    client, server, link = pair(MissionServer(use_legacy_request=True))
    up = client.upload(make_items(3))
    run_op(client, link, up)
    assert up.result is Result.SUCCESS
    assert ("vehicle->gcs", "MISSION_REQUEST") in link.log
    assert ("vehicle->gcs", "MISSION_REQUEST_INT") not in link.log
    assert ("gcs->vehicle", "MISSION_ITEM_INT") in link.log


def test_server_failed_upload_keeps_old_mission() -> None:
    old = make_items(3)
    server = MissionServer(missions={MissionType.MISSION: old})
    old_id = server.opaque_id()
    out = server.on_message(count(5), 0.0)
    assert types(out) == ["MISSION_REQUEST_INT"]
    new = make_items(5)
    server.on_message(from_gcs(item_to_message(new[0], *VEHICLE)), 0.1)
    server.on_message(from_gcs(item_to_message(new[1], *VEHICLE)), 0.2)
    assert server.mission() == tuple(old)  # nothing committed mid-upload
    sent: list[Any] = []
    while server.receiving:
        sent += server.on_timer(server.next_deadline())  # type: ignore[arg-type]
    assert types(sent) == ["MISSION_REQUEST_INT"] * CFG.retries + ["MISSION_ACK"]
    assert wire(sent[-1]).type == mavlink2.MAV_MISSION_OPERATION_CANCELLED
    assert server.mission() == tuple(old) and server.opaque_id() == old_id
    assert server.events == []


def test_server_cancelled_upload_keeps_old_mission() -> None:
    old = make_items(2)
    client, server, link = pair(MissionServer(missions={0: old}))
    up = client.upload(make_items(6))
    link.send_to_vehicle(client.start(up, 0.0))
    while [t for _d, t in link.log].count("MISSION_ITEM_INT") < 3:
        assert link.step(0.1)
    assert server.receiving
    link.send_to_vehicle(client.cancel(1.0))
    link.pump(1.0)
    assert up.result is Result.CANCELLED
    assert not server.receiving and server.mission() == tuple(old)


@pytest.mark.parametrize("seed", range(30))
def test_server_upload_with_20_percent_loss_converges(seed: int) -> None:
    """Every message type (ACKs too) loses 20%; repeating failed uploads converges, atomically."""
    rng = np.random.default_rng(seed)
    old = make_items(4)
    client, server, link = pair(MissionServer(missions={0: old}), rng=rng, loss=0.2)
    items = make_items(12)
    now, results = 0.0, []
    for _attempt in range(10):
        up = client.upload(items)
        now = run_op(client, link, up, now) + 1.0
        results.append(up.result)
        assert server.mission() in (tuple(old), tuple(items))  # never a mix
        if up.result is Result.SUCCESS:
            break
        # Let the vehicle side finish or give up before retrying.
        now = link.run(now, done=lambda: not server.receiving) + 1.0
    assert results[-1] is Result.SUCCESS
    assert server.mission() == tuple(items)
    assert set(results) <= {Result.SUCCESS, Result.TIMEOUT, Result.CANCELLED}


@pytest.mark.parametrize("seed", range(15))
def test_download_with_loss_duplicates_and_reordering_has_no_duplicates(seed: int) -> None:
    items = make_items(15)
    client, server, link = pair(
        MissionServer(missions={0: items}),
        rng=np.random.default_rng(1000 + seed),
        loss=0.2,
        duplicate=0.2,
        reorder=0.2,
    )
    now = 0.0
    for _attempt in range(10):
        down = client.download()
        now = run_op(client, link, down, now) + 1.0
        if down.result is Result.SUCCESS:
            break
    assert down.result is Result.SUCCESS
    assert down.outcome is not None and down.outcome.items == tuple(items)


def test_upload_with_duplicates_and_reordering_but_no_loss_succeeds_first_time() -> None:
    for seed in range(10):
        client, server, link = pair(rng=np.random.default_rng(seed), duplicate=0.3, reorder=0.3)
        items = make_items(10)
        up = client.upload(items)
        run_op(client, link, up)
        assert up.result is Result.SUCCESS, seed
        assert server.mission() == tuple(items)


def test_opaque_id_reaches_the_client_on_upload_and_download() -> None:
    client, server, link = pair(keep_objects=True)
    items = make_items(3)
    up = client.upload(items)
    run_op(client, link, up)
    down = client.download()
    run_op(client, link, down, 5.0)
    expected = mission_opaque_id(0, items)
    assert server.opaque_id() == expected != 0
    assert up.outcome is not None and up.outcome.opaque_id == expected
    assert down.outcome is not None and down.outcome.opaque_id == expected


def test_server_reports_new_mission_event_with_opaque_id() -> None:
    seen: list[Any] = []
    client, server, link = pair(MissionServer(on_change=seen.append))
    items = make_items(2)
    run_op(client, link, client.upload(items), 3.0)
    events = server.pop_events()
    assert len(events) == 1 and seen == events
    event = events[0]
    assert (event.mission_type, event.items, event.cleared, event.partner) == (0, tuple(items), False, GCS)
    assert event.opaque_id == server.opaque_id() and event.time_s >= 3.0
    assert server.pop_events() == []


def test_server_no_space_until_refuses_then_accepts() -> None:
    client, server, link = pair(MissionServer(no_space_until=5.0))
    first = client.upload(make_items(2))
    run_op(client, link, first, 1.0)
    assert first.result is Result.NO_SPACE
    second = client.upload(make_items(2))
    run_op(client, link, second, 5.0)
    assert second.result is Result.SUCCESS


def test_server_max_items_refuses_with_no_space() -> None:
    client, server, link = pair(MissionServer(max_items=3))
    up = client.upload(make_items(4))
    run_op(client, link, up)
    assert up.result is Result.NO_SPACE and server.mission() == ()


def test_server_denies_second_gcs_during_upload() -> None:
    server = MissionServer()
    server.on_message(count(3), 0.0)
    out = server.on_message(count(2, src=(250, 190)), 0.1)
    reply = wire(out[0])
    assert (reply.get_type(), reply.type, reply.target_system) == (
        "MISSION_ACK",
        mavlink2.MAV_MISSION_DENIED,
        250,
    )
    out = server.on_message(count(2, mission_type=MissionType.FENCE), 0.1)
    assert wire(out[0]).type == mavlink2.MAV_MISSION_DENIED
    assert server.receiving


def test_server_restarts_upload_on_count_from_the_same_gcs() -> None:
    server = MissionServer()
    items = make_items(3)
    server.on_message(count(3), 0.0)
    server.on_message(from_gcs(item_to_message(items[0], *VEHICLE)), 0.1)
    out = server.on_message(count(3), 0.2)
    assert wire(out[0]).seq == 0


def test_server_resends_ack_when_last_item_repeats() -> None:
    server = MissionServer()
    items = make_items(2)
    server.on_message(count(2), 0.0)
    server.on_message(from_gcs(item_to_message(items[0], *VEHICLE)), 0.1)
    final = server.on_message(from_gcs(item_to_message(items[1], *VEHICLE)), 0.2)
    again = server.on_message(from_gcs(item_to_message(items[1], *VEHICLE)), 0.3)
    assert types(final) == types(again) == ["MISSION_ACK"]
    assert wire(again[0]).type == mavlink2.MAV_MISSION_ACCEPTED
    assert len(server.events) == 1


def test_server_resends_the_same_ack_for_every_repeat_of_the_last_item_and_commits_once() -> None:
    server = MissionServer()
    items = make_items(2)
    server.on_message(count(2), 0.0)
    server.on_message(from_gcs(item_to_message(items[0], *VEHICLE)), 0.1)
    final = wire(server.on_message(from_gcs(item_to_message(items[1], *VEHICLE)), 0.2)[0])
    repeats = [wire(server.on_message(from_gcs(item_to_message(items[1], *VEHICLE)), 0.3 + k)[0]) for k in range(3)]
    assert [(a.type, a.mission_type, a.target_system) for a in repeats] == [(0, 0, GCS[0])] * 3
    assert server.pop_events()[0].opaque_id == server.opaque_id() and server.pop_events() == []
    assert server.mission() == tuple(items) and server.state is ServerState.IDLE
    assert getattr(final, "opaque_id", 0) == getattr(repeats[0], "opaque_id", 0)


def test_server_ignores_a_repeated_last_item_from_another_gcs_or_after_the_list_changed() -> None:
    server = MissionServer()
    items = make_items(2)
    server.on_message(count(2), 0.0)
    server.on_message(from_gcs(item_to_message(items[0], *VEHICLE)), 0.1)
    server.on_message(from_gcs(item_to_message(items[1], *VEHICLE)), 0.2)
    assert server.on_message(wire(item_to_message(items[1], *VEHICLE), (200, 1)), 0.3) == []
    server.on_message(wire(mavlink2.MAVLink_mission_clear_all_message(*VEHICLE, 0), GCS), 0.4)
    assert server.on_message(from_gcs(item_to_message(items[1], *VEHICLE)), 0.5) == []


def test_upload_finishes_after_one_round_trip_when_final_ack_is_lost() -> None:
    # Before: the GCS waited silently and gave up with TIMEOUT after (retries + 1) x timeout_s = 9 s.
    client, server, link = pair(drop=drop_first("vehicle->gcs", "MISSION_ACK", type=0))
    items = make_items(10)
    up = client.upload(items)
    end = run_op(client, link, up)
    assert up.result is Result.SUCCESS and up.progress == 1.0
    assert end == pytest.approx(CFG.timeout_s)  # one timeout, then one (zero-latency) round trip
    assert len(link.dropped) == 1
    assert sent(link, "gcs->vehicle", "MISSION_ITEM_INT") == len(items) + 1  # the last item once more
    assert sent(link, "vehicle->gcs", "MISSION_ACK") == 2  # the lost ACK and its repeat
    assert len(server.pop_events()) == 1 and server.mission() == tuple(items)
    assert up.outcome is not None and up.outcome.items == tuple(items)


def test_upload_whose_final_ack_is_always_lost_times_out_with_all_items_sent_and_the_mission_stored() -> None:
    client, server, link = pair(drop=drop_first("vehicle->gcs", "MISSION_ACK", times=1000, type=0))
    items = make_items(4)
    up = client.upload(items)
    end = run_op(client, link, up)
    assert up.result is Result.TIMEOUT and up.all_items_sent
    assert end == pytest.approx((CFG.retries + 1) * CFG.timeout_s)
    assert sent(link, "gcs->vehicle", "MISSION_ITEM_INT") == len(items) + CFG.retries
    assert sent(link, "vehicle->gcs", "MISSION_ACK") == 1 + CFG.retries
    assert len(server.pop_events()) == 1 and server.mission() == tuple(items)


def test_upload_recovers_a_lost_last_item_and_a_lost_final_ack_in_one_transfer() -> None:
    drops = [drop_first("gcs->vehicle", "MISSION_ITEM_INT", seq=4), drop_first("vehicle->gcs", "MISSION_ACK", type=0)]
    client, server, link = pair(drop=lambda d, m: any(f(d, m) for f in drops))
    items = make_items(5)
    up = client.upload(items)
    end = run_op(client, link, up)
    assert up.result is Result.SUCCESS and len(link.dropped) == 2
    # The vehicle re-requests the lost item after item_timeout_s; the lost ACK costs one timeout_s more.
    assert end == pytest.approx(CFG.item_timeout_s + CFG.timeout_s)
    assert server.mission() == tuple(items)


def test_server_answers_download_requests_including_legacy_ones() -> None:
    items = make_items(3)
    server = MissionServer(missions={0: items})
    out = server.on_message(from_gcs(mavlink2.MAVLink_mission_request_list_message(*VEHICLE, 0)), 0.0)
    reply = wire(out[0])
    assert (reply.get_type(), reply.count, reply.target_system, reply.target_component) == (
        "MISSION_COUNT",
        3,
        *GCS,
    )
    out = server.on_message(from_gcs(mavlink2.MAVLink_mission_request_int_message(*VEHICLE, 1, 0)), 0.1)
    assert types(out) == ["MISSION_ITEM_INT"] and wire(out[0]).x == items[1].x
    out = server.on_message(from_gcs(mavlink2.MAVLink_mission_request_message(*VEHICLE, 2, 0)), 0.2)
    assert types(out) == ["MISSION_ITEM"]
    assert wire(out[0]).x == pytest.approx(items[2].x / 1e7, abs=1e-5)
    out = server.on_message(from_gcs(mavlink2.MAVLink_mission_request_int_message(*VEHICLE, 3, 0)), 0.3)
    assert wire(out[0]).type == mavlink2.MAV_MISSION_INVALID_SEQUENCE


def test_server_clear_empties_list_reports_event_and_is_denied_during_upload() -> None:
    server = MissionServer(missions={0: make_items(3), 1: make_items(2, MissionType.FENCE)})
    clear_fence = from_gcs(mavlink2.MAVLink_mission_clear_all_message(*VEHICLE, 1))
    out = server.on_message(clear_fence, 0.0)
    assert wire(out[0]).type == mavlink2.MAV_MISSION_ACCEPTED
    assert server.mission(1) == () and len(server.mission(0)) == 3
    assert server.pop_events()[0].cleared
    server.on_message(count(2), 1.0)
    out = server.on_message(from_gcs(mavlink2.MAVLink_mission_clear_all_message(*VEHICLE, 0)), 1.1)
    assert wire(out[0]).type == mavlink2.MAV_MISSION_DENIED
    assert len(server.mission(0)) == 3


def test_clear_and_set_current_over_the_link() -> None:
    client, server, link = pair(MissionServer(missions={0: make_items(4)}))
    setc = client.set_current(2)
    run_op(client, link, setc)
    assert setc.result is Result.SUCCESS and server.current_seq == 2
    bad = client.set_current(9)
    run_op(client, link, bad, 1.0)
    assert bad.result is Result.TIMEOUT and server.current_seq == 2
    clear = client.clear()
    run_op(client, link, clear, 20.0)
    assert clear.result is Result.SUCCESS and server.mission() == ()


def test_server_set_current_emits_mission_current_with_total() -> None:
    server = MissionServer(missions={0: make_items(4)})
    out = server.on_message(from_gcs(mavlink2.MAVLink_mission_set_current_message(*VEHICLE, 3)), 0.0)
    msg = wire(out[0])
    assert (msg.get_type(), msg.seq, msg.total) == ("MISSION_CURRENT", 3, 4)
    assert server.set_current_seq(7) is False and server.current_seq == 3


def test_server_new_mission_takes_current_from_flagged_item_or_keeps_valid_current() -> None:
    client, server, link = pair()
    items = make_items(5)
    run_op(client, link, client.upload(items))
    assert server.current_seq == 0
    server.set_current_seq(4)
    unflagged = [it if it.seq else type(it)(**{**_fields(it), "current": 0}) for it in make_items(3)]
    run_op(client, link, client.upload(unflagged), 5.0)
    assert server.current_seq == 0  # 4 is out of range of the new 3-item list


def _fields(item: Any) -> dict[str, Any]:
    return {name: getattr(item, name) for name in item.__dataclass_fields__}


def test_server_unsupported_mission_type_is_refused() -> None:
    server = MissionServer(supported_types=(MissionType.MISSION,))
    out = server.on_message(count(2, mission_type=MissionType.RALLY), 0.0)
    assert wire(out[0]).type == mavlink2.MAV_MISSION_UNSUPPORTED
    out = server.on_message(from_gcs(mavlink2.MAVLink_mission_request_list_message(*VEHICLE, 2)), 0.0)
    assert wire(out[0]).type == mavlink2.MAV_MISSION_UNSUPPORTED


def test_server_ignores_messages_for_another_vehicle() -> None:
    server = MissionServer(system_id=1, component_id=1)
    other = from_gcs(mavlink2.MAVLink_mission_count_message(2, 1, 3, 0))
    assert server.on_message(other, 0.0) == []
    other_comp = from_gcs(mavlink2.MAVLink_mission_count_message(1, 5, 3, 0))
    assert server.on_message(other_comp, 0.0) == []
    assert not server.receiving


def test_server_empty_count_clears_and_acks() -> None:
    server = MissionServer(missions={0: make_items(2)})
    out = server.on_message(count(0), 0.0)
    assert wire(out[0]).type == mavlink2.MAV_MISSION_ACCEPTED
    assert server.mission() == () and server.pop_events()[0].cleared


def test_server_rejects_invalid_initial_mission() -> None:
    with pytest.raises(ValueError, match="seq"):
        MissionServer(missions={0: make_items(3)[1:]})
