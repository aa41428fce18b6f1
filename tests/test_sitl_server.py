"""The simulated fleet over real UDP on 127.0.0.1, and the ``sitl`` command line."""

from __future__ import annotations

import argparse
import asyncio
import math
from collections.abc import Callable
from typing import Any, cast

import numpy as np
import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from gcs.protocol import MissionClient, MissionItemInt, Operation, Result, TransferConfig
from gcs.protocol.detection import DetectionDecoder
from sitl_stub.cli import add_sitl_parser, options_from_args, run_sitl
from sitl_stub.server import SitlFleet, SitlOptions
from sitl_stub.vehicle import FlightMode, StartState

pytestmark = pytest.mark.timeout(60)

GCS_SYSID = 255
GCS_COMPID = 190
REL = mavlink2.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT
CUSTOM = float(mavlink2.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED)


class _Gcs(asyncio.DatagramProtocol):
    """A minimal GCS on a raw UDP socket: packs with pymavlink, records what arrives."""

    def __init__(self) -> None:
        self.mav = mavlink2.MAVLink(None, srcSystem=GCS_SYSID, srcComponent=GCS_COMPID)
        self._rx = mavlink2.MAVLink(None)
        self._rx.robust_parsing = True
        self.msgs: list[tuple[float, Any]] = []
        self.transport: asyncio.DatagramTransport | None = None
        self.arrived = asyncio.Event()

    def connection_made(self, transport: asyncio.BaseTransport) -> None:
        self.transport = cast(asyncio.DatagramTransport, transport)

    def datagram_received(self, data: bytes, addr: Any) -> None:
        now = asyncio.get_running_loop().time()
        for msg in self._rx.parse_buffer(data) or []:
            if msg.get_type() != "BAD_DATA":
                self.msgs.append((now, msg))
        self.arrived.set()

    def send(self, msg: Any) -> None:
        assert self.transport is not None
        self.transport.sendto(msg.pack(self.mav))

    def send_raw(self, data: bytes) -> None:
        assert self.transport is not None
        self.transport.sendto(data)

    def of_type(self, kind: str) -> list[Any]:
        return [m for _, m in self.msgs if m.get_type() == kind]

    async def wait_for(self, pred: Callable[[Any], bool], timeout_s: float = 5.0, start: int = 0) -> Any:
        loop = asyncio.get_running_loop()
        deadline = loop.time() + timeout_s
        seen = start
        while True:
            for _, msg in self.msgs[seen:]:
                if pred(msg):
                    return msg
            seen = len(self.msgs)
            remaining = deadline - loop.time()
            if remaining <= 0:
                raise AssertionError("expected message did not arrive")
            self.arrived.clear()
            try:
                await asyncio.wait_for(self.arrived.wait(), timeout=remaining)
            except TimeoutError:
                pass


async def _connect(port: int) -> _Gcs:
    loop = asyncio.get_running_loop()
    _, gcs = await loop.create_datagram_endpoint(_Gcs, remote_addr=("127.0.0.1", port))
    gcs.send(mavlink2.MAVLink_heartbeat_message(6, 8, 0, 0, 0, 3))
    return gcs


def _command(cmd: int, *params: float, target: int = 1) -> Any:
    p = [*params, *([0.0] * (7 - len(params)))]
    return mavlink2.MAVLink_command_long_message(target, 1, cmd, 0, *p)


async def _command_acked(gcs: _Gcs, msg: Any, timeout_s: float = 5.0, tries: int = 10) -> Any:
    """Send a command until its COMMAND_ACK arrives (the link may be lossy)."""
    for _ in range(tries):
        start = len(gcs.msgs)
        gcs.send(msg)
        try:
            return await gcs.wait_for(
                lambda m: (
                    m.get_type() == "COMMAND_ACK" and m.command == msg.get_msgId()
                    if msg.get_type() == "SET_MODE"
                    else m.get_type() == "COMMAND_ACK" and m.command == msg.command
                ),
                timeout_s / tries,
                start=start,
            )
        except AssertionError:
            continue
    raise AssertionError("command never acknowledged")


