"""gcs.link.connection: URLs, heartbeats, link state, robust parsing, subscribers, commands, tlog - over real sockets.

Also holds small helpers the other GCS-bridge tests import (``free_udp_port``,
``stop_fleet``, ``FakeVehicle``).
"""

from __future__ import annotations

import asyncio
import os
import socket
from collections.abc import Awaitable, Callable
from pathlib import Path
from typing import Any, cast

import numpy as np
import pytest

os.environ.setdefault("MAVLINK20", "1")
from pymavlink import mavutil  # noqa: E402
from pymavlink.dialects.v20 import ardupilotmega as mavlink2  # noqa: E402

from gcs.link.connection import LinkError, MavLink  # noqa: E402
from gcs.link.state import LinkState  # noqa: E402
from gcs.link.tlog import TlogWriter  # noqa: E402
from gcs.link.url import LinkUrl  # noqa: E402
from sitl_stub.server import SitlFleet  # noqa: E402

pytestmark = pytest.mark.timeout(60)


# --------------------------------------------------------------------------- helpers (shared)


def free_udp_port() -> int:
    """A UDP port on 127.0.0.1 that was free a moment ago (bind port 0, read it, close)."""
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


async def stop_fleet(fleet: SitlFleet) -> None:
    """``fleet.stop()``, re-sending the cancel until the task ends.

    On Python 3.11 ``asyncio.wait_for`` (used in ``SitlFleet._run``) swallows a
    cancel that arrives while its wake event is being set (a datagram landing
    in the same loop iteration), and ``stop()`` then waits forever.
    """
    task = fleet._task  # noqa: SLF001 (work-around, see docstring)
    stopping = asyncio.ensure_future(fleet.stop())
    while not stopping.done():
        await asyncio.sleep(0.05)
        if task is not None and not task.done():
            task.cancel()
    await stopping


def run(coro: Callable[[], Awaitable[None]]) -> None:
    asyncio.run(cast(Any, coro()))


class FakeVehicle(asyncio.DatagramProtocol):
    """A raw UDP 'autopilot': records what the GCS sends, sends what the test asks."""

    def __init__(self, system_id: int = 1) -> None:
        self.mav = mavlink2.MAVLink(None, srcSystem=system_id, srcComponent=1)
        self._rx = mavlink2.MAVLink(None)
        self._rx.robust_parsing = True
        self.msgs: list[Any] = []
        self.gcs: Any = None
        self.transport: asyncio.DatagramTransport | None = None
        self.on_message: Callable[[Any], None] | None = None

    def connection_made(self, transport: asyncio.BaseTransport) -> None:
        self.transport = cast(asyncio.DatagramTransport, transport)

    def datagram_received(self, data: bytes, addr: Any) -> None:
        self.gcs = addr
        for msg in self._rx.parse_buffer(data) or []:
            if msg.get_type() != "BAD_DATA":
                self.msgs.append(msg)
                if self.on_message is not None:
                    self.on_message(msg)

    @property
    def port(self) -> int:
        assert self.transport is not None
        return int(self.transport.get_extra_info("sockname")[1])

    def send(self, msg: Any) -> None:
        self.send_raw(msg.pack(self.mav))
        self.mav.seq = (self.mav.seq + 1) % 256

    def send_raw(self, data: bytes) -> None:
        assert self.transport is not None and self.gcs is not None, "the GCS has not spoken yet"
        self.transport.sendto(data, self.gcs)

    def heartbeat(self, custom_mode: int = 0, kind: int = mavlink2.MAV_TYPE_FIXED_WING,
                  autopilot: int = mavlink2.MAV_AUTOPILOT_ARDUPILOTMEGA) -> Any:  # fmt: skip
        return mavlink2.MAVLink_heartbeat_message(kind, autopilot, 1, custom_mode, 4, 3)

    def of_type(self, kind: str) -> list[Any]:
        return [m for m in self.msgs if m.get_type() == kind]

    async def wait_for(self, pred: Callable[[Any], bool], timeout_s: float = 5.0) -> Any:
        loop = asyncio.get_running_loop()
        deadline = loop.time() + timeout_s
        while loop.time() < deadline:
            for msg in self.msgs:
                if pred(msg):
                    return msg
            await asyncio.sleep(0.01)
        raise AssertionError("expected message did not arrive")


