"""The stub's ArduPlane profile (``SitlOptions(arduplane=...)``), over real UDP with pymavlink.

Every expected answer below was first measured on the real ArduPlane 4.8.0-dev SITL binary
(``shared/tools/arduplane``, one instance, TCP port 9760, speed-up 4, pymavlink probe scripts)
unless the docstring says it comes from ArduPilot's source only.  Timing assertions are on the
vehicles' own ``time_boot_ms`` (simulated time) and only ever bound from the side a slow machine
cannot break: a stalled loop makes gaps longer, never shorter.
"""

from __future__ import annotations

import asyncio
import dataclasses
import statistics
from typing import Any

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink2
from test_sitl_server import _command, _command_acked, _connect, _Gcs, _parser, _run_operation

from gcs.protocol import MissionClient, MissionItemInt, Result
from gcs.protocol.messages import float32, quantize_item
from sitl_stub.arduplane import ArduPlaneBehaviour, boot_offsets_s, home_item, stored_item
from sitl_stub.cli import options_from_args
from sitl_stub.server import SitlFleet
from sitl_stub.vehicle import DEFAULT_ORIGIN, StartState

pytestmark = pytest.mark.timeout(90)

M = mavlink2
GPI = M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT
#: Profile with the boot-time behaviours off, for tests about something else.
READY = ArduPlaneBehaviour(fix_delay_s=0.0, arm_ready_s=0.0, boot_no_space_s=0.0, boot_offsets_s=(0.0,))


def _fleet(behaviour: ArduPlaneBehaviour = READY, n: int = 1, **kw: Any) -> SitlFleet:
    return SitlFleet(n=n, base_port=0, arduplane=behaviour, **kw)


async def _sim_wait(fleet: SitlFleet, sim_s: float) -> None:
    while fleet.endpoints[0].sim.time_s < sim_s:
        await asyncio.sleep(0.02)


def _stamps(gcs: _Gcs, kind: str, start: int = 0) -> list[int]:
    return [m.time_boot_ms for _, m in gcs.msgs[start:] if m.get_type() == kind]


def _median_interval_ms(stamps: list[int]) -> float:
    gaps = [b - a for a, b in zip(stamps, stamps[1:], strict=False)]
    assert len(gaps) >= 3, f"too few messages: {stamps}"
    return statistics.median(gaps)


def _mission() -> list[MissionItemInt]:
    lat, lon = -353632610, 1491652300
    return [
        MissionItemInt(seq=0, frame=0, command=16, x=lat, y=lon, z=584.0),
        MissionItemInt(seq=1, frame=6, command=22, x=lat + 1000, y=lon + 1000, z=50.0),
        MissionItemInt(seq=2, frame=6, command=16, x=lat + 20000, y=lon + 20000, z=100.0),
        MissionItemInt(seq=3, frame=2, command=178, param2=17.3, param3=-1.0),
        MissionItemInt(seq=4, frame=5, command=16, x=lat + 30001, y=lon + 30001, z=700.12345),
        MissionItemInt(seq=5, frame=6, command=17, param3=-123.4, x=lat + 40000, y=lon + 40000, z=100.0),
        MissionItemInt(seq=6, frame=2, command=178, param2=22.123456, param3=55.5, x=123, y=456, z=7.7),
    ]


#: What ArduPlane 4.8 SITL returned for items 1..6 of ``_mission()`` (measured, same upload):
#: (frame, command, param1..4, x, y, z).
MEASURED = [
    (3, 22, 0.0, 0.0, 0.0, 0.0, -353631610, 1491653300, 50.0),
    (3, 16, 0.0, 0.0, 0.0, 0.0, -353612610, 1491672300, 100.0),
    (0, 178, 0.0, 17.299999237060547, -1.0, 0.0, 0, 0, 0.0),
    (0, 16, 0.0, 0.0, 0.0, 0.0, -353602609, 1491682301, 700.1199951171875),
    (3, 17, 0.0, 0.0, -123.0, 0.0, -353592610, 1491692300, 100.0),
    (0, 178, 0.0, 22.123455047607422, 55.5, 0.0, 0, 0, 0.0),
]