async def _run_operation(gcs: _Gcs, client: MissionClient, op: Operation, timeout_s: float = 20.0) -> None:
    """Drive a sans-IO GCS operation over the UDP socket."""
    loop = asyncio.get_running_loop()
    t0 = loop.time()
    seen = len(gcs.msgs)
    for msg in client.start(op, 0.0):
        gcs.send(msg)
    while not op.done:
        now = loop.time() - t0
        assert now < timeout_s, "operation did not finish"
        for _, msg in gcs.msgs[seen:]:
            for out in client.on_message(msg, now):
                gcs.send(out)
        seen = len(gcs.msgs)
        deadline = client.next_deadline()
        if deadline is not None and now >= deadline:
            for out in client.on_timer(now):
                gcs.send(out)
        gcs.arrived.clear()
        try:
            await asyncio.wait_for(gcs.arrived.wait(), timeout=0.02)
        except TimeoutError:
            pass


def _items(fleet: SitlFleet) -> list[MissionItemInt]:
    frame = fleet.endpoints[0].sim.frame

    def nav(seq: int, x_m: float, y_m: float, command: int = 16, **kw: float) -> MissionItemInt:
        lat, lon = frame.to_wgs84(x_m, y_m)
        return MissionItemInt(seq=seq, frame=REL, command=command, x=round(lat * 1e7), y=round(lon * 1e7),
                              z=100.0, **kw)  # type: ignore[arg-type]  # fmt: skip

    return [
        nav(0, 0.0, 0.0),
        MissionItemInt(seq=1, frame=REL, command=mavlink2.MAV_CMD_NAV_TAKEOFF, z=100.0),
        nav(2, 1500.0, 0.0),
        nav(3, 1500.0, 1500.0, command=mavlink2.MAV_CMD_NAV_LOITER_UNLIM),
    ]


# --------------------------------------------------------------------------- telemetry


def test_heartbeat_identifies_each_vehicle_as_fixed_wing_arduplane() -> None:
    async def scenario() -> None:
        async with SitlFleet(n=2, base_port=0) as fleet:
            for index, port in enumerate(fleet.ports):
                gcs = await _connect(port)
                hb = await gcs.wait_for(lambda m: m.get_type() == "HEARTBEAT")
                assert hb.get_srcSystem() == index + 1 and hb.get_srcComponent() == 1
                assert hb.type == mavlink2.MAV_TYPE_FIXED_WING
                assert hb.autopilot == mavlink2.MAV_AUTOPILOT_ARDUPILOTMEGA
                assert hb.base_mode & mavlink2.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
                assert hb.custom_mode == FlightMode.MANUAL
                assert hb.get_msgbuf()[0] == 0xFD  # MAVLink 2 framing

    asyncio.run(scenario())


def test_vehicles_bind_consecutive_ports_from_base_port() -> None:
    async def scenario() -> None:
        rng = np.random.default_rng()
        for _ in range(20):
            base = int(rng.integers(20000, 60000))
            fleet = SitlFleet(n=3, base_port=base)
            try:
                await fleet.start()
            except OSError:
                continue
            try:
                assert fleet.ports == [base, base + 1, base + 2]
                gcs = await _connect(base + 2)
                hb = await gcs.wait_for(lambda m: m.get_type() == "HEARTBEAT")
                assert hb.get_srcSystem() == 3
            finally:
                await fleet.stop()
            return
        raise AssertionError("no free UDP port range found")

    asyncio.run(scenario())


