"""End to end over real UDP on 127.0.0.1: GCS links + transfer driver + fleet upload against simulated vehicles.

The lossy tests give the simulated vehicles a 0.05 s item re-request timer and
20 re-requests (``SitlOptions.transfer``): the MAVLink upload is stop-and-wait
and only the vehicle re-requests a lost item, so its timer, not the GCS, sets
the upload time.  With the stub's default (0.25 s, 5 re-requests) a 200-item
upload at 20 % loss each way takes ~28 s and the vehicle gives up about one
time in three.
"""

from __future__ import annotations

import asyncio
import math
import os
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
import pytest

os.environ.setdefault("MAVLINK20", "1")
from pymavlink import mavutil  # noqa: E402
from pymavlink.dialects.v20 import ardupilotmega as mavlink2  # noqa: E402
from test_link import FakeVehicle, fake_vehicle, free_udp_port, run, stop_fleet  # noqa: E402

from gcs.geo.local_frame import GeoOrigin, LocalFrame  # noqa: E402
from gcs.link.connection import MavLink  # noqa: E402
from gcs.link.state import LinkState  # noqa: E402
from gcs.mission.fence import build_fence  # noqa: E402
from gcs.mission.fleet_upload import upload_and_verify, upload_vehicle
from gcs.mission.transfer import client_for, download, run_operation, upload  # noqa: E402
from gcs.mission.upload_report import RetryPolicy, UploadProgress, VehicleStatus
from gcs.protocol import (  # noqa: E402
    MissionItemInt,
    MissionServer,
    MissionType,
    MissionUpload,
    Result,
    TransferConfig,
    quantize_item,
)
from sitl_stub.server import SitlFleet, SitlOptions  # noqa: E402

pytestmark = pytest.mark.timeout(120)

ORIGIN = GeoOrigin(-35.363262, 149.165237, 584.0)
#: A vehicle that re-requests a lost item after 0.05 s, 20 times (see the module docstring).
QUICK_VEHICLE = TransferConfig(timeout_s=0.5, item_timeout_s=0.05, retries=20)
LOSSY_UPLOAD = TransferConfig(timeout_s=0.5, item_timeout_s=0.05, retries=5)
LOSSY_DOWNLOAD = TransferConfig(timeout_s=0.5, item_timeout_s=0.05, retries=20)


def mission(n: int, variant: int = 0) -> list[MissionItemInt]:
    """Home, takeoff, then waypoints with a speed change every 10 items; floats not float32-exact."""
    items = [MissionItemInt(seq=0, frame=mavlink2.MAV_FRAME_GLOBAL, command=mavlink2.MAV_CMD_NAV_WAYPOINT,
                            x=-353632620, y=1491652370, z=584.0)]  # fmt: skip
    items.append(MissionItemInt(seq=1, frame=mavlink2.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
                                command=mavlink2.MAV_CMD_NAV_TAKEOFF, param1=15.0, x=-353632620,
                                y=1491652370, z=120.0))  # fmt: skip
    for seq in range(2, n):
        if seq % 10 == 0:
            items.append(MissionItemInt(seq=seq, frame=mavlink2.MAV_FRAME_MISSION,
                                        command=mavlink2.MAV_CMD_DO_CHANGE_SPEED, param2=20.0 + 0.1 * seq + variant,
                                        param3=-1.0))  # fmt: skip
        else:
            items.append(MissionItemInt(seq=seq, frame=mavlink2.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
                                        command=mavlink2.MAV_CMD_NAV_WAYPOINT, param2=60.3, param4=math.nan,
                                        x=-353632620 + 1711 * seq + 97 * variant, y=1491652370 + 1303 * seq,
                                        z=120.0 + 0.01 * seq))  # fmt: skip
    return items


def assert_identical(sent: Sequence[MissionItemInt], got: Sequence[MissionItemInt]) -> None:
    assert len(got) == len(sent)
    for want, have in zip(sent, got, strict=True):
        want = quantize_item(want)
        assert (want.seq, want.frame, want.command, want.x, want.y, want.z) == (
            have.seq, have.frame, have.command, have.x, have.y, have.z)  # fmt: skip
        for name in ("param1", "param2", "param3", "param4"):
            a, b = getattr(want, name), getattr(have, name)
            assert a == b or (math.isnan(a) and math.isnan(b)), (want.seq, name, a, b)


