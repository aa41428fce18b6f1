"""GCS-side mission download, ported from MAVSDK's mavlink_mission_transfer_client_test."""

from __future__ import annotations

from typing import Any

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink2
from test_protocol_link import GCS, VEHICLE, FakeLink, drop_first, expire_timers, make_items, sent, stamp, types, wire

from gcs.protocol import (
    DownloadState,
    MissionClient,
    MissionDownload,
    MissionItemInt,
    MissionServer,
    MissionType,
    Result,
    TransferConfig,
)
from gcs.protocol.messages import item_to_legacy_message, item_to_message

#: The classic one-request-at-a-time download (these tests were ported from MAVSDK's);
#: the pipelined window has its own tests in test_protocol_pipeline.py.
CFG = TransferConfig(download_window=1)


def download(mission_type: int = MissionType.MISSION, **kwargs: Any) -> MissionDownload:
    kwargs.setdefault("config", CFG)
    return MissionDownload(
        target_system=VEHICLE[0], target_component=VEHICLE[1], mission_type=mission_type, **kwargs
    )


def count(n: int, mission_type: int = 0, src: tuple[int, int] = VEHICLE) -> Any:
    return wire(mavlink2.MAVLink_mission_count_message(GCS[0], GCS[1], n, mission_type), src)


def item(it: MissionItemInt, src: tuple[int, int] = VEHICLE) -> Any:
    return wire(item_to_message(it, GCS[0], GCS[1]), src)


def run_download(items: list[MissionItemInt], to_message: Any = item) -> tuple[MissionDownload, list[Any]]:
    """A download fed ``MISSION_COUNT`` and every item in order; returns it and its reply to the last."""
    down = download()
    down.start(0.0)
    down.on_message(count(len(items)), 0.1)
    out: list[Any] = []
    for it in items:
        out = down.on_message(to_message(it), 0.2)
    return down, out


def test_download_requests_list_then_items_and_acks() -> None:
    items = make_items(3)
    down = download()
    out = down.start(0.0)
    assert types(out) == ["MISSION_REQUEST_LIST"]
    assert (wire(out[0], GCS).target_system, wire(out[0], GCS).mission_type) == (VEHICLE[0], 0)
    out = down.on_message(count(3), 0.1)
    assert types(out) == ["MISSION_REQUEST_INT"] and wire(out[0], GCS).seq == 0
    assert down.state is DownloadState.REQUEST_ITEMS
    for seq in range(3):
        out = down.on_message(item(items[seq]), 0.2 + seq)
        if seq < 2:
            assert wire(out[0], GCS).seq == seq + 1
    assert types(out) == ["MISSION_ACK"]
    assert wire(out[0], GCS).type == mavlink2.MAV_MISSION_ACCEPTED
    assert down.result is Result.SUCCESS
    assert down.outcome is not None and down.outcome.items == tuple(items)


def test_download_has_no_duplicates() -> None:
    items = make_items(3)
    down = download()
    down.start(0.0)
    down.on_message(count(3), 0.1)
    down.on_message(item(items[0]), 0.2)
    assert down.on_message(item(items[0]), 0.3) == []  # duplicate
    assert down.on_message(item(items[2]), 0.4) == []  # out of order
    down.on_message(item(items[1]), 0.5)
    down.on_message(item(items[1]), 0.6)
    down.on_message(item(items[2]), 0.7)
    assert down.result is Result.SUCCESS
    assert [it.seq for it in down.outcome.items] == [0, 1, 2]  # type: ignore[union-attr]


def test_download_resends_list_request_then_times_out() -> None:
    down = download()
    first = down.start(0.0)
    out, now = expire_timers(down)
    assert types(first + out) == ["MISSION_REQUEST_LIST"] * (CFG.retries + 1)
    assert down.result is Result.TIMEOUT
    assert now == pytest.approx((CFG.retries + 1) * CFG.timeout_s)


def test_download_retries_item_request_then_times_out() -> None:
    items = make_items(3)
    down = download()
    down.start(0.0)
    down.on_message(count(3), 0.0)
    down.on_message(item(items[0]), 0.0)
    out, now = expire_timers(down)
    assert [wire(m, GCS).seq for m in out] == [1] * CFG.retries
    assert down.result is Result.TIMEOUT
    assert now == pytest.approx((CFG.retries + 1) * CFG.item_timeout_s)
    assert down.outcome is not None and down.outcome.items == (items[0],)