async def fake_vehicle(system_id: int = 1) -> FakeVehicle:
    loop = asyncio.get_running_loop()
    _, proto = await loop.create_datagram_endpoint(lambda: FakeVehicle(system_id), local_addr=("127.0.0.1", 0))
    return proto


class FakeClock:
    def __init__(self) -> None:
        self.t = 1000.0

    def __call__(self) -> float:
        return self.t


# --------------------------------------------------------------------------- URLs


@pytest.mark.parametrize(
    ("text", "scheme", "host", "port"),
    [
        ("udp:127.0.0.1:14550", "udp", "127.0.0.1", 14550),
        ("udpout:10.0.0.2:14551", "udp", "10.0.0.2", 14551),
        ("udpin:0.0.0.0:14550", "udpin", "0.0.0.0", 14550),
        ("udpin:127.0.0.1:0", "udpin", "127.0.0.1", 0),
        ("tcp:localhost:5770", "tcp", "localhost", 5770),
        ("TCP:[::1]:5760", "tcp", "::1", 5760),
    ],
)
def test_url_schemes_parse_to_host_and_port(text: str, scheme: str, host: str, port: int) -> None:
    url = LinkUrl.parse(text)
    assert (url.scheme, url.host, url.port) == (scheme, host, port)
    assert LinkUrl.parse(str(url)) == url


@pytest.mark.parametrize(
    "text",
    ["", "127.0.0.1:14550", "udp:14550", "udp::14550", "serial:/dev/ttyUSB0:57600", "udp:h:0", "udp:h:70000",
     "tcp:h:port"],
)  # fmt: skip
def test_bad_url_is_refused_naming_the_url(text: str) -> None:
    with pytest.raises(ValueError, match="^url: "):
        LinkUrl.parse(text)


def test_bad_constructor_values_are_refused_naming_the_field() -> None:
    with pytest.raises(ValueError, match="target_system"):
        MavLink("udp:127.0.0.1:14550", target_system=0)
    with pytest.raises(ValueError, match="lost_after_s"):
        MavLink("udp:127.0.0.1:14550", lost_after_s=0.0)
    with pytest.raises(ValueError, match="system_id"):
        MavLink("udp:127.0.0.1:14550", system_id=256)


# --------------------------------------------------------------------------- heartbeats and state


def test_gcs_sends_mavlink2_gcs_heartbeats_from_255_190_at_the_configured_period() -> None:
    async def scenario() -> None:
        vehicle = await fake_vehicle()
        async with MavLink(f"udp:127.0.0.1:{vehicle.port}", heartbeat_period_s=0.1):
            await asyncio.sleep(0.55)
        beats = vehicle.of_type("HEARTBEAT")
        assert 3 <= len(beats) <= 8
        hb = beats[0]
        assert (hb.get_srcSystem(), hb.get_srcComponent()) == (255, 190)
        assert hb.type == mavlink2.MAV_TYPE_GCS and hb.autopilot == mavlink2.MAV_AUTOPILOT_INVALID
        assert hb.get_msgbuf()[0] == mavlink2.PROTOCOL_MARKER_V2

    run(scenario)


def test_vehicle_heartbeat_brings_the_link_up_and_is_tracked() -> None:
    async def scenario() -> None:
        async with SitlFleet(n=2, base_port=0) as fleet:
            async with MavLink(f"udp:127.0.0.1:{fleet.ports[1]}") as link:
                assert link.state is LinkState.CONNECTING and link.target_system is None
                hb = await link.wait_heartbeat(5.0)
                assert link.state is LinkState.UP and link.is_up
                assert link.target_system == 2 == hb.system_id
                assert (hb.type, hb.autopilot) == (mavlink2.MAV_TYPE_FIXED_WING, mavlink2.MAV_AUTOPILOT_ARDUPILOTMEGA)
                assert hb.custom_mode == 0 and hb.mode_name == "MANUAL" and not hb.armed
            await asyncio.sleep(0.05)
            assert link.state is LinkState.CLOSED
            await stop_fleet(fleet)

    run(scenario)