def test_position_messages_arrive_at_about_the_configured_rate() -> None:
    async def scenario() -> None:
        async with SitlFleet(n=1, base_port=0, rate_hz=20.0) as fleet:
            gcs = await _connect(fleet.ports[0])
            await gcs.wait_for(lambda m: m.get_type() == "GLOBAL_POSITION_INT")
            start = len(gcs.msgs)
            await asyncio.sleep(2.0)
            window = [m for _, m in gcs.msgs[start:]]
            positions = [m for m in window if m.get_type() == "GLOBAL_POSITION_INT"]
            attitudes = [m for m in window if m.get_type() == "ATTITUDE"]
            heartbeats = [m for m in window if m.get_type() == "HEARTBEAT"]
            assert 25 <= len(positions) <= 55  # 20 Hz over 2 s, generous for a busy machine
            assert abs(len(attitudes) - len(positions)) <= 2
            assert 1 <= len(heartbeats) <= 3
            origin = fleet.options.origin
            assert positions[-1].lat == pytest.approx(origin.lat_deg * 1e7, abs=10)
            assert positions[-1].lon == pytest.approx(origin.lon_deg * 1e7, abs=10)
            assert positions[-1].alt == round(origin.alt_m * 1000)

    asyncio.run(scenario())


def test_gcs_address_option_sends_telemetry_before_hearing_from_the_gcs() -> None:
    async def scenario() -> None:
        loop = asyncio.get_running_loop()
        transport, gcs = await loop.create_datagram_endpoint(_Gcs, local_addr=("127.0.0.1", 0))
        port = transport.get_extra_info("sockname")[1]
        try:
            async with SitlFleet(n=2, base_port=0, gcs_address=("127.0.0.1", port)):
                await gcs.wait_for(lambda m: m.get_type() == "HEARTBEAT" and m.get_srcSystem() == 1)
                await gcs.wait_for(lambda m: m.get_type() == "HEARTBEAT" and m.get_srcSystem() == 2)
        finally:
            transport.close()

    asyncio.run(scenario())


def test_duplicate_fault_delivers_every_message_twice() -> None:
    async def scenario() -> None:
        async with SitlFleet(n=1, base_port=0, duplicate=1.0, seed=1) as fleet:
            gcs = await _connect(fleet.ports[0])
            await gcs.wait_for(lambda m: m.get_type() == "HEARTBEAT")
            await asyncio.sleep(0.5)
            seqs = [m.get_seq() for _, m in gcs.msgs]
            assert len(set(seqs)) > 5
            assert all(seqs.count(s) == 2 for s in set(seqs[:-1]))
            assert seqs[:-1:2] == seqs[1::2]  # each copy right after its original

    asyncio.run(scenario())


# --------------------------------------------------------------------------- robustness and commands


