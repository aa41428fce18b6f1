"""Interoperability with MAVSDK 4.x (``mavsdk`` on PyPI, native binding) over real UDP on 127.0.0.1.

MAVSDK's ``MissionRaw`` plugin and our GCS (:func:`gcs.mission.transfer.upload` /
:func:`gcs.mission.transfer.download` over a :class:`gcs.link.connection.MavLink`) both talk to the
simulated ArduPlane of :mod:`sitl_stub`, and each must read back exactly what the
other wrote, field by field after float32 rounding (:func:`gcs.protocol.quantize_item`,
NaN equal to NaN).

MAVSDK connects as ``udpout://127.0.0.1:PORT``: it sends its GCS heartbeat first and
the stub answers the address it last heard from.  Only one GCS talks to a vehicle at
a time (the stub answers a single address), so the tests close one before opening
the other.

The module imports ``mavsdk`` unconditionally: without it these tests fail (collection
error), they are never skipped.
"""

from __future__ import annotations

import contextlib
import json
import math
from collections.abc import AsyncIterator, Sequence
from dataclasses import fields, replace
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from mavsdk.asyncio.plugins.mission_raw import MissionRawAsync
from mavsdk.plugins.mission_raw import MissionRawError, MissionRawResult
from pymavlink.dialects.v20 import ardupilotmega as mavlink2
from test_link import run, stop_fleet

from gcs.cli.mission import DEFAULT_ORIGIN
from gcs.files.plan import plan_to_dict
from gcs.files.scenario import parse_scenario
from gcs.geo.local_frame import LocalFrame
from gcs.link.connection import MavLink
from gcs.mission.from_plan import fence_from_plan, missions_from_plan
from gcs.mission.mavsdk_bridge import from_mavsdk, mavsdk_vehicle, to_mavsdk
from gcs.mission.options import MissionOptions
from gcs.mission.transfer import download, upload
from gcs.protocol import MissionItemInt, MissionType, Result, quantize_item
from planner.search import plan_mission
from sitl_stub.server import SitlFleet, SitlOptions

pytestmark = pytest.mark.timeout(60)

_LAT0_E7 = -353632620  # ArduPilot SITL home (CMAC)
_LON0_E7 = 1491652370
_HOME_ALT_M = 584.3
_FRAME_REL = mavlink2.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT
_DISCOVERY_TIMEOUT_S = 10.0
SCENARIO_DIR = Path(__file__).resolve().parents[1] / "scenarios"


# --------------------------------------------------------------------------- helpers


def mission_30(variant: int = 0) -> list[MissionItemInt]:
    """30 items: home, takeoff, 25 waypoints with a DO_CHANGE_SPEED among them, DO_CHANGE_SPEED, loiter.

    Float fields are deliberately not float32-exact (0.1, 30.7, ...) so the comparison
    exercises the wire rounding; a NaN yaw (``param4``, "keep heading") rides along.
    ``current`` is 1 on item 0 (MAVSDK refuses a list without exactly one current item).
    """
    items: list[MissionItemInt] = [
        MissionItemInt(seq=0, frame=mavlink2.MAV_FRAME_GLOBAL, command=mavlink2.MAV_CMD_NAV_WAYPOINT, current=1,
                       x=_LAT0_E7, y=_LON0_E7, z=_HOME_ALT_M),
        MissionItemInt(seq=1, frame=_FRAME_REL, command=mavlink2.MAV_CMD_NAV_TAKEOFF, param1=15.0,
                       x=_LAT0_E7 + 1_000, y=_LON0_E7 + 1_000, z=60.1 + variant),
    ]  # fmt: skip
    for k in range(26):
        seq = len(items)
        if k == 12:
            items.append(
                MissionItemInt(seq=seq, frame=_FRAME_REL, command=mavlink2.MAV_CMD_DO_CHANGE_SPEED,
                               param1=0.0, param2=21.3 + 0.1 * variant, param3=-1.0)
            )  # fmt: skip
            continue
        items.append(
            MissionItemInt(
                seq=seq, frame=_FRAME_REL, command=mavlink2.MAV_CMD_NAV_WAYPOINT,
                param2=30.7 + 0.1 * k, param4=math.nan if k % 5 == 0 else 0.1 * k,
                x=_LAT0_E7 + 4_500 * (k + 1) + 37 * variant, y=_LON0_E7 + (2_000 if k % 2 else -2_000) * (k + 1),
                z=100.0 + 0.3 * k,
            )
        )  # fmt: skip
    items.append(
        MissionItemInt(seq=len(items), frame=_FRAME_REL, command=mavlink2.MAV_CMD_DO_CHANGE_SPEED,
                       param1=0.0, param2=18.6, param3=-1.0)
    )  # fmt: skip
    items.append(
        MissionItemInt(seq=len(items), frame=_FRAME_REL, command=mavlink2.MAV_CMD_NAV_LOITER_UNLIM,
                       param3=80.7, x=_LAT0_E7 + 130_000, y=_LON0_E7, z=120.9)
    )  # fmt: skip
    assert len(items) == 30 and [it.seq for it in items] == list(range(30))
    return items


