"""Clear, set-current and the one-at-a-time MissionClient facade."""

from __future__ import annotations

from typing import Any

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink2
from test_protocol_link import GCS, VEHICLE, make_items, types, wire

from gcs.protocol import (
    ClearState,
    MissionClear,
    MissionClient,
    MissionSetCurrent,
    MissionType,
    Result,
    TransferConfig,
)
from gcs.protocol.client import CLEAR_TRANSITIONS, SET_CURRENT_TRANSITIONS
from gcs.protocol.messages import item_to_message

CFG = TransferConfig()


def ack(code: int, mission_type: int = 0) -> Any:
    return wire(mavlink2.MAVLink_mission_ack_message(GCS[0], GCS[1], code, mission_type))


def current(seq: int) -> Any:
    return wire(mavlink2.MAVLink_mission_current_message(seq, 10, 0, 0))


def test_clear_sends_clear_all_and_succeeds_on_ack() -> None:
    op = MissionClear(target_system=1, target_component=1, mission_type=MissionType.FENCE)
    out = op.start(0.0)
    assert types(out) == ["MISSION_CLEAR_ALL"]
    msg = wire(out[0], GCS)
    assert (msg.target_system, msg.target_component, msg.mission_type) == (1, 1, 1)
    assert op.on_message(ack(0, mission_type=0), 0.1) == []  # other mission type
    assert not op.done
    op.on_message(ack(0, mission_type=1), 0.2)
    assert op.result is Result.SUCCESS and op.progress == 1.0


def test_clear_maps_error_ack() -> None:
    op = MissionClear(target_system=1, target_component=1)
    op.start(0.0)
    op.on_message(ack(mavlink2.MAV_MISSION_DENIED), 0.1)
    assert op.result is Result.DENIED


def test_clear_resends_then_times_out_after_retries() -> None:
    op = MissionClear(target_system=1, target_component=1)
    sends = len(op.start(0.0))
    while not op.done:
        sends += len(op.on_timer(op.next_deadline()))  # type: ignore[arg-type]
    assert sends == CFG.retries + 1
    assert op.result is Result.TIMEOUT
    assert op.state is ClearState.DONE


def test_set_current_succeeds_when_mission_current_reports_the_seq() -> None:
    op = MissionSetCurrent(3, target_system=1, target_component=1)
    out = op.start(0.0)
    assert types(out) == ["MISSION_SET_CURRENT"] and wire(out[0], GCS).seq == 3
    assert op.on_message(current(1), 0.1) == []  # periodic broadcast with the old seq
    assert not op.done
    op.on_message(current(3), 0.2)
    assert op.result is Result.SUCCESS


def test_set_current_resends_then_times_out() -> None:
    op = MissionSetCurrent(2, target_system=1, target_component=1)
    sent = op.start(0.0)
    while not op.done:
        op.on_message(current(0), 0.0)
        sent += op.on_timer(op.next_deadline())  # type: ignore[arg-type]
    assert [wire(m, GCS).seq for m in sent] == [2] * (CFG.retries + 1)
    assert op.result is Result.TIMEOUT


@pytest.mark.parametrize("seq", [-1, 65536])
def test_set_current_with_invalid_seq_is_refused_before_sending(seq: int) -> None:
    op = MissionSetCurrent(seq, target_system=1, target_component=1)
    assert op.start(0.0) == []
    assert op.result is Result.CURRENT_INVALID


def test_clear_and_set_current_tables_end_every_path_in_done() -> None:
    for table in (CLEAR_TRANSITIONS, SET_CURRENT_TRANSITIONS):
        states = {state for (state, _event) in table} | {target for target, _ in table.values()}
        assert any(s.name == "DONE" for s in states)
        assert all(state.name != "DONE" for (state, _event) in table)  # DONE is terminal


def test_client_runs_one_operation_at_a_time_and_reports_busy() -> None:
    client = MissionClient(target_system=1, target_component=1)
    first = client.clear()
    assert types(client.start(first, 0.0)) == ["MISSION_CLEAR_ALL"]
    assert client.busy and client.active is first
    second = client.upload(make_items(2))
    assert client.start(second, 0.1) == []
    assert second.result is Result.BUSY
    assert client.on_message(ack(0), 0.2) == []
    assert first.result is Result.SUCCESS
    assert not client.busy and client.next_deadline() is None
    third = client.set_current(1)
    assert types(client.start(third, 0.3)) == ["MISSION_SET_CURRENT"]
    assert client.next_deadline() == pytest.approx(0.3 + CFG.timeout_s)
    assert types(client.on_timer(0.3 + CFG.timeout_s)) == ["MISSION_SET_CURRENT"]
    assert client.cancel(2.0) == []
    assert third.result is Result.CANCELLED


def test_client_routes_to_the_last_finished_operation_until_the_next_one_starts() -> None:
    client = MissionClient(target_system=VEHICLE[0], target_component=VEHICLE[1])
    items = make_items(2)
    down = client.download()
    client.start(down, 0.0)
    client.on_message(wire(mavlink2.MAVLink_mission_count_message(GCS[0], GCS[1], 2, 0)), 0.1)
    for it in items:
        client.on_message(wire(item_to_message(it, GCS[0], GCS[1])), 0.2)
    assert down.result is Result.SUCCESS and not client.busy and client.next_deadline() is None
    last_again = wire(item_to_message(items[1], GCS[0], GCS[1]))
    assert types(client.on_message(last_again, 0.5)) == ["MISSION_ACK"]  # the vehicle missed our ACK
    assert client.on_timer(10.0) == [] and client.cancel(10.0) == []
    clear = client.clear()
    client.start(clear, 1.0)
    assert client.on_message(last_again, 1.1) == []  # the clear does not care
    assert client.active is clear


def test_client_builders_bind_the_vehicle_address_and_config() -> None:
    cfg = TransferConfig(timeout_s=0.4, item_timeout_s=0.1, retries=2)
    client = MissionClient(target_system=7, target_component=1, config=cfg, own_system=255, own_component=190)
    for op in (
        client.upload(make_items(1)),
        client.download(mission_type=MissionType.FENCE),
        client.clear(),
        client.set_current(0),
    ):
        assert (op.target_system, op.target_component, op.config) == (7, 1, cfg)
        assert (op.own_system, op.own_component) == (255, 190)
    down = client.download(mission_type=MissionType.FENCE)
    out = client.start(down, 0.0)
    assert wire(out[0], GCS).target_system == 7
    assert client.start(down, 0.1) == []  # already started


def test_client_cancel_when_idle_does_nothing() -> None:
    client = MissionClient(target_system=1)
    assert client.cancel(0.0) == []
    assert client.on_timer(0.0) == []
    assert client.on_message(ack(0), 0.0) == []


@pytest.mark.parametrize(
    ("kwargs", "field"),
    [
        ({"timeout_s": -1.0}, "timeout_s"),
        ({"item_timeout_s": float("nan")}, "item_timeout_s"),
        ({"retries": -1}, "retries"),
        ({"retries": 1.5}, "retries"),
    ],
)
def test_transfer_config_rejects_bad_values_naming_the_field(kwargs: dict[str, Any], field: str) -> None:
    with pytest.raises(ValueError, match=field):
        TransferConfig(**kwargs)


def test_operations_target_the_vehicle_component() -> None:
    op = MissionClear(target_system=VEHICLE[0], target_component=mavlink2.MAV_COMP_ID_AUTOPILOT1)
    assert wire(op.start(0.0)[0], GCS).target_component == 1
