"""Strangers on loopback (issue 14): a GCS link and a simulated vehicle hear only each other.

Every test runs real MAVLink 2 over real UDP sockets on 127.0.0.1: a simulated vehicle
(:class:`sitl_stub.server.SitlFleet`), the GCS's :class:`gcs.link.connection.MavLink` and a
stranger - a plain socket of its own, system id 66 or pretending to be the vehicle.  The
outcomes asserted hold at any machine speed: the stranger floods for the whole upload.
"""

from __future__ import annotations

import asyncio
import contextlib
import os
import socket
from collections.abc import Sequence

import pytest

os.environ.setdefault("MAVLINK20", "1")
from pymavlink.dialects.v20 import ardupilotmega as mavlink2  # noqa: E402
from test_link import free_udp_port, run, stop_fleet  # noqa: E402
from test_upload_e2e import mission  # noqa: E402

from gcs.link.connection import MavLink  # noqa: E402
from gcs.mission.fleet_upload import upload_and_verify  # noqa: E402
from sitl_stub.server import SitlFleet, SitlOptions  # noqa: E402
from sitl_stub.vehicle import FlightMode, StartState  # noqa: E402

pytestmark = pytest.mark.timeout(120)

#: MAV_CMD_COMPONENT_ARM_DISARM's force-disarm magic number.
FORCE_DISARM = 21196.0
#: A 13-byte MAVLink 2 frame with an id no dialect knows (pymavlink returns it as MAVLink_unknown).
UNKNOWN_ID_FRAME = bytes([0xFD, 1, 0, 0, 0, 1, 1, 0xEE, 0xEE, 0xEE, 0x00, 0x12, 0x34])


class Stranger:
    """Another process on loopback: its own UDP socket and its own pymavlink packer."""

    def __init__(self, system_id: int = 66, component_id: int = 190) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.setblocking(False)
        self.mav = mavlink2.MAVLink(None, srcSystem=system_id, srcComponent=component_id)

    def send(self, msg: object, port: int) -> None:
        self.sock.sendto(msg.pack(self.mav), ("127.0.0.1", port))  # type: ignore[attr-defined]

    def raw(self, data: bytes, port: int) -> None:
        self.sock.sendto(data, ("127.0.0.1", port))

    def close(self) -> None:
        self.sock.close()


async def flood(every_s: float, action: object) -> None:
    """Call ``action()`` every ``every_s`` seconds until cancelled."""
    while True:
        action()  # type: ignore[operator]
        await asyncio.sleep(every_s)


@contextlib.asynccontextmanager
async def flooding(every_s: float, action: object):  # type: ignore[no-untyped-def]
    task = asyncio.ensure_future(flood(every_s, action))
    try:
        yield task
    finally:
        task.cancel()
        with contextlib.suppress(asyncio.CancelledError):
            await task


def attacks(stranger: Stranger, port: int, target_system: int = 1) -> None:
    """The issue's attack: force-disarm, RTL (COMMAND_LONG and SET_MODE), clear the mission."""
    stranger.send(mavlink2.MAVLink_command_long_message(
        target_system, 1, mavlink2.MAV_CMD_COMPONENT_ARM_DISARM, 0, 0.0, FORCE_DISARM, 0, 0, 0, 0, 0), port)
    stranger.send(mavlink2.MAVLink_command_long_message(
        target_system, 1, mavlink2.MAV_CMD_DO_SET_MODE, 0, 1.0, float(FlightMode.RTL.value), 0, 0, 0, 0, 0), port)
    stranger.send(mavlink2.MAVLink_set_mode_message(target_system, 1, int(FlightMode.RTL.value)), port)
    stranger.send(mavlink2.MAVLink_mission_clear_all_message(target_system, 1, 0), port)


async def open_links(urls: Sequence[str]) -> list[MavLink]:
    links = [MavLink(u, name=f"vehicle{i + 1}") for i, u in enumerate(urls)]
    for link in links:
        await link.open()
    return links


def test_a_forged_mission_ack_denied_from_another_socket_does_not_fail_an_upload() -> None:
    async def scenario() -> None:
        fleet = SitlFleet(n=2, base_port=0)
        await fleet.start()
        stranger = Stranger(system_id=1, component_id=1)  # pretends to be vehicle 1
        links = await open_links([f"udp:127.0.0.1:{p}" for p in fleet.ports])
        try:
            ports = [int(link.local_address[1]) for link in links]
            denied = mavlink2.MAVLink_mission_ack_message

            def forge() -> None:
                for port in ports:
                    stranger.send(denied(255, 190, mavlink2.MAV_MISSION_DENIED, 0), port)

            async with flooding(0.005, forge):
                result = await upload_and_verify(links, [mission(60, 0), mission(60, 1)], names=["a", "b"])
            assert result.ok, [v.summary() for v in result.vehicles]
            assert all(link.stats.foreign > 0 for link in links)  # the forgeries arrived and were dropped
        finally:
            for link in links:
                await link.close()
            stranger.close()
            await stop_fleet(fleet)

    run(scenario)