def test_link_is_lost_after_3_s_without_heartbeat_and_regained_on_the_next_one() -> None:
    async def scenario() -> None:
        clock = FakeClock()
        vehicle = await fake_vehicle(system_id=7)
        changes: list[tuple[LinkState, LinkState]] = []
        async with MavLink(f"udp:127.0.0.1:{vehicle.port}", clock=clock) as link:
            link.add_state_listener(lambda old, new: changes.append((old, new)))
            await vehicle.wait_for(lambda m: m.get_type() == "HEARTBEAT")
            vehicle.send(vehicle.heartbeat())
            assert await link.wait_state(LinkState.UP, 2.0)
            clock.t += 2.9
            assert link.refresh_state() is LinkState.UP
            clock.t += 0.2  # 3.1 s since the heartbeat
            assert link.refresh_state() is LinkState.LOST
            vehicle.send(vehicle.heartbeat(custom_mode=10))
            assert await link.wait_state(LinkState.UP, 2.0)
            assert link.heartbeat is not None and link.heartbeat.mode_name == "AUTO"
            assert link.heartbeat.received_s == clock.t
        assert changes == [
            (LinkState.CONNECTING, LinkState.UP),
            (LinkState.UP, LinkState.LOST),
            (LinkState.LOST, LinkState.UP),
            (LinkState.UP, LinkState.CLOSED),
        ]

    run(scenario)


def test_heartbeats_of_other_gcs_and_of_other_systems_are_not_the_vehicle() -> None:
    async def scenario() -> None:
        vehicle = await fake_vehicle(system_id=3)
        other = mavlink2.MAVLink(None, srcSystem=4, srcComponent=1)
        async with MavLink(f"udp:127.0.0.1:{vehicle.port}", target_system=3) as link:
            await vehicle.wait_for(lambda m: m.get_type() == "HEARTBEAT")
            vehicle.send(vehicle.heartbeat(kind=mavlink2.MAV_TYPE_GCS, autopilot=mavlink2.MAV_AUTOPILOT_INVALID))
            vehicle.send_raw(vehicle.heartbeat().pack(other))  # an autopilot, but system 4
            await asyncio.sleep(0.2)
            assert link.state is LinkState.CONNECTING and link.heartbeat is None
            vehicle.send(vehicle.heartbeat())
            hb = await link.wait_heartbeat(2.0)
            assert hb.system_id == 3

    run(scenario)


def test_wait_heartbeat_times_out_with_a_link_error_naming_the_link() -> None:
    async def scenario() -> None:
        vehicle = await fake_vehicle()
        async with MavLink(f"udp:127.0.0.1:{vehicle.port}", name="leader") as link:
            with pytest.raises(LinkError, match="leader"):
                await link.wait_heartbeat(0.2)

    run(scenario)


# --------------------------------------------------------------------------- robustness