def test_garbage_and_truncated_datagrams_do_not_crash_the_vehicle() -> None:
    async def scenario() -> None:
        async with SitlFleet(n=1, base_port=0) as fleet:
            gcs = await _connect(fleet.ports[0])
            await gcs.wait_for(lambda m: m.get_type() == "HEARTBEAT")
            rng = np.random.default_rng(123)
            good = _command(mavlink2.MAV_CMD_COMPONENT_ARM_DISARM, 1.0).pack(gcs.mav)
            for _ in range(50):
                gcs.send_raw(rng.bytes(int(rng.integers(1, 300))))
            gcs.send_raw(good[: len(good) // 2])  # truncated
            corrupted = bytearray(good)
            corrupted[-1] ^= 0xFF  # bad CRC
            gcs.send_raw(bytes(corrupted))
            gcs.send_raw(b"\xfd" * 40)
            gcs.send_raw(b"")
            ack = await _command_acked(gcs, _command(mavlink2.MAV_CMD_COMPONENT_ARM_DISARM, 1.0))
            assert ack.result == mavlink2.MAV_RESULT_ACCEPTED
            endpoint = fleet.endpoints[0]
            assert endpoint.bad_datagrams >= 1
            assert endpoint.handler_errors == 0
            start = len(gcs.msgs)
            await gcs.wait_for(lambda m: m.get_type() == "HEARTBEAT", start=start)  # still alive

    asyncio.run(scenario())


def test_arming_is_refused_with_prearm_text_until_ready_then_accepted() -> None:
    async def scenario() -> None:
        async with SitlFleet(n=1, base_port=0, arm_ready_s=2.0, speedup=4.0) as fleet:
            gcs = await _connect(fleet.ports[0])
            arm = _command(mavlink2.MAV_CMD_COMPONENT_ARM_DISARM, 1.0)
            ack = await _command_acked(gcs, arm)
            assert ack.result == mavlink2.MAV_RESULT_TEMPORARILY_REJECTED
            assert (ack.target_system, ack.target_component) == (GCS_SYSID, GCS_COMPID)
            text = await gcs.wait_for(lambda m: m.get_type() == "STATUSTEXT" and m.text.startswith("PreArm:"))
            assert text.severity == mavlink2.MAV_SEVERITY_CRITICAL
            while fleet.endpoints[0].sim.time_s < 2.0:
                await asyncio.sleep(0.05)
            ack = await _command_acked(gcs, arm)
            assert ack.result == mavlink2.MAV_RESULT_ACCEPTED
            start = len(gcs.msgs)
            hb = await gcs.wait_for(lambda m: m.get_type() == "HEARTBEAT", start=start)
            assert hb.base_mode & mavlink2.MAV_MODE_FLAG_SAFETY_ARMED

    asyncio.run(scenario())


def test_mode_commands_are_acked_and_reported_in_the_heartbeat() -> None:
    async def scenario() -> None:
        start = StartState(airborne=True, altitude_m=100.0)
        async with SitlFleet(n=1, base_port=0, start=start) as fleet:
            gcs = await _connect(fleet.ports[0])
            ack = await _command_acked(gcs, _command(mavlink2.MAV_CMD_DO_SET_MODE, CUSTOM, FlightMode.GUIDED))
            assert ack.result == mavlink2.MAV_RESULT_ACCEPTED
            mark = len(gcs.msgs)
            await gcs.wait_for(lambda m: m.get_type() == "HEARTBEAT" and m.custom_mode == 15, start=mark)
            set_mode = mavlink2.MAVLink_set_mode_message(1, int(CUSTOM), FlightMode.RTL)
            ack = await _command_acked(gcs, set_mode)
            assert (ack.command, ack.result) == (
                mavlink2.MAVLINK_MSG_ID_SET_MODE,
                mavlink2.MAV_RESULT_ACCEPTED,
            )
            assert fleet.endpoints[0].sim.mode == FlightMode.RTL
            ack = await _command_acked(gcs, _command(mavlink2.MAV_CMD_DO_SET_MODE, CUSTOM, 99.0))
            assert ack.result == mavlink2.MAV_RESULT_DENIED
            ack = await _command_acked(gcs, _command(mavlink2.MAV_CMD_MISSION_START))
            assert ack.result == mavlink2.MAV_RESULT_DENIED  # no mission yet
            ack = await _command_acked(gcs, _command(mavlink2.MAV_CMD_DO_SET_MODE, CUSTOM, FlightMode.LOITER))
            assert ack.result == mavlink2.MAV_RESULT_ACCEPTED
            ack = await _command_acked(gcs, _command(mavlink2.MAV_CMD_NAV_RETURN_TO_LAUNCH))
            assert (
                ack.result == mavlink2.MAV_RESULT_ACCEPTED and fleet.endpoints[0].sim.mode == FlightMode.RTL
            )
            ack = await _command_acked(gcs, _command(mavlink2.MAV_CMD_REQUEST_MESSAGE, 148.0))
            assert ack.result == mavlink2.MAV_RESULT_ACCEPTED
            version = await gcs.wait_for(lambda m: m.get_type() == "AUTOPILOT_VERSION")
            assert version.capabilities & mavlink2.MAV_PROTOCOL_CAPABILITY_MISSION_INT
            mark = len(gcs.msgs)
            gcs.send(_command(mavlink2.MAV_CMD_COMPONENT_ARM_DISARM, 1.0, target=7))  # another vehicle's
            await asyncio.sleep(0.5)
            assert not [m for _, m in gcs.msgs[mark:] if m.get_type() == "COMMAND_ACK"]

    asyncio.run(scenario())


# --------------------------------------------------------------------------- missions


def test_mission_upload_over_a_lossy_link_then_the_vehicle_flies_it() -> None:
    async def scenario() -> None:
        async with SitlFleet(n=1, base_port=0, speedup=20.0, loss=0.1, latency_s=0.01, seed=4) as fleet:
            gcs = await _connect(fleet.ports[0])
            items = _items(fleet)
            client = MissionClient(target_system=1, config=TransferConfig(timeout_s=0.5, item_timeout_s=0.2,
                                                                          retries=10))  # fmt: skip
            upload = client.upload(items)
            await _run_operation(gcs, client, upload)
            assert upload.result == Result.SUCCESS
            endpoint = fleet.endpoints[0]
            assert [it.command for it in endpoint.sim.mission] == [it.command for it in items]
            assert endpoint.mission_server.mission(0) == endpoint.sim.mission
            assert (await _command_acked(gcs, _command(mavlink2.MAV_CMD_MISSION_START))).result == 0
            assert (
                await _command_acked(gcs, _command(mavlink2.MAV_CMD_COMPONENT_ARM_DISARM, 1.0))
            ).result == 0
            while endpoint.sim.current_seq != 3:
                await asyncio.sleep(0.05)
            assert endpoint.sim.airborne and endpoint.sim.mode == FlightMode.AUTO
            await gcs.wait_for(lambda m: m.get_type() == "MISSION_CURRENT" and m.seq == 3, timeout_s=10.0)
            reached = {m.seq for m in gcs.of_type("MISSION_ITEM_REACHED")}
            assert reached <= {1, 2}  # sent once each, so at 10 % loss either may be missing
            download = client.download()
            await _run_operation(gcs, client, download)
            assert download.outcome is not None and download.outcome.items == endpoint.sim.mission

    asyncio.run(scenario())


def test_mission_count_is_answered_no_space_during_boot() -> None:
    async def scenario() -> None:
        async with SitlFleet(
            n=1, base_port=0, boot_no_space_s=3.0, speedup=4.0, legacy_mission_request=True
        ) as fleet:
            gcs = await _connect(fleet.ports[0])
            client = MissionClient(target_system=1)
            first = client.upload(_items(fleet))
            await _run_operation(gcs, client, first)
            assert first.result == Result.NO_SPACE
            while fleet.endpoints[0].sim.time_s < 3.0:
                await asyncio.sleep(0.05)
            mark = len(gcs.msgs)
            second = client.upload(_items(fleet))
            await _run_operation(gcs, client, second)
            assert second.result == Result.SUCCESS
            assert gcs.of_type("MISSION_REQUEST")  # legacy requests, as older ArduPlane
            assert not [m for _, m in gcs.msgs[mark:] if m.get_type() == "MISSION_REQUEST_INT"]

    asyncio.run(scenario())


def test_mission_the_sim_cannot_fly_is_refused_and_the_old_one_kept() -> None:
    async def scenario() -> None:
        async with SitlFleet(n=1, base_port=0) as fleet:
            gcs = await _connect(fleet.ports[0])
            client = MissionClient(target_system=1)
            good = _items(fleet)
            ok = client.upload(good)
            await _run_operation(gcs, client, ok)
            assert ok.result == Result.SUCCESS
            bad = [good[0], MissionItemInt(seq=1, frame=mavlink2.MAV_FRAME_LOCAL_NED, command=16, x=10, y=10)]
            refused = client.upload(bad)
            await _run_operation(gcs, client, refused)
            assert refused.result == Result.UNSUPPORTED_FRAME
            endpoint = fleet.endpoints[0]
            assert len(endpoint.sim.mission) == len(good)
            assert endpoint.mission_server.mission(0) == endpoint.sim.mission

    asyncio.run(scenario())


def test_mission_set_current_is_answered_from_the_flying_sim() -> None:
    async def scenario() -> None:
        start = StartState(airborne=True, altitude_m=100.0)
        async with SitlFleet(n=1, base_port=0, start=start) as fleet:
            gcs = await _connect(fleet.ports[0])
            client = MissionClient(target_system=1)
            items = _items(fleet)
            upload = client.upload(items)
            await _run_operation(gcs, client, upload)
            assert fleet.endpoints[0].sim.current_seq == 2  # airborne: resume after takeoff
            op = client.set_current(3)
            await _run_operation(gcs, client, op)
            assert op.result == Result.SUCCESS
            assert fleet.endpoints[0].sim.current_seq == 3

    asyncio.run(scenario())


def test_detection_report_reaches_the_gcs_and_decodes_once() -> None:
    async def scenario() -> None:
        start = StartState(airborne=True, altitude_m=100.0)
        async with SitlFleet(n=1, base_port=0, start=start, targets=((150.0, 0.0),), speedup=2.0) as fleet:
            gcs = await _connect(fleet.ports[0])
            await gcs.wait_for(lambda m: m.get_type() == "NAMED_VALUE_INT", timeout_s=4.0)
            await asyncio.sleep(1.5)
            decoder = DetectionDecoder()
            reports = [r for _, m in gcs.msgs if (r := decoder.feed(m)) is not None]
            assert len(reports) == 1
            report = reports[0]
            lat, lon = fleet.endpoints[0].sim.frame.to_wgs84(150.0, 0.0)
            assert report.system_id == 1
            assert (report.lat_deg, report.lon_deg) == pytest.approx((lat, lon), abs=2e-7)
            assert (report.x_m, report.y_m) == (150.0, 0.0)
            assert len(gcs.of_type("NAMED_VALUE_INT")) >= 4  # the report is repeated

    asyncio.run(scenario())


# --------------------------------------------------------------------------- command line


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="mts-gcs")
    add_sitl_parser(parser.add_subparsers(dest="command", required=True))
    return parser


def test_cli_arguments_map_to_fleet_options() -> None:
    args = _parser().parse_args(
        "sitl --vehicles 2 --base-port 15000 --speedup 5 --loss 0.1 --latency-ms 40 --duplicate 0.02 "
        "--target 100,-200 --target 5,5 --origin 47.4,8.5,500 --seed 3 --rate-hz 4 "
        "--start 10,20,90 --legacy-mission-request --boot-no-space-s 2 --arm-ready-s 3".split()
    )
    assert args.func is run_sitl
    options = options_from_args(args)
    assert isinstance(options, SitlOptions)
    assert (options.speedup, options.loss, options.latency_s, options.duplicate) == (5.0, 0.1, 0.04, 0.02)
    assert options.targets == ((100.0, -200.0), (5.0, 5.0))
    assert (options.origin.lat_deg, options.origin.lon_deg, options.origin.alt_m) == (47.4, 8.5, 500.0)
    assert (options.seed, options.rate_hz, options.legacy_mission_request) == (3, 4.0, True)
    assert (options.boot_no_space_s, options.arm_ready_s) == (2.0, 3.0)
    assert (options.start.x_m, options.start.y_m) == (10.0, 20.0)
    assert options.start.heading_rad == pytest.approx(math.pi / 2)


@pytest.mark.parametrize(
    ("argv", "flag"),
    [
        ("--loss 1.5", "--loss"),
        ("--speedup 0", "--speedup"),
        ("--latency-ms -3", "--latency-ms"),
        ("--target 1", "--target"),
        ("--origin 95,0,0", "--origin"),
        ("--vehicles 0", "--vehicles"),
        ("--rate-hz nan", "--rate-hz"),
    ],
)
def test_cli_bad_values_exit_2_naming_the_flag(
    argv: str, flag: str, capsys: pytest.CaptureFixture[str]
) -> None:
    with pytest.raises(SystemExit) as info:
        _parser().parse_args(["sitl", *argv.split()])
    assert info.value.code == 2
    assert flag in capsys.readouterr().err


def test_cli_port_range_past_65535_exits_2(capsys: pytest.CaptureFixture[str]) -> None:
    args = _parser().parse_args(["sitl", "--vehicles", "3", "--base-port", "65534"])
    assert run_sitl(args) == 2
    assert "--base-port" in capsys.readouterr().err