def _fields(it: Any) -> tuple[Any, ...]:
    return (it.frame, it.command, it.param1, it.param2, it.param3, it.param4, it.x, it.y, it.z)


# --------------------------------------------------------------------------- 1, 7: missions


def test_download_normalises_frames_params_and_returns_the_real_home_as_item_0() -> None:
    """Measured on ArduPlane SITL: frames 6 -> 3, 5 -> 0, DO items 2 -> 0 with x/y/z zeroed, altitude
    via integer centimetres, loiter radius as an integer, float32 speed; item 0 is the home; the
    upload is requested with legacy MISSION_REQUEST only and followed by "Flight plan received"."""

    async def scenario() -> None:
        async with _fleet() as fleet:
            gcs = await _connect(fleet.ports[0])
            client = MissionClient(target_system=1)
            upload = client.upload(_mission())
            await _run_operation(gcs, client, upload)
            assert upload.result == Result.SUCCESS
            assert {m.seq for m in gcs.of_type("MISSION_REQUEST")} == set(range(7))
            assert gcs.of_type("MISSION_REQUEST_INT") == []
            await gcs.wait_for(lambda m: m.get_type() == "STATUSTEXT" and m.text == "Flight plan received")
            download = client.download()
            await _run_operation(gcs, client, download)
            assert download.outcome is not None
            items = download.outcome.items
            assert [_fields(it) for it in items[1:]] == MEASURED
            assert all(it.current == 0 and it.autocontinue == 1 for it in items)
            home = items[0]
            assert (home.frame, home.command) == (0, 16)
            assert (home.x, home.y) == (round(DEFAULT_ORIGIN.lat_deg * 1e7), round(DEFAULT_ORIGIN.lon_deg * 1e7))
            assert home.z == float32(DEFAULT_ORIGIN.alt_m)
            # what the sim flies is still what was sent (as the wire carried it)
            assert fleet.endpoints[0].sim.mission == tuple(quantize_item(it) for it in _mission())

    asyncio.run(scenario())


def test_legacy_mission_request_download_gets_mission_item_and_one_warning() -> None:
    """Measured: MISSION_REQUEST (40) on download is answered with a float MISSION_ITEM and, once,
    the WARNING "got MISSION_REQUEST; use MISSION_REQUEST_INT!"; a request past the end draws
    MISSION_COUNT (the real size) then MISSION_ACK INVALID_SEQUENCE."""

    async def scenario() -> None:
        async with _fleet() as fleet:
            gcs = await _connect(fleet.ports[0])
            client = MissionClient(target_system=1)
            await _run_operation(gcs, client, client.upload(_mission()))
            got = []
            for seq in (2, 3):
                start = len(gcs.msgs)
                gcs.send(M.MAVLink_mission_request_message(1, 1, seq, 0))
                got.append(await gcs.wait_for(lambda m: m.get_type() == "MISSION_ITEM", start=start))
            assert (got[0].frame, got[0].x, got[0].y) == (3, -35.36125946044922, 149.167236328125)  # measured
            assert (got[1].frame, got[1].command, got[1].param2) == (0, 178, pytest.approx(17.3, abs=1e-6))
            await asyncio.sleep(0.2)
            warnings = [m for m in gcs.of_type("STATUSTEXT") if "use MISSION_REQUEST_INT" in m.text]
            assert len(warnings) == 1 and warnings[0].severity == M.MAV_SEVERITY_WARNING
            start = len(gcs.msgs)
            gcs.send(M.MAVLink_mission_request_int_message(1, 1, 99, 0))  # past the end
            await gcs.wait_for(lambda m: m.get_type() == "MISSION_ACK", start=start)
            answer = [m for _, m in gcs.msgs[start:] if m.get_type() in ("MISSION_COUNT", "MISSION_ACK")]
            assert [(m.get_type(), getattr(m, "count", None) or m.type) for m in answer][:2] == [
                ("MISSION_COUNT", 7), ("MISSION_ACK", M.MAV_MISSION_INVALID_SEQUENCE)]  # fmt: skip

    asyncio.run(scenario())