async def open_links(ports: Sequence[int], **kw: Any) -> list[MavLink]:
    links = [MavLink(f"udp:127.0.0.1:{p}", name=f"vehicle{i + 1}", **kw) for i, p in enumerate(ports)]
    for link in links:
        await link.open()
    return links


async def close_all(links: Sequence[MavLink], fleet: SitlFleet | None = None) -> None:
    for link in links:
        await link.close()
    if fleet is not None:
        await stop_fleet(fleet)


# --------------------------------------------------------------------------- three vehicles, 200 items


def test_three_vehicles_get_200_items_each_uploaded_and_verified_without_loss() -> None:
    async def scenario() -> None:
        async with SitlFleet(n=3, base_port=0) as fleet:
            links = await open_links(fleet.ports)
            missions = [mission(200, v) for v in range(3)]
            result = await upload_and_verify(links, missions, names=["leader", "follower_1", "follower_2"])
            assert result.ok, [v.summary() for v in result.vehicles]
            for i, v in enumerate(result.vehicles):
                assert v.status is VehicleStatus.SUCCESS and v.system_id == i + 1 and v.upload_retries == 0
                assert v.summary() == "Success: 200 mission items uploaded and verified"
                assert_identical(missions[i], v.downloaded_mission)
                assert_identical(missions[i], fleet.endpoints[i].mission_server.mission(0))
            await close_all(links, fleet)

    run(scenario)


def test_three_vehicles_get_200_items_each_through_20_percent_loss_both_ways_within_30_s() -> None:
    async def scenario() -> None:
        options = SitlOptions(loss=0.2, seed=11, transfer=QUICK_VEHICLE, rate_hz=2.0)
        async with SitlFleet(n=3, base_port=0, options=options) as fleet:
            links = await open_links(fleet.ports)
            missions = [mission(200, v) for v in range(3)]
            result = await upload_and_verify(
                links, missions, upload_config=LOSSY_UPLOAD, download_config=LOSSY_DOWNLOAD
            )
            assert result.ok, [v.summary() for v in result.vehicles]
            assert result.elapsed_s < 30.0
            for i, v in enumerate(result.vehicles):
                assert_identical(missions[i], v.downloaded_mission)
                assert_identical(missions[i], fleet.endpoints[i].mission_server.mission(0))
            await close_all(links, fleet)

    run(scenario)


def test_fifty_lossy_uploads_with_different_seeds_all_succeed() -> None:
    async def one(seed: int) -> tuple[bool, str]:
        options = SitlOptions(loss=0.2, seed=seed, transfer=QUICK_VEHICLE, rate_hz=1.0)
        async with SitlFleet(n=1, base_port=0, options=options) as fleet:
            (link,) = await open_links(fleet.ports)
            items = mission(30, seed)
            v = await upload_vehicle(link, items, upload_config=LOSSY_UPLOAD, download_config=LOSSY_DOWNLOAD)
            stored = fleet.endpoints[0].mission_server.mission(0)
            await close_all([link], fleet)
            same = len(stored) == 30 and all(
                quantize_item(a).x == b.x and quantize_item(a).param2 == b.param2
                for a, b in zip(items, stored, strict=True)
            )
            return v.ok and same, v.summary()

    async def scenario() -> None:
        outcomes: list[tuple[bool, str]] = []
        for batch in range(2):  # 25 vehicles at a time
            outcomes += await asyncio.gather(*(one(100 + 25 * batch + k) for k in range(25)))
        assert len(outcomes) == 50
        assert all(ok for ok, _ in outcomes), [s for ok, s in outcomes if not ok]

    run(scenario)


# --------------------------------------------------------------------------- interrupted uploads


def test_cancelled_upload_leaves_the_previous_mission_intact() -> None:
    async def scenario() -> None:
        async with SitlFleet(n=1, base_port=0) as fleet:
            (link,) = await open_links(fleet.ports)
            await link.wait_heartbeat(5.0)
            old = mission(50, 0)
            assert (await upload(link, old)).ok
            halfway = asyncio.Event()

            def on_progress(p: float) -> None:
                if p >= 0.5:
                    halfway.set()

            task = asyncio.ensure_future(upload(link, mission(200, 1), on_progress=on_progress))
            await asyncio.wait_for(halfway.wait(), 10.0)
            task.cancel()
            with pytest.raises(asyncio.CancelledError):
                await task
            await asyncio.sleep(0.1)
            server = fleet.endpoints[0].mission_server
            assert not server.receiving  # MISSION_ACK(CANCELLED) ended the vehicle's side at once
            got = await download(link)
            assert got.ok
            assert_identical(old, got.items)
            await close_all([link], fleet)

    run(scenario)