def _same(a: object, b: object) -> bool:
    if isinstance(a, float) and isinstance(b, float) and math.isnan(a) and math.isnan(b):
        return True
    return a == b


def differences(expected: Sequence[MissionItemInt], got: Sequence[MissionItemInt]) -> list[str]:
    """Every field that differs, as ``"item 3 param2: expected 30.7, got 30.8"`` (empty when identical)."""
    if len(expected) != len(got):
        return [f"count: expected {len(expected)} items, got {len(got)}"]
    out = []
    for i, (e, g) in enumerate(zip(expected, got, strict=True)):
        for f in fields(MissionItemInt):
            ev, gv = getattr(e, f.name), getattr(g, f.name)
            if not _same(ev, gv):
                out.append(f"item {i} {f.name}: expected {ev!r}, got {gv!r}")
    return out


def quantized(items: Sequence[MissionItemInt]) -> list[MissionItemInt]:
    return [quantize_item(it) for it in items]


@contextlib.asynccontextmanager
async def one_vehicle() -> AsyncIterator[SitlFleet]:
    fleet = SitlFleet(1, base_port=0, options=SitlOptions(seed=1))
    await fleet.start()
    try:
        yield fleet
    finally:
        await stop_fleet(fleet)


@contextlib.asynccontextmanager
async def mavsdk_mission_raw(port: int) -> AsyncIterator[MissionRawAsync]:
    """MAVSDK (ground-station configuration) connected to the stub vehicle on ``port``."""
    async with mavsdk_vehicle(f"udpout://127.0.0.1:{port}", timeout_s=_DISCOVERY_TIMEOUT_S) as vehicle:
        assert vehicle.system_id == 1
        yield vehicle.mission_raw


@contextlib.asynccontextmanager
async def our_link(port: int) -> AsyncIterator[MavLink]:
    async with MavLink(f"udp:127.0.0.1:{port}", name="vehicle-1") as link:
        await link.wait_heartbeat(5.0)
        yield link


@pytest.fixture(scope="module")
def real_plan() -> dict[str, Any]:
    """plan.json content planned for scenario 2 (obstacles): 2 segments of ACO_R, 3 iterations, seed 1."""
    raw = json.loads((SCENARIO_DIR / "scenario-2.json").read_text())
    raw["stop"] = {"mode": "segments", "segments": 2}
    raw["acor"]["iterations"] = 3
    scenario = parse_scenario(raw, base_dir=SCENARIO_DIR, source="scenario-2 (2 segments)")
    return plan_to_dict(plan_mission(scenario, "acor", np.random.default_rng(1), seed=1))


# --------------------------------------------------------------------------- tests


def test_mission_uploaded_by_mavsdk_is_stored_by_the_stub_field_by_field() -> None:
    sent = mission_30()

    async def main() -> None:
        async with one_vehicle() as fleet:
            async with mavsdk_mission_raw(fleet.ports[0]) as mission_raw:
                result = await mission_raw.upload_mission(to_mavsdk(sent))
            assert result == MissionRawResult.SUCCESS
            stored = fleet.endpoints[0].mission_server.mission()
            assert differences(quantized(sent), stored) == []
            assert differences(sent, stored) != []  # the values did go through float32 (non-vacuous check)
            # the simulated aircraft took the list too (not only the protocol machine)
            assert len(fleet.endpoints[0].sim.mission) == 30

    run(main)


def test_mission_uploaded_by_our_gcs_is_downloaded_identically_by_mavsdk() -> None:
    sent = mission_30(variant=1)

    async def main() -> None:
        async with one_vehicle() as fleet:
            async with our_link(fleet.ports[0]) as link:
                outcome = await upload(link, sent, timeout_s=20.0)
                assert outcome.result is Result.SUCCESS, outcome.detail
                ours = await download(link, timeout_s=20.0)
                assert ours.result is Result.SUCCESS, ours.detail
            async with mavsdk_mission_raw(fleet.ports[0]) as mission_raw:
                theirs = from_mavsdk(await mission_raw.download_mission())
        assert differences(quantized(sent), theirs) == []
        assert differences(list(ours.items), theirs) == []

    run(main)