def test_home_item_is_all_zero_before_the_gps_fix() -> None:
    """From ArduPilot's source (home unset until the EKF origin): item 0 before the fix is zeros."""

    async def scenario() -> None:
        behaviour = ArduPlaneBehaviour(fix_delay_s=1000.0, arm_ready_s=0.0, boot_no_space_s=0.0)
        async with _fleet(behaviour) as fleet:
            gcs = await _connect(fleet.ports[0])
            client = MissionClient(target_system=1)
            await _run_operation(gcs, client, client.upload(_mission()))
            gcs.send(M.MAVLink_mission_request_int_message(1, 1, 0, 0))
            home = await gcs.wait_for(lambda m: m.get_type() == "MISSION_ITEM_INT" and m.seq == 0)
            assert (home.frame, home.command, home.x, home.y, home.z) == (0, 16, 0, 0, 0.0)

    asyncio.run(scenario())


@pytest.mark.parametrize(
    ("item", "expected"),
    [
        # NAV_WAYPOINT (plane): param1 dropped, acceptance radius / pass-by as 0..255 integers
        (MissionItemInt(0, 6, 16, param1=5.0, param2=300.7, param3=12.9, param4=9.0, z=10.0),
         (3, 16, 0.0, 255.0, 12.0, 0.0, 0, 0, 10.0)),
        # NAV_LOITER_TURNS: radius above 255 m stored in steps of 10 m, param4 as 0/1
        (MissionItemInt(0, 3, 18, param1=2.6, param3=-612.0, param4=0.3, z=80.0),
         (3, 18, 2.0, 0.0, -610.0, 1.0, 0, 0, 80.0)),
        # NAV_LOITER_TIME: seconds as an integer, direction as -1/+1
        (MissionItemInt(0, 0, 19, param1=30.9, param3=-40.0, z=650.0), (0, 19, 30.0, 0.0, -1.0, 0.0, 0, 0, 650.0)),
        # NAV_RETURN_TO_LAUNCH stores no location: frame 0 and zeros
        (MissionItemInt(0, 6, 20, x=5, y=6, z=7.0), (0, 20, 0.0, 0.0, 0.0, 0.0, 0, 0, 0.0)),
        # DO_JUMP: target and repeat count (int16, -1 = forever) as integers
        (MissionItemInt(0, 2, 177, param1=3.0, param2=-1.0), (0, 177, 3.0, -1.0, 0.0, 0.0, 0, 0, 0.0)),
        # terrain frames: 11 -> 10
        (MissionItemInt(0, 11, 16, z=-0.015), (10, 16, 0.0, 0.0, 0.0, 0.0, 0, 0, -0.009999999776482582)),
    ],  # fmt: skip
)
def test_stored_item_follows_ap_mission_storage(item: MissionItemInt, expected: tuple[Any, ...]) -> None:
    """From ArduPilot's source (AP_Mission mavlink_int_to_mission_cmd / mission_cmd_to_mavlink_int)."""
    assert _fields(stored_item(dataclasses.replace(item, seq=1))) == expected


def test_home_item_altitude_goes_through_centimetres_like_arduplane() -> None:
    """Measured: a 584.09 m home is downloaded as z = 584.0899658203125."""
    assert home_item(-35.3632611, 149.1652301, 584.09).z == 584.0899658203125


# --------------------------------------------------------------------------- 2: capacity