def test_gcs_vanishing_mid_upload_leaves_the_previous_mission_intact() -> None:
    async def scenario() -> None:
        async with SitlFleet(n=1, base_port=0) as fleet:
            (link,) = await open_links(fleet.ports)
            await link.wait_heartbeat(5.0)
            old = mission(40, 0)
            assert (await upload(link, old)).ok
            op = client_for(link).upload(mission(200, 2))
            task = asyncio.ensure_future(run_operation(link, op))
            while op.progress < 0.3:
                await asyncio.sleep(0.005)
            await link.close()  # the GCS disappears: no cancel is sent
            with pytest.raises(asyncio.CancelledError):
                task.cancel()
                await task
            server = fleet.endpoints[0].mission_server
            assert server.receiving  # the vehicle still waits for the next item
            (again,) = await open_links(fleet.ports)  # a new GCS session
            await again.wait_heartbeat(5.0)
            got = await download(again)
            assert got.ok
            assert_identical(old, got.items)
            await asyncio.sleep(2.0)  # item_timeout 0.25 s x (5 + 1): the vehicle gives up
            assert not server.receiving
            assert_identical(old, server.mission(0))
            await close_all([again], fleet)

    run(scenario)


# --------------------------------------------------------------------------- vehicle quirks


def test_no_space_at_boot_is_retried_with_exponential_backoff_until_accepted() -> None:
    async def scenario() -> None:
        async with SitlFleet(n=1, base_port=0, boot_no_space_s=1.6) as fleet:
            (link,) = await open_links(fleet.ports)
            items = mission(20)
            v = await upload_vehicle(link, items, retry=RetryPolicy(initial_backoff_s=0.4, backoff_factor=2.0))
            assert v.ok, v.summary()
            uploads = [a for a in v.attempts if a.phase == "upload"]
            assert uploads[0].result is Result.NO_SPACE and uploads[-1].result is Result.SUCCESS
            waits = [a.backoff_s for a in uploads if a.result is Result.NO_SPACE]
            assert waits == [0.4 * 2.0**k for k in range(len(waits))]
            assert v.upload_retries == len(waits) >= 1
            assert "after no_space" in v.summary()
            assert_identical(items, v.downloaded_mission)
            await close_all([link], fleet)

    run(scenario)


def test_no_space_that_never_clears_is_reported_after_the_retry_budget() -> None:
    async def scenario() -> None:
        async with SitlFleet(n=1, base_port=0, boot_no_space_s=1000.0) as fleet:
            (link,) = await open_links(fleet.ports)
            retry = RetryPolicy(max_attempts=3, initial_backoff_s=0.05)
            v = await upload_vehicle(link, mission(10), retry=retry)
            assert v.status is VehicleStatus.NO_SPACE
            assert v.summary().startswith("NoSpace after 2 retries: ")
            assert "NO_SPACE" in v.detail
            assert [a.result for a in v.attempts] == [Result.NO_SPACE] * 3
            await close_all([link], fleet)

    run(scenario)


def test_vehicles_requesting_items_with_legacy_mission_request_accept_the_upload() -> None:
    async def scenario() -> None:
        async with SitlFleet(n=2, base_port=0, legacy_mission_request=True) as fleet:
            links = await open_links(fleet.ports)
            missions = [mission(60, 0), mission(60, 1)]
            result = await upload_and_verify(links, missions)
            assert result.ok, [v.summary() for v in result.vehicles]
            for i in range(2):
                assert_identical(missions[i], fleet.endpoints[i].mission_server.mission(0))
            await close_all(links, fleet)

    run(scenario)


