"""Pipelined download (window of MISSION_REQUEST_INT) and the upload's duplicate-request budget, fake clock."""

from __future__ import annotations

from typing import Any

import numpy as np
from pymavlink.dialects.v20 import ardupilotmega as mavlink2
from test_protocol_link import GCS, VEHICLE, FakeLink, make_items, types, wire

from gcs.protocol import MissionDownload, MissionItemInt, MissionServer, MissionUpload, Result, TransferConfig
from gcs.protocol.messages import item_to_message
from gcs.protocol.rtt import RttEstimator


def download(window: int = 5, **cfg: Any) -> MissionDownload:
    config = TransferConfig(download_window=window, **cfg)
    return MissionDownload(target_system=VEHICLE[0], target_component=VEHICLE[1], config=config)


def count(n: int) -> Any:
    return wire(mavlink2.MAVLink_mission_count_message(GCS[0], GCS[1], n, 0))


def item(it: MissionItemInt) -> Any:
    return wire(item_to_message(it, GCS[0], GCS[1]))


def seqs(msgs: list[Any]) -> list[int]:
    assert set(types(msgs)) <= {"MISSION_REQUEST_INT"}
    return [wire(m, GCS).seq for m in msgs]


def test_download_opens_a_window_and_refills_one_request_per_answer() -> None:
    items = make_items(8)
    down = download(window=3)
    down.start(0.0)
    assert seqs(down.on_message(count(8), 0.1)) == [0, 1, 2]
    assert seqs(down.on_message(item(items[0]), 0.2)) == [3]
    assert seqs(down.on_message(item(items[1]), 0.2)) == [4]
    assert down.outstanding == (2, 3, 4)
    for k in range(2, 7):
        out = down.on_message(item(items[k]), 0.3)
        assert seqs(out) == ([k + 3] if k + 3 < 8 else [])
    out = down.on_message(item(items[7]), 0.4)
    assert types(out) == ["MISSION_ACK"] and down.result is Result.SUCCESS
    assert down.outcome is not None and list(down.outcome.items) == items


def test_download_re_requests_a_gap_at_once_when_a_later_answer_overtakes_it() -> None:
    items = make_items(6)
    down = download(window=3)
    down.start(0.0)
    down.on_message(count(6), 0.1)  # requests 0, 1, 2
    # The answer to 0 was lost; the answer to 1 arrives: 0 is re-requested now, not on its timer.
    out = down.on_message(item(items[1]), 0.12)
    assert seqs(out) == [0, 3]
    assert down.gap_requests == 1 and down.items == ()  # 1 is held aside, not delivered out of order
    # A second later answer does not re-request 0 again (its re-request is newer than request 2).
    assert seqs(down.on_message(item(items[2]), 0.13)) == [4]
    assert seqs(down.on_message(item(items[0]), 0.14)) == [5]
    assert down.items == tuple(items[:3])
    for k in (3, 4, 5):
        down.on_message(item(items[k]), 0.15)
    assert down.result is Result.SUCCESS and down.outcome is not None and list(down.outcome.items) == items


def test_download_ignores_duplicate_and_unrequested_items() -> None:
    items = make_items(4)
    down = download(window=2)
    down.start(0.0)
    down.on_message(count(4), 0.1)
    down.on_message(item(items[0]), 0.2)
    assert down.on_message(item(items[0]), 0.2) == []  # duplicate
    assert down.on_message(item(items[3]), 0.2) == []  # never requested
    assert down.outstanding == (1, 2) and down.items == (items[0],)
    for k in (1, 2, 3):
        down.on_message(item(items[k]), 0.3)
    assert down.result is Result.SUCCESS and down.outcome is not None and list(down.outcome.items) == items


def test_download_re_sends_each_expired_request_and_names_the_item_it_gives_up_on() -> None:
    down = download(window=2, retries=2)
    down.start(0.0)
    down.on_message(count(5), 0.0)
    down.on_message(item(make_items(5)[0]), 0.1)  # 2 requested at 0.1, 1 at 0.0
    out = down.on_timer(0.25)
    assert seqs(out) == [1]  # only the expired one
    out = down.on_timer(0.35)
    assert seqs(out) == [2]
    while not down.done:
        deadline = down.next_deadline()
        assert deadline is not None
        down.on_timer(deadline)
    assert down.result is Result.TIMEOUT
    assert down.outcome is not None and "MISSION_REQUEST_INT(1) after 2 resends" in down.outcome.detail


def test_pipelined_download_from_the_server_over_a_lossy_reordering_link_gets_every_item_in_order() -> None:
    items = make_items(120)
    for seed in range(5):
        server = MissionServer(missions={0: items})
        rtt = RttEstimator()
        down = MissionDownload(target_system=VEHICLE[0], target_component=VEHICLE[1],
                               config=TransferConfig(rtt=rtt, retries=10))  # fmt: skip
        link = FakeLink(down, server, rng=np.random.default_rng(seed), loss=0.2, duplicate=0.1, reorder=0.1)
        now = 0.0
        link.send_to_vehicle(down.start(now))
        while not down.done and now < 60.0:
            now += 0.001  # 1 ms per message each way
            if not link.step(now):
                deadline = down.next_deadline()
                assert deadline is not None
                now = max(now, deadline)
                link.send_to_vehicle(down.on_timer(now))
        assert down.result is Result.SUCCESS, down.outcome
        assert down.outcome is not None and list(down.outcome.items) == items