def test_mission_count_above_capacity_is_answered_no_space_at_the_count() -> None:
    """Measured: 656 -> MISSION_ACK NO_SPACE + "Only 655 items are supported", 655 -> requests;
    fence 85 -> NO_SPACE ("Only 84"), 84 -> requests; rally 51 -> NO_SPACE ("Only 50")."""

    async def scenario() -> None:
        async with _fleet() as fleet:
            gcs = await _connect(fleet.ports[0])
            for mission_type, capacity in ((0, 655), (1, 84), (2, 50)):
                start = len(gcs.msgs)
                gcs.send(M.MAVLink_mission_count_message(1, 1, capacity + 1, mission_type))
                ack = await gcs.wait_for(lambda m: m.get_type() == "MISSION_ACK", start=start)
                assert (ack.type, ack.mission_type) == (M.MAV_MISSION_NO_SPACE, mission_type)
                text = await gcs.wait_for(lambda m: m.get_type() == "STATUSTEXT" and "Only" in m.text, start=start)
                assert (text.severity, text.text) == (M.MAV_SEVERITY_WARNING, f"Only {capacity} items are supported")
                assert not [m for _, m in gcs.msgs[start:] if m.get_type().startswith("MISSION_REQUEST")]
                start = len(gcs.msgs)
                gcs.send(M.MAVLink_mission_count_message(1, 1, capacity, mission_type))
                request = await gcs.wait_for(lambda m: m.get_type() == "MISSION_REQUEST", start=start)
                assert (request.seq, request.mission_type) == (0, mission_type)
                gcs.send(M.MAVLink_mission_count_message(1, 1, 0, mission_type))  # end the upload
                await gcs.wait_for(lambda m: m.get_type() == "MISSION_ACK", start=start)

    asyncio.run(scenario())


def test_mission_count_is_no_space_during_the_boot_seconds() -> None:
    """Measured: before "ArduPilot Ready" MISSION_COUNT gets NO_SPACE and "Only 0 items are supported"."""

    async def scenario() -> None:
        behaviour = ArduPlaneBehaviour(boot_no_space_s=3.0, fix_delay_s=0.0, arm_ready_s=0.0)
        async with _fleet(behaviour, speedup=4.0) as fleet:
            gcs = await _connect(fleet.ports[0])
            client = MissionClient(target_system=1)
            first = client.upload(_mission())
            await _run_operation(gcs, client, first)
            assert first.result == Result.NO_SPACE
            await gcs.wait_for(lambda m: m.get_type() == "STATUSTEXT" and m.text == "Only 0 items are supported")
            await _sim_wait(fleet, 3.0)
            second = client.upload(_mission())
            await _run_operation(gcs, client, second)
            assert second.result == Result.SUCCESS

    asyncio.run(scenario())


# --------------------------------------------------------------------------- 3: fix


def test_positions_are_zero_and_gps_has_no_fix_until_the_fix_delay() -> None:
    """Measured: lat = lon = 0 and GPS_RAW_INT fix 0 (eph/epv 65535, 0 satellites) for the first
    ~9 s; then fix_type 6, 10 satellites, eph 121, epv 200, time_usec on the boot clock."""

    async def scenario() -> None:
        behaviour = ArduPlaneBehaviour(fix_delay_s=3.0, arm_ready_s=0.0, boot_no_space_s=0.0, boot_offsets_s=(0.0,))
        async with _fleet(behaviour, speedup=5.0) as fleet:
            gcs = await _connect(fleet.ports[0])
            await _sim_wait(fleet, 6.0)
            await gcs.wait_for(lambda m: m.get_type() == "GPS_RAW_INT" and m.fix_type == 6, timeout_s=10.0)
            before = [m for m in gcs.of_type("GLOBAL_POSITION_INT") if m.time_boot_ms < 2900]
            after = [m for m in gcs.of_type("GLOBAL_POSITION_INT") if m.time_boot_ms > 3100]
            assert before and after
            assert all((m.lat, m.lon) == (0, 0) for m in before)
            assert all(abs(m.lat / 1e7 - DEFAULT_ORIGIN.lat_deg) < 0.01 for m in after)
            gps_before = [m for m in gcs.of_type("GPS_RAW_INT") if m.time_usec == 0]
            assert gps_before and all(
                (m.fix_type, m.lat, m.eph, m.epv, m.satellites_visible) == (0, 0, 65535, 65535, 0) for m in gps_before
            )
            fixed = [m for m in gcs.of_type("GPS_RAW_INT") if m.fix_type == 6]
            assert all((m.satellites_visible, m.eph, m.epv) == (10, 121, 200) for m in fixed)
            assert all(m.time_usec >= 2_999_000 for m in fixed)
            assert all(abs(m.alt / 1000.0 - DEFAULT_ORIGIN.alt_m) < 1.0 for m in fixed)

    asyncio.run(scenario())