def test_fence_is_uploaded_and_verified_after_the_mission() -> None:
    async def scenario() -> None:
        fence = build_fence(3000.0, 2000.0, [[[500.0, 500.0], [900.0, 500.0], [700.0, 900.0]]], LocalFrame(ORIGIN))
        async with SitlFleet(n=1, base_port=0) as fleet:
            (link,) = await open_links(fleet.ports)
            seen: list[UploadProgress] = []
            v = await upload_vehicle(link, mission(30), fence, on_progress=seen.append)
            assert v.ok, v.summary()
            assert v.fence_count == len(fence) > 0 and "fence items" in v.summary()
            assert_identical(fence, v.downloaded_fence)
            assert_identical(fence, fleet.endpoints[0].mission_server.mission(MissionType.FENCE))
            phases = [p.phase for p in seen]
            assert phases.index("upload mission") < phases.index("upload fence") < phases.index("download mission")
            assert seen[-1].phase == "done" and seen[-1].fraction == 1.0
            await close_all([link], fleet)

    run(scenario)


# --------------------------------------------------------------------------- link state


def test_link_is_lost_3_s_after_the_vehicle_stops_and_regained_when_it_restarts() -> None:
    async def scenario() -> None:
        port = free_udp_port()
        fleet = SitlFleet(n=1, base_port=port)
        await fleet.start()
        (link,) = await open_links([port])
        changes: list[tuple[float, LinkState]] = []
        link.add_state_listener(lambda old, new: changes.append((link.now(), new)))
        await link.wait_heartbeat(5.0)
        await stop_fleet(fleet)
        assert link.heartbeat is not None
        last = link.heartbeat.received_s
        assert await link.wait_state(LinkState.LOST, 6.0)
        lost_at = changes[-1][0]
        assert 3.0 <= lost_at - last <= 3.5
        await fleet.start()  # same port: the vehicle hears our heartbeats again and answers
        assert await link.wait_state(LinkState.UP, 5.0)
        assert [s for _, s in changes] == [LinkState.UP, LinkState.LOST, LinkState.UP]
        v = await upload_vehicle(link, mission(10))
        assert v.ok, v.summary()
        await close_all([link], fleet)

    run(scenario)


def test_silent_vehicle_is_reported_without_link() -> None:
    async def scenario() -> None:
        (link,) = await open_links([free_udp_port()])
        v = await upload_vehicle(link, mission(5), heartbeat_timeout_s=0.3)
        assert v.status is VehicleStatus.NO_LINK and not v.ok
        assert "no" in v.detail and str(link.url) in v.detail
        assert v.summary().startswith("NoLink: ")
        await close_all([link])

    run(scenario)


# --------------------------------------------------------------------------- scripted vehicles


class ScriptedVehicle:
    """A FakeVehicle running the real MissionServer, with hooks to misbehave."""

    def __init__(self, proto: FakeVehicle, *, answer_count: bool = True, drop_accepts: int = 0,
                 corrupt_download_z: bool = False) -> None:  # fmt: skip
        self.proto = proto
        self.server = MissionServer(system_id=1, component_id=1)
        self.answer_count = answer_count
        self.drop_accepts = drop_accepts  # how many MISSION_ACK(ACCEPTED) to lose
        self.corrupt_download_z = corrupt_download_z
        self.dropped_accepts = 0
        proto.on_message = self.on_message
        self._task = asyncio.ensure_future(self._heartbeats())

    async def _heartbeats(self) -> None:
        while True:
            if self.proto.gcs is not None:
                self.proto.send(self.proto.heartbeat())
            await asyncio.sleep(0.3)

    def on_message(self, msg: Any) -> None:
        if msg.get_type() == "MISSION_COUNT" and not self.answer_count:
            return
        for reply in self.server.on_message(msg, asyncio.get_running_loop().time()):
            kind = reply.get_type()
            if kind == "MISSION_ACK" and reply.type == 0 and self.dropped_accepts < self.drop_accepts:
                self.dropped_accepts += 1
                continue
            if kind == "MISSION_ITEM_INT" and self.corrupt_download_z and reply.seq == 3:
                reply.z += 1.0
            self.proto.send(reply)

    def stop(self) -> None:
        self._task.cancel()


async def scripted(**kw: Any) -> tuple[ScriptedVehicle, MavLink]:
    proto = await fake_vehicle()
    link = MavLink(f"udp:127.0.0.1:{proto.port}")
    await link.open()
    await proto.wait_for(lambda m: m.get_type() == "HEARTBEAT")
    return ScriptedVehicle(proto, **kw), link