# ------------------------------------------------------------ upload duplicate budget


def request(seq: int) -> Any:
    return wire(mavlink2.MAVLink_mission_request_int_message(GCS[0], GCS[1], seq, 0))


def test_upload_burst_of_identical_requests_does_not_use_up_the_item_budget() -> None:
    up = MissionUpload(make_items(3), target_system=VEHICLE[0], target_component=VEHICLE[1])
    up.start(0.0)
    up.on_message(request(0), 0.1)
    assert len(up.on_message(request(1), 0.2)) == 1
    for _ in range(8):  # e.g. a link duplicating the vehicle's request: our answer is still in flight
        assert up.on_message(request(1), 0.2005) == []
    assert not up.done
    assert len(up.on_message(request(2), 0.3)) == 1
    up.on_message(wire(mavlink2.MAVLink_mission_ack_message(GCS[0], GCS[1], 0, 0)), 0.4)
    assert up.result is Result.SUCCESS


def test_upload_give_up_says_how_often_the_vehicle_asked_and_how_often_we_answered() -> None:
    up = MissionUpload(make_items(9), target_system=VEHICLE[0], target_component=VEHICLE[1])
    up.start(0.0)
    for seq in range(8):
        up.on_message(request(seq), 0.1)
    now = 0.1
    for _ in range(8):  # the vehicle keeps rejecting item 7 silently and asks again
        now += 0.3
        up.on_message(request(7), now)
        up.on_message(request(7), now + 0.001)  # plus a duplicate each time
    assert up.result is Result.TIMEOUT
    assert up.outcome is not None
    assert up.outcome.detail == ("vehicle requested item 7 12 times (5 duplicates, not answered); "
                                 "no answer accepted after 5 resends")


# ------------------------------------------------------------ upload push


def pushing_upload(n: int) -> tuple[MissionUpload, RttEstimator]:
    rtt = RttEstimator()
    for _ in range(20):
        rtt.sample(0.004)
    config = TransferConfig(rtt=rtt, upload_push=True)
    return MissionUpload(make_items(n), target_system=VEHICLE[0], target_component=VEHICLE[1], config=config), rtt


def test_upload_push_re_sends_the_item_and_the_next_when_the_next_request_is_late() -> None:
    up, rtt = pushing_upload(5)
    up.start(0.0)
    up.on_message(request(0), 0.01)
    up.on_message(request(1), 0.02)
    push_at = up.next_deadline()
    assert push_at is not None and push_at == 0.02 + rtt.rto_s(0.25) and push_at < 0.1  # an RTO, not 1.5 s
    pushed = up.on_timer(push_at)
    assert [wire(m, GCS).seq for m in pushed] == [1, 2] and rtt.backoff == 1  # a push does not back the RTO off
    # The vehicle had item 1 (its request for 2 was lost) and took the pushed 2: it asks for 3, not ignored.
    assert [wire(m, GCS).seq for m in up.on_message(request(3), 0.05)] == [3]
    assert len(up.on_message(request(4), 0.06)) == 1  # the last item: never pushed, WAIT_ACK
    assert up.next_deadline() is not None
    # ArduPilot's INVALID_SEQUENCE answer to the pushed duplicate of 1 does not end the upload.
    assert up.on_message(wire(mavlink2.MAVLink_mission_ack_message(GCS[0], GCS[1], 13, 0)), 0.061) == []
    up.on_message(wire(mavlink2.MAVLink_mission_ack_message(GCS[0], GCS[1], 0, 0)), 0.07)
    assert up.result is Result.SUCCESS and up.pushes_sent == 2


def test_upload_push_stops_after_retries_pushes_and_leaves_the_give_up_to_the_silence_timer() -> None:
    up, _ = pushing_upload(5)
    up.start(0.0)
    up.on_message(request(0), 0.01)
    pushes = 0
    while not up.done:
        deadline = up.next_deadline()
        assert deadline is not None
        pushes += sum(1 for m in up.on_timer(deadline) if m.get_type() == "MISSION_ITEM_INT")
    assert up.result is Result.TIMEOUT
    assert pushes == 2 * up.config.retries  # items 0 and 1, ``retries`` times


def test_pushing_upload_to_the_server_over_a_lossy_link_stores_every_item() -> None:
    for seed in range(5):
        up, _ = pushing_upload(80)
        server = MissionServer(config=TransferConfig(item_timeout_s=0.25, retries=40))
        link = FakeLink(up, server, rng=np.random.default_rng(seed), loss=0.2)
        now = 0.0
        link.send_to_vehicle(up.start(now))
        while not up.done and now < 120.0:
            now += 0.001
            if link.step(now):
                continue
            deadlines = [d for d in (up.next_deadline(), server.next_deadline()) if d is not None]
            now = max(now, min(deadlines))
            link.send_to_vehicle(up.on_timer(now))
            link.send_to_gcs(server.on_timer(now))
        assert up.result is Result.SUCCESS, up.outcome
        assert tuple(server.mission(0)) == up.items and up.pushes_sent > 0