# --------------------------------------------------------------------------- 4: boot clocks


def test_each_vehicle_stamps_everything_with_its_own_boot_clock() -> None:
    """Measured: every ArduPlane instance has its own time_boot_ms.  Positions, attitude and the
    detection report of vehicle i carry offset_i + simulated time."""

    async def scenario() -> None:
        behaviour = ArduPlaneBehaviour(fix_delay_s=0.0, arm_ready_s=0.0, boot_no_space_s=0.0,
                                       boot_offsets_s=(60.0, 8.5))  # fmt: skip
        start = StartState(airborne=True, altitude_m=100.0)
        starts = (start, StartState(x_m=5000.0, airborne=True, altitude_m=100.0))
        async with _fleet(behaviour, n=2, speedup=4.0, starts=starts, targets=((5000.0, 0.0),)) as fleet:
            gcs = [await _connect(port) for port in fleet.ports]
            await _sim_wait(fleet, 3.0)
            sim_ms = fleet.endpoints[0].sim.time_s * 1000.0
            for g, offset_ms in zip(gcs, (60000, 8500), strict=True):
                for kind in ("GLOBAL_POSITION_INT", "ATTITUDE"):
                    stamps = _stamps(g, kind)
                    assert stamps and all(offset_ms <= t <= offset_ms + sim_ms + 100 for t in stamps), kind
            detection = await gcs[1].wait_for(lambda m: m.get_type() == "NAMED_VALUE_INT" and m.name == "DET_LAT")
            assert 8500 <= detection.time_boot_ms <= 8500 + 1000
            text = await gcs[1].wait_for(lambda m: m.get_type() == "STATUSTEXT" and m.text.startswith("MTS DETECT"))
            assert text.text.endswith(f"t={detection.time_boot_ms}")

    asyncio.run(scenario())


def test_drawn_boot_offsets_are_seeded_and_differ_between_vehicles() -> None:
    a = boot_offsets_s(ArduPlaneBehaviour(), 3, 11)
    assert a == boot_offsets_s(ArduPlaneBehaviour(), 3, 11)
    assert a != boot_offsets_s(ArduPlaneBehaviour(), 3, 12)
    assert len(set(a)) == 3 and all(0.0 <= x < 120.0 for x in a)
    fleet = SitlFleet(n=3, base_port=0, seed=11, arduplane=ArduPlaneBehaviour())
    assert [e.arduplane.boot_offset_s for e in fleet.endpoints if e.arduplane] == a


# --------------------------------------------------------------------------- 5: rates