def test_lost_final_ack_is_recovered_by_re_sending_the_last_item_without_a_download() -> None:
    async def scenario() -> None:
        vehicle, link = await scripted(drop_accepts=1)
        items = mission(25)
        v = await upload_vehicle(link, items, upload_config=TransferConfig(timeout_s=0.1, retries=2))
        assert v.ok, v.summary()
        assert vehicle.dropped_accepts == 1
        assert [(a.phase, a.result) for a in v.attempts] == [("upload", Result.SUCCESS), ("download", Result.SUCCESS)]
        assert "final MISSION_ACK" not in v.summary()  # no settling download needed
        assert len(vehicle.proto.of_type("MISSION_ITEM_INT")) == len(items) + 1  # the last item once more
        assert_identical(items, vehicle.server.mission(0))
        vehicle.stop()
        await link.close()

    run(scenario)


def test_lost_final_ack_is_settled_by_a_download_that_matches() -> None:
    async def scenario() -> None:
        vehicle, link = await scripted(drop_accepts=3)  # the ACK and both answers to the re-sent last item
        items = mission(25)
        # Fixed timers: exactly ``retries`` re-sends of the last item (adaptive ones re-send more often
        # within the same give-up time, and the fourth answer would get through).
        config = TransferConfig(timeout_s=0.1, retries=2, adaptive_timers=False)
        v = await upload_vehicle(link, items, upload_config=config)
        assert v.ok, v.summary()
        assert vehicle.dropped_accepts == 3
        first = v.attempts[0]
        assert (first.phase, first.result) == ("upload", Result.TIMEOUT)
        assert "final MISSION_ACK never came" in first.detail
        assert [a.phase for a in v.attempts] == ["upload", "download"]  # no second upload, no second download
        assert "final MISSION_ACK of the mission lost; the download matches" in v.summary()
        assert_identical(items, vehicle.server.mission(0))
        vehicle.stop()
        await link.close()

    run(scenario)


def test_vehicle_that_never_answers_mission_count_times_out_with_the_reason() -> None:
    async def scenario() -> None:
        vehicle, link = await scripted(answer_count=False)
        v = await upload_vehicle(
            link, mission(5), upload_config=TransferConfig(timeout_s=0.05, retries=1),
            retry=RetryPolicy(max_attempts=2, initial_backoff_s=0.05),
        )  # fmt: skip
        assert v.status is VehicleStatus.TIMEOUT
        assert v.summary().startswith("Timeout after 1 retry: ")
        assert "never requested an item after MISSION_COUNT" in v.detail
        counts = vehicle.proto.of_type("MISSION_COUNT")
        assert len(counts) == 4  # 2 attempts x (1 + 1 re-send)
        vehicle.stop()
        await link.close()

    run(scenario)


def test_a_changed_item_is_reported_as_a_mismatch_naming_item_and_field() -> None:
    async def scenario() -> None:
        vehicle, link = await scripted(corrupt_download_z=True)
        v = await upload_vehicle(link, mission(8))
        assert v.status is VehicleStatus.MISMATCH and not v.ok
        assert [(m.seq, m.field) for m in v.mismatches] == [(3, "z")]
        assert "mission item 3 z" in v.detail
        vehicle.stop()
        await link.close()

    run(scenario)


# --------------------------------------------------------------------------- the driver


def test_two_transfers_on_one_link_run_one_after_the_other() -> None:
    async def scenario() -> None:
        vehicle, link = await scripted()
        await link.wait_heartbeat(2.0)
        order: list[str] = []
        client = client_for(link)

        async def go(op: Any, tag: str) -> Result:
            outcome = await run_operation(link, op)
            order.append(tag)
            return outcome.result

        up = client.upload(mission(30))
        down = client.download()
        results = await asyncio.gather(go(up, "upload"), go(down, "download"))
        assert results == [Result.SUCCESS, Result.SUCCESS]
        assert order == ["upload", "download"]
        assert len(down.outcome.items if down.outcome else ()) == 30  # the download saw the finished upload
        with pytest.raises(ValueError, match="op"):
            await run_operation(link, up)
        vehicle.stop()
        await link.close()

    run(scenario)