def test_garbage_truncated_and_foreign_datagrams_never_break_the_link() -> None:
    async def scenario() -> None:
        rng = np.random.default_rng(5)
        vehicle = await fake_vehicle()
        async with MavLink(f"udp:127.0.0.1:{vehicle.port}") as link:
            got: list[str] = []
            link.add_listener(lambda m: got.append(m.get_type()))
            await vehicle.wait_for(lambda m: m.get_type() == "HEARTBEAT")
            good = vehicle.heartbeat().pack(vehicle.mav)
            for _ in range(200):
                vehicle.send_raw(rng.integers(0, 256, size=int(rng.integers(1, 300)), dtype=np.uint8).tobytes())
            vehicle.send_raw(good[: len(good) // 2])  # truncated: must not swallow the next datagram
            vehicle.send_raw(b"\xfd" + rng.integers(0, 256, size=40, dtype=np.uint8).tobytes())
            vehicle.send_raw(mavlink2.MAVLink_mission_ack_message(255, 190, 0, 0).pack(vehicle.mav))
            vehicle.send_raw(good)
            hb = await link.wait_heartbeat(2.0)
            assert hb.system_id == 1
            assert "MISSION_ACK" in got and link.stats.bad_packets > 0
            assert link.is_up

    run(scenario)


# --------------------------------------------------------------------------- subscribers


def test_callbacks_and_queues_receive_incoming_messages_and_a_failing_callback_is_contained() -> None:
    async def scenario() -> None:
        vehicle = await fake_vehicle()
        async with MavLink(f"udp:127.0.0.1:{vehicle.port}") as link:
            seen: list[str] = []

            def broken(msg: Any) -> None:
                raise RuntimeError("listener bug")

            link.add_listener(broken)
            remove = link.add_listener(lambda m: seen.append(m.get_type()))
            with link.subscribe(types={"MISSION_ACK"}) as acks, link.subscribe() as everything:
                await vehicle.wait_for(lambda m: m.get_type() == "HEARTBEAT")
                vehicle.send(vehicle.heartbeat())
                vehicle.send(mavlink2.MAVLink_mission_ack_message(255, 190, 0, 0))
                ack = await acks.get(timeout_s=2.0)
                assert ack is not None and ack.get_type() == "MISSION_ACK"
                assert (await everything.get(timeout_s=1.0)).get_type() == "HEARTBEAT"
                assert (await everything.get(timeout_s=1.0)).get_type() == "MISSION_ACK"
                assert acks.queue.empty()
            assert seen == ["HEARTBEAT", "MISSION_ACK"]
            assert link.stats.listener_errors == 2
            remove()
            vehicle.send(vehicle.heartbeat())
            await asyncio.sleep(0.1)
            assert seen == ["HEARTBEAT", "MISSION_ACK"]
            assert await acks.get(timeout_s=0.05) is None  # closed: nothing more queued

    run(scenario)


# --------------------------------------------------------------------------- transports


def test_udpin_link_answers_the_vehicle_that_sends_to_it() -> None:
    async def scenario() -> None:
        async with MavLink("udpin:127.0.0.1:0") as link:
            port = link.local_address[1]
            async with SitlFleet(n=1, base_port=0, gcs_address=("127.0.0.1", port)) as fleet:
                hb = await link.wait_heartbeat(5.0)
                assert hb.system_id == 1
                ack = await link.set_mode("GUIDED")
                assert ack.accepted, ack
                await stop_fleet(fleet)

    run(scenario)


def test_tcp_link_reassembles_packets_split_across_reads_and_reconnects() -> None:
    async def scenario() -> None:
        vehicle_mav = mavlink2.MAVLink(None, srcSystem=1, srcComponent=1)
        heard: list[str] = []
        connections: list[asyncio.StreamWriter] = []

        async def serve(reader: asyncio.StreamReader, writer: asyncio.StreamWriter) -> None:
            connections.append(writer)
            parser = mavlink2.MAVLink(None)
            parser.robust_parsing = True
            packet = mavlink2.MAVLink_heartbeat_message(1, 3, 1, 12, 4, 3).pack(vehicle_mav)
            for byte in b"junk" + packet:  # one byte per write
                writer.write(bytes([byte]))
                await writer.drain()
                await asyncio.sleep(0)
            data = await reader.read(4096)
            heard.extend(m.get_type() for m in parser.parse_buffer(data) or [])
            if len(connections) == 1:
                writer.close()  # drop the first connection: the link must come back

        server = await asyncio.start_server(serve, "127.0.0.1", 0)
        port = server.sockets[0].getsockname()[1]
        async with server, MavLink(f"tcp:127.0.0.1:{port}") as link:
            hb = await link.wait_heartbeat(3.0)
            assert hb.mode_name == "LOITER"
            loop = asyncio.get_running_loop()
            deadline = loop.time() + 5.0
            while len(connections) < 2 and loop.time() < deadline:
                await asyncio.sleep(0.05)
            assert len(connections) == 2
            assert "HEARTBEAT" in heard
            for w in connections:
                w.close()

    run(scenario)


# --------------------------------------------------------------------------- commands


def test_set_mode_and_arm_return_the_vehicles_command_ack() -> None:
    async def scenario() -> None:
        async with SitlFleet(n=1, base_port=0, arm_ready_s=1000.0) as fleet:
            async with MavLink(f"udp:127.0.0.1:{fleet.ports[0]}") as link:
                await link.wait_heartbeat(5.0)
                ack = await link.set_mode("auto")
                assert ack.accepted and ack.command == mavlink2.MAV_CMD_DO_SET_MODE and ack.attempts == 1
                hb = await link.wait_for(lambda m: m.get_type() == "HEARTBEAT" and m.custom_mode == 10, 3.0)
                assert hb is not None and link.heartbeat is not None and link.heartbeat.mode_name == "AUTO"
                refused = await link.arm()
                assert not refused.accepted and refused.result_name == "TEMPORARILY_REJECTED"
                forced = await link.arm(force=True)
                assert forced.accepted
                armed = await link.wait_for(
                    lambda m: m.get_type() == "HEARTBEAT" and m.base_mode & mavlink2.MAV_MODE_FLAG_SAFETY_ARMED, 3.0
                )
                assert armed is not None and link.heartbeat is not None and link.heartbeat.armed
                with pytest.raises(ValueError, match="mode"):
                    await link.set_mode("WARP")
            await asyncio.sleep(0.05)
            await stop_fleet(fleet)

    run(scenario)


def test_unanswered_command_is_retried_then_reported_without_ack() -> None:
    async def scenario() -> None:
        vehicle = await fake_vehicle()
        async with MavLink(f"udp:127.0.0.1:{vehicle.port}") as link:
            with pytest.raises(LinkError, match="system id unknown"):
                await link.arm()
            await vehicle.wait_for(lambda m: m.get_type() == "HEARTBEAT")
            vehicle.send(vehicle.heartbeat())
            await link.wait_heartbeat(2.0)
            ack = await link.send_command_long(mavlink2.MAV_CMD_MISSION_START, (0, 0), timeout_s=0.05, retries=2)
            assert ack.result is None and ack.result_name == "NO_ACK" and ack.attempts == 3
            sent = vehicle.of_type("COMMAND_LONG")
            assert [m.confirmation for m in sent] == [0, 1, 2]
            assert all(m.target_system == 1 and m.command == mavlink2.MAV_CMD_MISSION_START for m in sent)

    run(scenario)


def test_in_progress_ack_waits_for_the_final_one() -> None:
    async def scenario() -> None:
        vehicle = await fake_vehicle()

        def answer(msg: Any) -> None:
            if msg.get_type() == "COMMAND_LONG":
                cmd = msg.command
                busy = mavlink2.MAV_RESULT_IN_PROGRESS
                loop = asyncio.get_running_loop()
                vehicle.send(mavlink2.MAVLink_command_ack_message(cmd, busy, 10, 0, 255, 190))
                loop.call_later(0.07, vehicle.send, mavlink2.MAVLink_command_ack_message(cmd, busy, 60, 0, 255, 190))
                loop.call_later(0.14, vehicle.send, mavlink2.MAVLink_command_ack_message(cmd, 0, 100, 0, 255, 190))

        async with MavLink(f"udp:127.0.0.1:{vehicle.port}", target_system=1) as link:
            await vehicle.wait_for(lambda m: m.get_type() == "HEARTBEAT")
            vehicle.on_message = answer
            ack = await link.send_command_long(mavlink2.MAV_CMD_DO_SET_MODE, (1, 10), timeout_s=0.1, retries=0)
            assert ack.accepted and ack.attempts == 1  # 0.14 s > timeout_s: the IN_PROGRESS answers extended it
            assert len(vehicle.of_type("COMMAND_LONG")) == 1

    run(scenario)


# --------------------------------------------------------------------------- tlog


def test_every_message_in_and_out_lands_in_the_tlog_readable_by_mavutil(tmp_path: Path) -> None:
    path = tmp_path / "logs" / "vehicle1.tlog"

    async def scenario() -> None:
        async with SitlFleet(n=1, base_port=0) as fleet:
            async with MavLink(f"udp:127.0.0.1:{fleet.ports[0]}", tlog=path) as link:
                await link.wait_heartbeat(5.0)
                assert (await link.set_mode("GUIDED")).accepted
                sent, received = link.stats.sent, link.stats.received
            assert link.tlog is None  # own writer closed
            await asyncio.sleep(0.05)
            await stop_fleet(fleet)
        counts.extend([sent, received])

    counts: list[int] = []
    run(scenario)
    mavutil.set_dialect("ardupilotmega")
    log = mavutil.mavlink_connection(str(path))
    msgs = []
    while (m := log.recv_msg()) is not None:
        msgs.append(m)
    log.close()
    assert len(msgs) == sum(counts)
    kinds = [(m.get_srcSystem(), m.get_type()) for m in msgs]
    assert (255, "HEARTBEAT") in kinds and (1, "HEARTBEAT") in kinds
    assert kinds.index((255, "COMMAND_LONG")) < kinds.index((1, "COMMAND_ACK"))
    stamps = [m._timestamp for m in msgs]
    assert stamps == sorted(stamps)


def test_a_shared_tlog_writer_is_left_open_for_its_owner(tmp_path: Path) -> None:
    async def scenario() -> None:
        vehicle = await fake_vehicle()
        with TlogWriter(tmp_path / "shared.tlog") as writer:
            async with MavLink(f"udp:127.0.0.1:{vehicle.port}", tlog=writer):
                await vehicle.wait_for(lambda m: m.get_type() == "HEARTBEAT")
            assert not writer.closed and writer.records >= 1

    run(scenario)