def test_positions_are_1hz_until_set_message_interval_then_at_the_requested_rate() -> None:
    """Measured: 1 Hz by default; SET_MESSAGE_INTERVAL(33, 100000) -> ACCEPTED and 10 Hz;
    GET -> MESSAGE_INTERVAL then ACK; 1000 us -> DENIED + "too fast" text; unknown id -> DENIED +
    "No ap_message", GET of it -> interval 0 and FAILED; -1 -> stopped; 0 -> default."""

    async def scenario() -> None:
        async with _fleet(speedup=2.0) as fleet:
            gcs = await _connect(fleet.ports[0])
            await _sim_wait(fleet, 5.0)
            assert 950 <= _median_interval_ms(_stamps(gcs, "GLOBAL_POSITION_INT")) <= 1500
            ack = await _command_acked(gcs, _command(M.MAV_CMD_SET_MESSAGE_INTERVAL, GPI, 100000))
            assert ack.result == M.MAV_RESULT_ACCEPTED
            start = len(gcs.msgs)
            await _sim_wait(fleet, fleet.endpoints[0].sim.time_s + 2.0)
            fast = _stamps(gcs, "GLOBAL_POSITION_INT", start)
            assert 95 <= _median_interval_ms(fast) <= 300  # never faster than asked; exact rate: sans-IO test
            start = len(gcs.msgs)
            gcs.send(_command(M.MAV_CMD_GET_MESSAGE_INTERVAL, GPI))
            await gcs.wait_for(lambda m: m.get_type() == "COMMAND_ACK" and m.command == 510, start=start)
            answers = [m for _, m in gcs.msgs[start:] if m.get_type() in ("MESSAGE_INTERVAL", "COMMAND_ACK")]
            assert [m.get_type() for m in answers][:2] == ["MESSAGE_INTERVAL", "COMMAND_ACK"]
            assert (answers[0].message_id, answers[0].interval_us, answers[1].result) == (GPI, 100000, 0)
            start = len(gcs.msgs)
            ack = await _command_acked(gcs, _command(M.MAV_CMD_SET_MESSAGE_INTERVAL, GPI, 1000))
            assert ack.result == M.MAV_RESULT_DENIED
            await gcs.wait_for(lambda m: m.get_type() == "STATUSTEXT" and "too fast" in m.text, start=start)
            ack = await _command_acked(gcs, _command(M.MAV_CMD_SET_MESSAGE_INTERVAL, 9999, 100000))
            assert ack.result == M.MAV_RESULT_DENIED
            await gcs.wait_for(lambda m: m.get_type() == "STATUSTEXT" and m.text == "No ap_message for mavlink id (9999)")
            start = len(gcs.msgs)
            ack = await _command_acked(gcs, _command(M.MAV_CMD_GET_MESSAGE_INTERVAL, 9999))
            assert ack.result == M.MAV_RESULT_FAILED
            reply = await gcs.wait_for(lambda m: m.get_type() == "MESSAGE_INTERVAL", start=start)
            assert (reply.message_id, reply.interval_us) == (9999, 0)
            ack = await _command_acked(gcs, _command(M.MAV_CMD_SET_MESSAGE_INTERVAL, GPI, -1))
            assert ack.result == M.MAV_RESULT_ACCEPTED
            stopped_at_ms = fleet.endpoints[0].sim.time_s * 1000.0
            start = len(gcs.msgs)
            await _sim_wait(fleet, fleet.endpoints[0].sim.time_s + 3.0)
            assert [t for t in _stamps(gcs, "GLOBAL_POSITION_INT", start) if t > stopped_at_ms + 100] == []
            assert _stamps(gcs, "ATTITUDE", start)  # other streams go on
            ack = await _command_acked(gcs, _command(M.MAV_CMD_SET_MESSAGE_INTERVAL, GPI, 0))
            assert ack.result == M.MAV_RESULT_ACCEPTED
            start = len(gcs.msgs)
            await _sim_wait(fleet, fleet.endpoints[0].sim.time_s + 5.0)
            assert 950 <= _median_interval_ms(_stamps(gcs, "GLOBAL_POSITION_INT", start)) <= 1500

    asyncio.run(scenario())