def test_junk_and_unknown_id_frames_at_100_per_second_do_not_stop_an_upload() -> None:
    async def scenario() -> None:
        fleet = SitlFleet(n=1, base_port=0)
        await fleet.start()
        stranger = Stranger()
        links = await open_links([f"udp:127.0.0.1:{fleet.ports[0]}"])
        link, endpoint = links[0], fleet.endpoints[0]
        try:
            await link.wait_heartbeat(5.0)
            gcs_port = int(link.local_address[1])

            def junk() -> None:
                for port in (fleet.ports[0], gcs_port):
                    stranger.raw(UNKNOWN_ID_FRAME, port)
                    stranger.raw(b"\xfd\x09\x00\x00\x00\x42\x01\x00\x00\x00" + bytes(11), port)  # bad CRC

            async with flooding(0.01, junk):
                await asyncio.sleep(0.3)
                result = await upload_and_verify(links, [mission(80)], names=["leader"])
            assert result.ok, [v.summary() for v in result.vehicles]
            # the vehicle still streams to the GCS, never to the stranger, and counted the junk
            assert endpoint.last_address == ("127.0.0.1", gcs_port)
            assert endpoint.guard.unknown_frames >= 1 and link.stats.foreign >= 1  # udp: wrong address
            stranger.sock.settimeout(0.0)
            with contextlib.suppress(BlockingIOError):
                assert stranger.sock.recv(65536) == b"", "the vehicle answered the stranger"
        finally:
            await link.close()
            stranger.close()
            await stop_fleet(fleet)

    run(scenario)


async def _stranger_attacks_airborne_vehicle(known_gcs: bool) -> tuple[bool, FlightMode, int, int]:
    """Fly one vehicle in AUTO with a mission, let sysid 66 attack it; (armed, mode, items, foreign)."""
    gcs_port = free_udp_port()
    opts = SitlOptions(start=StartState(airborne=True, altitude_m=120.0),
                       gcs_address=("127.0.0.1", gcs_port) if known_gcs else None)  # fmt: skip
    fleet = SitlFleet(n=1, base_port=0, options=opts)
    await fleet.start()
    stranger = Stranger()
    url = f"udpin:127.0.0.1:{gcs_port}" if known_gcs else f"udp:127.0.0.1:{fleet.ports[0]}"
    link = (await open_links([url]))[0]
    ep = fleet.endpoints[0]
    try:
        await link.wait_heartbeat(5.0)
        result = await upload_and_verify([link], [mission(30)], names=["leader"])
        assert result.ok, [v.summary() for v in result.vehicles]
        assert (await link.set_mode("AUTO")).accepted
        assert ep.sim.armed and ep.sim.mode == FlightMode.AUTO
        for _ in range(20):
            attacks(stranger, fleet.ports[0])
            await asyncio.sleep(0.01)
        await asyncio.sleep(0.3)
        return ep.sim.armed, ep.sim.mode, len(ep.mission_server.mission(0)), ep.guard.foreign_datagrams
    finally:
        await link.close()
        stranger.close()
        await stop_fleet(fleet)


def test_a_stranger_with_sysid_66_changes_nothing_on_a_vehicle_that_knows_its_gcs() -> None:
    armed, mode, items, foreign = asyncio.run(_stranger_attacks_airborne_vehicle(known_gcs=True))
    assert armed and mode == FlightMode.AUTO and items == 30
    assert foreign >= 80  # 20 rounds of 4 frames, each dropped


def test_without_a_known_gcs_or_signing_the_same_stranger_is_obeyed() -> None:
    """The control: the attack itself works, so the test above does not pass vacuously."""
    armed, mode, items, _ = asyncio.run(_stranger_attacks_airborne_vehicle(known_gcs=False))
    assert not armed or mode != FlightMode.AUTO or items != 30


def test_a_udpin_link_learns_no_address_from_unknown_ids_and_bad_crcs_only_from_the_vehicles_heartbeat() -> None:
    async def scenario() -> None:
        stranger, vehicle = Stranger(), Stranger(system_id=1, component_id=1)
        async with MavLink("udpin:127.0.0.1:0") as link:
            port = int(link.local_address[1])
            for _ in range(20):
                stranger.raw(UNKNOWN_ID_FRAME, port)
                stranger.raw(b"\xfd\x09\x00\x00\x00\x42\x01\x00\x00\x00" + bytes(11), port)
                stranger.send(mavlink2.MAVLink_mission_ack_message(255, 190, mavlink2.MAV_MISSION_DENIED, 0), port)
            await asyncio.sleep(0.2)
            assert link.stats.received == 0 and link.state.value == "connecting"
            assert link.stats.bad_packets >= 40 and link.stats.foreign >= 20
            vehicle.send(mavlink2.MAVLink_heartbeat_message(
                mavlink2.MAV_TYPE_FIXED_WING, mavlink2.MAV_AUTOPILOT_ARDUPILOTMEGA, 0, 0, 0, 3), port)
            hb = await link.wait_heartbeat(2.0)
            assert hb.system_id == 1
            await asyncio.sleep(1.2)  # one GCS heartbeat period: it goes to the vehicle only
            vehicle.sock.settimeout(1.0)
            assert vehicle.sock.recv(65536)
            with contextlib.suppress(BlockingIOError):
                assert stranger.sock.recv(65536) == b"", "the GCS answered the stranger"
        stranger.close()
        vehicle.close()

    run(scenario)