def test_mission_uploaded_by_mavsdk_reads_back_identically_in_mavsdk_and_in_our_gcs() -> None:
    sent = mission_30(variant=2)

    async def main() -> None:
        async with one_vehicle() as fleet:
            async with mavsdk_mission_raw(fleet.ports[0]) as mission_raw:
                await mission_raw.upload_mission(to_mavsdk(sent))
                theirs = from_mavsdk(await mission_raw.download_mission())
            async with our_link(fleet.ports[0]) as link:
                ours = await download(link, timeout_s=20.0)
        assert ours.result is Result.SUCCESS, ours.detail
        assert differences(quantized(sent), theirs) == []
        assert differences(quantized(sent), list(ours.items)) == []

    run(main)


def test_mavsdk_refuses_a_mission_without_exactly_one_current_item_and_the_stub_keeps_the_old_one() -> None:
    """MAVSDK 4.1 checks ``current`` itself (CURRENT_INVALID) before sending anything.

    The ``current`` fields must sum to exactly 1; that is why :mod:`gcs.mission.build`
    puts ``current = 1`` on the home item (and on the first fence item), see the test
    with a real plan below.
    """
    first = mission_30()
    no_current = [replace(it, current=0) for it in mission_30(variant=3)]
    two_current = [replace(it, current=1 if it.seq in (0, 5) else 0) for it in mission_30(variant=3)]

    async def main() -> None:
        async with one_vehicle() as fleet:
            async with mavsdk_mission_raw(fleet.ports[0]) as mission_raw:
                await mission_raw.upload_mission(to_mavsdk(first))
                for bad in (no_current, two_current):
                    with pytest.raises(MissionRawError) as info:
                        await mission_raw.upload_mission(to_mavsdk(bad))
                    assert info.value.result == MissionRawResult.CURRENT_INVALID
            assert differences(quantized(first), fleet.endpoints[0].mission_server.mission()) == []

    run(main)


def test_mission_and_fence_built_from_a_real_plan_are_uploaded_by_mavsdk_as_is_and_downloaded_identically(
    real_plan: dict[str, Any],
) -> None:
    """MAVSDK takes ``gcs.mission.build``'s lists unchanged (one ``current`` item each, the first).

    The stub stores them field by field, still starts the mission at seq 1 (the home's
    ``current = 1`` does not make it fly home), and our download returns exactly what
    was built (float32-rounded), ``current`` included.
    """
    frame = LocalFrame(DEFAULT_ORIGIN)
    mission = missions_from_plan(real_plan, frame, MissionOptions())["follower_1"]
    fence = fence_from_plan(real_plan, frame)
    assert len(mission) > 30 and len(fence) > 30  # a real mission, and the obstacles' exclusion polygons

    async def main() -> None:
        async with one_vehicle() as fleet:
            async with mavsdk_mission_raw(fleet.ports[0]) as mission_raw:
                await mission_raw.upload_mission(to_mavsdk(mission))  # raises MissionRawError if refused
                await mission_raw.upload_geofence(to_mavsdk(fence))
            endpoint = fleet.endpoints[0]
            assert differences(quantized(mission), endpoint.mission_server.mission()) == []
            assert differences(quantized(fence), endpoint.mission_server.mission(MissionType.FENCE)) == []
            assert len(endpoint.sim.mission) == len(mission) and endpoint.sim.current_seq == 1
            async with our_link(fleet.ports[0]) as link:
                report = await link.wait_for(lambda m: m.get_type() == "MISSION_CURRENT", timeout_s=5.0)
                ours = await download(link, timeout_s=20.0)
                ours_fence = await download(link, mission_type=MissionType.FENCE, timeout_s=20.0)
        assert report.seq == 1
        assert ours.result is Result.SUCCESS, ours.detail
        assert ours_fence.result is Result.SUCCESS, ours_fence.detail
        assert differences(quantized(mission), list(ours.items)) == []
        assert differences(quantized(fence), list(ours_fence.items)) == []
        assert [it.current for it in ours.items] == [1] + [0] * (len(mission) - 1)

    run(main)