def test_request_data_stream_sets_the_rate_of_its_arduplane_group() -> None:
    """Measured: REQUEST_DATA_STREAM(POSITION, 10 Hz) -> GLOBAL_POSITION_INT at 10 Hz, ATTITUDE
    unchanged at 1 Hz; EXTRA1 sets ATTITUDE.  start_stop = 0 stops the group (ArduPilot source)."""

    async def scenario() -> None:
        async with _fleet(speedup=2.0) as fleet:
            gcs = await _connect(fleet.ports[0])
            gcs.send(M.MAVLink_request_data_stream_message(1, 1, M.MAV_DATA_STREAM_POSITION, 10, 1))
            await _sim_wait(fleet, 1.0)
            start = len(gcs.msgs)
            await _sim_wait(fleet, 6.0)
            assert 95 <= _median_interval_ms(_stamps(gcs, "GLOBAL_POSITION_INT", start)) <= 300
            assert 950 <= _median_interval_ms(_stamps(gcs, "ATTITUDE", start)) <= 1500
            gcs.send(M.MAVLink_request_data_stream_message(1, 1, M.MAV_DATA_STREAM_EXTRA1, 0, 0))
            await _sim_wait(fleet, 7.0)
            stopped_ms = fleet.endpoints[0].sim.time_s * 1000.0
            start = len(gcs.msgs)
            await _sim_wait(fleet, 10.0)
            assert [t for t in _stamps(gcs, "ATTITUDE", start) if t > stopped_ms + 100] == []

    asyncio.run(scenario())


def test_a_requester_cannot_push_one_message_past_the_wall_rate_cap() -> None:
    """Not an ArduPlane behaviour: a bound.  At speed-up 20, 50 Hz simulated would be 1000 Hz of
    wall time; the cap (100 Hz wall) keeps the simulated interval >= 0.2 s."""

    async def scenario() -> None:
        async with _fleet(speedup=20.0) as fleet:
            gcs = await _connect(fleet.ports[0])
            ack = await _command_acked(gcs, _command(M.MAV_CMD_SET_MESSAGE_INTERVAL, GPI, 20000))
            assert ack.result == M.MAV_RESULT_ACCEPTED
            start = len(gcs.msgs)
            await _sim_wait(fleet, fleet.endpoints[0].sim.time_s + 10.0)
            stamps = _stamps(gcs, "GLOBAL_POSITION_INT", start)
            assert _median_interval_ms(stamps) >= 190

    asyncio.run(scenario())


# --------------------------------------------------------------------------- 6: arming


def test_arming_is_refused_failed_with_arduplane_texts_until_ready() -> None:
    """Measured: COMMAND_ACK result FAILED (4) with CRITICAL texts by boot stage ("Arm: System not
    initialised", then "Arm: Accels inconsistent", "Arm: Gyros inconsistent") for ~20 s, then ACCEPTED;
    SYS_STATUS reports the pre-arm check unhealthy meanwhile."""

    async def scenario() -> None:
        behaviour = ArduPlaneBehaviour(fix_delay_s=0.0, boot_no_space_s=0.0)
        async with _fleet(behaviour, speedup=10.0) as fleet:
            gcs = await _connect(fleet.ports[0])
            arm = _command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1.0)
            seen = []
            for stage_s in (0.0, 2.5, 10.5):
                await _sim_wait(fleet, stage_s)
                start = len(gcs.msgs)
                ack = await _command_acked(gcs, arm)
                assert ack.result == M.MAV_RESULT_FAILED
                text = await gcs.wait_for(lambda m: m.get_type() == "STATUSTEXT" and m.text.startswith("Arm:"),
                                          start=start)  # fmt: skip
                assert text.severity == M.MAV_SEVERITY_CRITICAL
                seen.append(text.text)
            assert seen[0] in ("Arm: System not initialised", "Arm: Accels inconsistent")  # a slow ack may cross 2 s
            assert seen[1:] in (["Arm: Accels inconsistent", "Arm: Gyros inconsistent"],
                                ["Arm: Gyros inconsistent", "Arm: Gyros inconsistent"])  # fmt: skip
            status = await gcs.wait_for(lambda m: m.get_type() == "SYS_STATUS")
            assert not status.onboard_control_sensors_health & M.MAV_SYS_STATUS_PREARM_CHECK
            await _sim_wait(fleet, 20.0)
            assert (await _command_acked(gcs, arm)).result == M.MAV_RESULT_ACCEPTED

    asyncio.run(scenario())


# --------------------------------------------------------------------------- command line