def test_download_item_retry_budget_restarts_for_each_item() -> None:
    items = make_items(2)
    down = download()
    down.start(0.0)
    down.on_message(count(2), 0.0)
    for k in range(CFG.retries):
        down.on_timer((k + 1) * CFG.item_timeout_s)
    down.on_message(item(items[0]), 2.0)
    for k in range(CFG.retries):
        assert types(down.on_timer(2.0 + (k + 1) * CFG.item_timeout_s)) == ["MISSION_REQUEST_INT"]
    down.on_message(item(items[1]), 4.0)
    assert down.result is Result.SUCCESS


def test_download_accepts_legacy_mission_item() -> None:
    items = make_items(2)
    down, _ = run_download(items, lambda it: wire(item_to_legacy_message(it, GCS[0], GCS[1])))
    assert down.result is Result.SUCCESS
    got = down.outcome.items  # type: ignore[union-attr]
    # float32 degrees keep about 4e-6 deg, i.e. 40 in degE7 units.
    assert [v for g in got for v in (g.x, g.y)] == pytest.approx(
        [v for it in items for v in (it.x, it.y)], abs=50
    )
    assert [g.command for g in got] == [it.command for it in items]


def test_download_of_empty_mission_acks_and_succeeds() -> None:
    down = download()
    down.start(0.0)
    out = down.on_message(count(0), 0.1)
    assert types(out) == ["MISSION_ACK"]
    assert down.result is Result.SUCCESS and down.outcome.items == ()  # type: ignore[union-attr]
    assert down.progress == 1.0


def test_download_keeps_opaque_id_from_count() -> None:
    items = make_items(1)
    down = download()
    down.start(0.0)
    msg = mavlink2.MAVLink_mission_count_message(GCS[0], GCS[1], 1, 0)
    msg.opaque_id = 4242
    down.on_message(stamp(msg), 0.1)
    down.on_message(item(items[0]), 0.2)
    assert down.outcome is not None and down.outcome.opaque_id == 4242


def test_download_restarts_when_the_count_changes_and_ignores_a_repeated_count() -> None:
    items = make_items(3)
    down = download()
    down.start(0.0)
    down.on_message(count(2), 0.1)
    down.on_message(item(items[0]), 0.2)
    assert down.on_message(count(2), 0.25) == []
    out = down.on_message(count(3), 0.3)
    assert wire(out[0], GCS).seq == 0
    assert down.items == ()
    for it in items:
        down.on_message(item(it), 0.4)
    assert down.result is Result.SUCCESS and len(down.items) == 3


def test_download_cancel_sends_operation_cancelled() -> None:
    down = download()
    down.start(0.0)
    down.on_message(count(3), 0.1)
    out = down.cancel(0.2)
    assert wire(out[0], GCS).type == mavlink2.MAV_MISSION_OPERATION_CANCELLED
    assert down.result is Result.CANCELLED


def test_download_maps_error_ack_from_vehicle() -> None:
    down = download(MissionType.RALLY)
    down.start(0.0)
    ack = wire(mavlink2.MAVLink_mission_ack_message(GCS[0], GCS[1], mavlink2.MAV_MISSION_UNSUPPORTED, 2))
    down.on_message(ack, 0.1)
    assert down.result is Result.UNSUPPORTED


def test_download_progress_is_monotone_and_reaches_one() -> None:
    seen: list[float] = []
    items = make_items(4)
    down = download(on_progress=seen.append)
    down.start(0.0)
    down.on_message(count(4), 0.1)
    for seq in (0, 0, 1, 3, 2, 1, 3):
        down.on_message(item(items[seq]), 0.2)
    assert seen == [0.25, 0.5, 0.75, 1.0]
    assert down.result is Result.SUCCESS