def test_overall_timeout_cancels_the_transfer_on_the_wire() -> None:
    async def scenario() -> None:
        vehicle, link = await scripted(answer_count=False)
        await link.wait_heartbeat(2.0)
        op = client_for(link).upload(mission(5))
        outcome = await run_operation(link, op, timeout_s=0.2)
        assert outcome.result is Result.TIMEOUT and "0.2 s" in outcome.detail
        await asyncio.sleep(0.05)
        acks = vehicle.proto.of_type("MISSION_ACK")
        assert [a.type for a in acks] == [mavlink2.MAV_MISSION_OPERATION_CANCELLED]
        assert isinstance(op, MissionUpload) and op.result is Result.CANCELLED
        vehicle.stop()
        await link.close()

    run(scenario)


# --------------------------------------------------------------------------- tlog


def test_fleet_upload_tlogs_hold_the_whole_exchange_readable_by_mavutil(tmp_path: Path) -> None:
    async def scenario() -> None:
        async with SitlFleet(n=2, base_port=0) as fleet:
            links = [MavLink(f"udp:127.0.0.1:{p}", tlog=tmp_path / f"v{i + 1}.tlog") for i, p in enumerate(fleet.ports)]
            for link in links:
                await link.open()
            result = await upload_and_verify(links, [mission(40, 0), mission(40, 1)])
            assert result.ok
            await close_all(links, fleet)

    run(scenario)
    mavutil.set_dialect("ardupilotmega")
    for i in range(2):
        log = mavutil.mavlink_connection(str(tmp_path / f"v{i + 1}.tlog"))
        msgs = []
        while (m := log.recv_msg()) is not None:
            msgs.append(m)
        log.close()
        kinds = [(m.get_srcSystem(), m.get_type()) for m in msgs]
        first_count = kinds.index((255, "MISSION_COUNT"))
        accepted = [k for k, m in enumerate(msgs) if m.get_type() == "MISSION_ACK" and m.get_srcSystem() == i + 1]
        assert accepted and first_count < accepted[0]
        sent_items = [m for m in msgs if m.get_type() == "MISSION_ITEM_INT" and m.get_srcSystem() == 255]
        got_items = [m for m in msgs if m.get_type() == "MISSION_ITEM_INT" and m.get_srcSystem() == i + 1]
        assert [m.seq for m in sent_items] == list(range(40))
        # the verification download pipelines its requests with timers from the measured round trip: on a
        # loaded machine a request can time out and be sent again, and the vehicle answers it again
        assert sorted(set(m.seq for m in got_items)) == list(range(40)), [m.seq for m in got_items]
        stamps = np.array([m._timestamp for m in msgs])
        assert np.all(np.diff(stamps) >= 0)


def test_upload_and_pipelined_verify_over_a_lossy_stub_report_the_link_rtt_that_the_tlog_confirms(
    tmp_path: Path,
) -> None:
    """Adaptive timers and the download window over real UDP; the tlog replay gives a matching estimate."""
    from gcs.mission.transfer import link_rtt
    from gcs.mission.transfer_stats import transfer_stats

    async def scenario() -> None:
        options = SitlOptions(loss=0.1, seed=5, transfer=QUICK_VEHICLE, rate_hz=2.0)
        async with SitlFleet(n=1, base_port=0, options=options) as fleet:
            (link,) = await open_links(fleet.ports, tlog=tmp_path / "v.tlog")
            items = mission(60)
            seen: list[UploadProgress] = []
            v = await upload_vehicle(link, items, on_progress=seen.append)
            assert v.ok, v.summary()
            assert_identical(items, v.downloaded_mission)
            rtt = link_rtt(link)
            assert rtt.samples > 10 and rtt.srtt_s is not None
            assert v.rtt.startswith("srtt") and any(p.rtt.startswith("srtt") for p in seen)
            await close_all([link], fleet)
        stats = transfer_stats(tmp_path / "v.tlog")
        assert stats.received.get("MISSION_ITEM_INT", 0) >= len(items)  # the verification download
        assert stats.sent.get("MISSION_ITEM_INT", 0) >= len(items)  # the upload
        assert stats.sent.get("MISSION_REQUEST_INT", 0) >= len(items)
        assert len(stats.samples_s) > 10 and stats.rtt.srtt_s is not None
        assert "round trips: median" in stats.summary()

    run(scenario)