def test_cli_arduplane_flag_turns_the_profile_on_and_default_stays_kind() -> None:
    on = options_from_args(_parser().parse_args(["sitl", "--arduplane"]))
    off = options_from_args(_parser().parse_args(["sitl"]))
    assert on.arduplane == ArduPlaneBehaviour()
    assert off.arduplane is None
    fleet = SitlFleet(n=1, base_port=0, options=on)
    assert (fleet.options.legacy_mission_request, fleet.options.arm_ready_s) == (True, 20.0)
    assert fleet.endpoints[0].arduplane is not None
    assert SitlFleet(n=1, base_port=0, options=off).endpoints[0].arduplane is None


# --------------------------------------------------------------------------- 5, exact: virtual time


class _VirtualLink:
    """Drive one sans-IO VehicleEndpoint in virtual wall time (no sockets, no machine speed)."""

    def __init__(self, behaviour: ArduPlaneBehaviour, speedup: float) -> None:
        fleet = SitlFleet(n=1, base_port=0, arduplane=behaviour, speedup=speedup)
        self.endpoint = fleet.endpoints[0]
        self.now_s = 0.0
        self._gcs = M.MAVLink(None, srcSystem=255, srcComponent=190)
        self._rx = M.MAVLink(None)
        self.received: list[Any] = []
        self.send(M.MAVLink_heartbeat_message(6, 8, 0, 0, 0, 3))

    def send(self, msg: Any) -> None:
        self.endpoint.receive_datagram(msg.pack(self._gcs), ("127.0.0.1", 14550), self.now_s)

    def run(self, wall_s: float, step_s: float = 0.001) -> list[Any]:
        out = []
        end = self.now_s + wall_s
        while self.now_s < end - 1e-12:
            self.now_s += step_s
            self.endpoint.advance(self.now_s)
            for packet, _ in self.endpoint.datagrams_due(self.now_s):
                out.extend(self._rx.parse_buffer(packet) or [])
        self.received.extend(out)
        return out


def _gaps_ms(msgs: list[Any], kind: str) -> set[int]:
    """Gaps between stamps, to 10 ms (time_boot_ms truncates sums of 0.05 s steps: 999 or 1001)."""
    stamps = [m.time_boot_ms for m in msgs if m.get_type() == kind]
    assert len(stamps) >= 3, f"too few {kind}: {stamps}"
    return {round((b - a) / 10.0) * 10 for a, b in zip(stamps, stamps[1:], strict=False)}


def test_stream_rates_are_exact_in_simulated_time_at_any_speedup() -> None:
    """1 Hz of simulated time by default, 10 Hz after SET_MESSAGE_INTERVAL(100000 us), 5 Hz after
    REQUEST_DATA_STREAM(POSITION, 5): exactly, in virtual time, at speed-up 10 (so 10x in wall time)."""
    link = _VirtualLink(READY, speedup=10.0)
    msgs = link.run(1.0)  # 10 simulated seconds
    assert _gaps_ms(msgs, "GLOBAL_POSITION_INT") == {1000}
    assert len([m for m in msgs if m.get_type() == "HEARTBEAT"]) in (10, 11)  # 1 Hz simulated, t = 0..10 s
    link.send(_command(M.MAV_CMD_SET_MESSAGE_INTERVAL, GPI, 100000))
    link.run(0.01)
    msgs = link.run(0.5)
    assert _gaps_ms(msgs, "GLOBAL_POSITION_INT") == {100}
    assert _gaps_ms(msgs, "ATTITUDE") == {1000}
    link.send(M.MAVLink_request_data_stream_message(1, 1, M.MAV_DATA_STREAM_POSITION, 5, 1))
    link.run(0.01)
    msgs = link.run(0.5)
    assert _gaps_ms(msgs, "GLOBAL_POSITION_INT") == {200}
    acks = [m for m in link.received if m.get_type() == "COMMAND_ACK"]
    assert [(a.command, a.result) for a in acks] == [(M.MAV_CMD_SET_MESSAGE_INTERVAL, 0)]
