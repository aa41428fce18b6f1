"""Pipelined download on real ArduPlane SITL equals the mission just uploaded (issue 16).

One ArduPlane instance (speed-up 8) gets the scenario-1 plan's largest mission with the
default, RTT-adaptive transfer (upload push on: an ArduPilot heartbeat), then a download with
five ``MISSION_REQUEST_INT`` in flight must give back every item, in order, equal after
ArduPilot's documented normalisation (``gcs.mission.compare``; item 0 is its own home).

Skipped with one line naming ``MTS_ARDUPLANE`` without a binary (a failure under
``MTS_REQUIRE_ARDUPLANE=1``).  Timeouts are hang guards only; nothing asserts a duration.
"""

from __future__ import annotations

import asyncio
import os
import sys
from pathlib import Path

import pytest
from arduplane_sitl import CMAC, arduplane_fleet, require_binary

from gcs.link.connection import MavLink
from gcs.link.tlog import read_tlog
from gcs.mission.compare import compare_items
from gcs.mission.transfer import download, link_rtt, upload
from gcs.protocol import Result

os.environ.setdefault("MAVLINK20", "1")
pytestmark = pytest.mark.timeout(600)


def max_in_flight(tlog: Path) -> int:
    """Most MISSION_REQUEST_INT the GCS (system 255) had unanswered at once, from the tlog."""
    pending: set[int] = set()
    most = 0
    for record in read_tlog(tlog):
        msg = record.message
        if msg.get_type() == "MISSION_REQUEST_INT" and msg.get_srcSystem() == 255:
            pending.add(msg.seq)
            most = max(most, len(pending))
        elif msg.get_type() == "MISSION_ITEM_INT" and msg.get_srcSystem() != 255:
            pending.discard(msg.seq)
    return most


def test_pipelined_download_from_arduplane_equals_the_uploaded_scenario_mission(tmp_path: Path) -> None:
    require_binary()
    sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "benchmarks"))
    from arduplane_transfer import scenario_missions

    _, _, missions = scenario_missions()
    items = max(missions, key=len)
    assert len(items) > 300
    with arduplane_fleet([CMAC], speedup=8.0, ready=False) as fleet:
        fleet.wait_ready(prearm=False)

        async def scenario() -> None:
            link = MavLink(fleet.urls[0], name="arduplane", tlog=tmp_path / "arduplane.tlog")
            await link.open()
            try:
                await link.wait_heartbeat(30.0)
                up = await upload(link, items, timeout_s=120.0)
                assert up.result is Result.SUCCESS, up.detail
                down = await download(link, timeout_s=120.0)
                assert down.result is Result.SUCCESS, down.detail
                assert [it.seq for it in down.items] == list(range(len(items)))
                assert compare_items(items, down.items, compare_home=False) == ()
                assert link_rtt(link).samples > len(items)  # both transfers fed the link's estimate
            finally:
                await link.close()

        asyncio.run(scenario())
    assert max_in_flight(tmp_path / "arduplane.tlog") == 5  # the default window, really used