def test_download_ignores_other_mission_type_and_other_vehicle() -> None:
    fence = make_items(2, MissionType.FENCE)
    down = download(MissionType.FENCE)
    down.start(0.0)
    assert down.on_message(count(2, mission_type=0), 0.1) == []
    assert down.on_message(count(2, mission_type=1, src=(3, 1)), 0.1) == []
    down.on_message(count(2, mission_type=1), 0.2)
    assert down.on_message(item(make_items(1)[0]), 0.3) == []
    down.on_message(item(fence[0]), 0.4)
    down.on_message(item(fence[1]), 0.5)
    assert down.result is Result.SUCCESS and down.outcome.items == tuple(fence)  # type: ignore[union-attr]


def test_download_resends_its_ack_when_the_last_item_comes_again_after_success() -> None:
    items = make_items(3)
    down, final = run_download(items)
    again = down.on_message(item(items[2]), 0.5)
    assert types(final) == types(again) == ["MISSION_ACK"]
    assert (wire(again[0], GCS).type, wire(again[0], GCS).target_system) == (mavlink2.MAV_MISSION_ACCEPTED, 1)
    assert down.on_message(item(items[1]), 0.6) == []  # not the last item
    assert down.on_message(item(items[2], src=(7, 1)), 0.6) == []  # not our vehicle
    assert down.result is Result.SUCCESS and down.items == tuple(items) and down.next_deadline() is None


def test_download_of_an_empty_list_resends_its_ack_on_a_repeated_zero_count_only_after_success() -> None:
    empty = download()
    empty.start(0.0)
    empty.on_message(count(0), 0.1)
    assert types(empty.on_message(count(0), 0.3)) == ["MISSION_ACK"]
    assert empty.on_message(count(2), 0.3) == []
    failed = download()
    failed.start(0.0)
    expire_timers(failed)
    assert failed.result is Result.TIMEOUT
    assert failed.on_message(count(0), 100.0) == []


class AckAwaitingVehicle:
    """A vehicle that, after serving the last item of a download, re-sends it every
    ``item_timeout_s`` until the GCS's final ``MISSION_ACK`` comes (``retries`` times, then gives up)."""

    def __init__(self, items: list[MissionItemInt]) -> None:
        self.server = MissionServer(missions={0: items})
        self.last_seq = len(items) - 1
        self.last: Any = None
        self.deadline: float | None = None
        self.resends = 0
        self.acked_at: float | None = None
        self.gave_up_at: float | None = None

    def on_message(self, msg: Any, now: float) -> list[Any]:
        if msg.get_type() == "MISSION_ACK" and self.last is not None:
            self.acked_at, self.last, self.deadline = now, None, None
            return []
        out = self.server.on_message(msg, now)
        for m in out:
            if m.get_type() == "MISSION_ITEM_INT" and m.seq == self.last_seq:
                self.last, self.deadline = m, now + CFG.item_timeout_s
        return out

    def on_timer(self, now: float) -> list[Any]:
        if self.deadline is None or now < self.deadline:
            return []
        if self.resends == CFG.retries:
            self.gave_up_at, self.last, self.deadline = now, None, None
            return []
        self.resends += 1
        self.deadline = now + CFG.item_timeout_s
        return [self.last]

    def next_deadline(self) -> float | None:
        return self.deadline

    @property
    def settled(self) -> bool:
        return self.acked_at is not None or self.gave_up_at is not None


def test_download_vehicle_gets_the_final_ack_after_one_round_trip_when_it_is_lost() -> None:
    # Before, the finished download ignored the repeats: this vehicle gave up after
    # (retries + 1) x item_timeout_s = 1.5 s without ever getting the ACK.
    items = make_items(6)
    vehicle = AckAwaitingVehicle(items)
    client = MissionClient(target_system=VEHICLE[0], own_system=GCS[0], own_component=GCS[1])
    link = FakeLink(gcs=client, vehicle=vehicle, drop=drop_first("gcs->vehicle", "MISSION_ACK"))
    down = client.download()
    link.send_to_vehicle(client.start(down, 0.0))
    end = link.run(0.0, done=lambda: vehicle.settled)
    assert down.result is Result.SUCCESS and down.items == tuple(items)
    assert vehicle.acked_at == end == pytest.approx(CFG.item_timeout_s)
    assert vehicle.resends == 1 and vehicle.gave_up_at is None
    assert sent(link, "gcs->vehicle", "MISSION_ACK") == 2 and len(link.dropped) == 1
