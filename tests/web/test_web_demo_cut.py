"""``mts-gcs demo --cut-vehicle`` with the panel: the simulated fleet cuts one link once and the panel shows it.

Real uvicorn on 127.0.0.1, three simulated ArduPlanes over real UDP, a
``websockets`` client on ``/live`` (what the panel reads) and ``GET /events``.
The scenario is scenario 2 without its hidden target so the run cannot end
before the link comes back; the test aborts it then.
"""

from __future__ import annotations

import asyncio
import json
import time
from pathlib import Path
from typing import Any

import httpx
from websockets.asyncio.client import connect
from webtest_helpers import LiveServer, targetless_scenario2, wait_for

from web.fleet import LinkCut, SitlFleetProvider
from web.settings import Settings

CUT = LinkCut(vehicle=1, at_wall_s=0.5, duration_s=4.0)


async def _watch(url: str, until_s: float) -> tuple[list[dict[str, Any]], list[str]]:
    """Events and follower 1's link state in every frame, until the link is back after a cut (or ``until_s``)."""
    events: list[dict[str, Any]] = []
    states: list[str] = []
    t_end = time.monotonic() + until_s
    async with connect(url, open_timeout=10) as ws:
        while time.monotonic() < t_end:
            frame = json.loads(await asyncio.wait_for(ws.recv(), 10))
            events += frame["events"]
            states.append(next(v["link"] for v in frame["vehicles"] if v["name"] == "follower_1"))
            kinds = [(e["kind"], e["vehicle"]) for e in events]
            back = ("link_regained", "follower_1") in kinds and states[-1] == "up"  # table a tick behind the log
            if back or frame["run"]["phase"] in ("done", "failed"):
                break
    return events, states


def test_demo_link_cut_shows_in_the_live_stream_vehicle_table_and_event_log(tmp_path: Path) -> None:
    fleet = SitlFleetProvider(speedup=20.0, seed=1, cut=CUT)
    settings = Settings(runs_dir=tmp_path / "runs", run_figures=False)
    with LiveServer(settings, fleet) as srv, httpx.Client(base_url=srv.url, timeout=20) as http:
        assert http.get("/config").json()["fleet"]["link_cut"] == {
            "vehicle": "follower_1", "at_wall_s": 0.5, "duration_s": 4.0, "done": False}
        r = http.post("/scenarios", json=targetless_scenario2())
        assert r.status_code == 201, r.text
        r = http.post("/run", json={"scenario_id": r.json()["id"], "optimizer": "acor", "seed": 1})
        assert r.status_code == 202, r.text
        events, states = asyncio.run(_watch(srv.ws_url, 45.0))
        kinds = [(e["kind"], e["vehicle"]) for e in events]
        order = [k for k in kinds if k[0] in ("link_cut", "link_lost", "link_regained")]
        # the cut, then the run noticing the silence (3 s without heartbeat), then the link back
        assert order == [("link_cut", "follower_1"), ("link_lost", "follower_1"),
                         ("link_regained", "follower_1")], [(e["kind"], e["message"]) for e in events]
        t = {k: e["t_s"] for e in events if (k := e["kind"]) in ("link_cut", "link_lost", "link_regained")}
        assert 2.0 < t["link_lost"] - t["link_cut"] < 4.0 + 1.0
        assert 3.0 < t["link_regained"] - t["link_cut"] < 4.0 + 2.5
        # the vehicle table showed follower 1's link lost, and up before and after
        assert "lost" in states and states[-1] == "up" and states.index("lost") > states.index("up")
        # nobody else lost a link; the same events are in the REST event log
        assert not [k for k in kinds if k[0] in ("link_cut", "link_lost") and k[1] != "follower_1"]
        logged = [(e["kind"], e["vehicle"]) for e in http.get("/events", params={"limit": 1000}).json()["events"]]
        assert all(k in logged for k in order)
        assert http.get("/config").json()["fleet"]["link_cut"]["done"] is True
        assert http.post("/run/abort").status_code == 200
        done = wait_for(lambda: (s := http.get("/run").json())["phase"] in ("done", "failed") and s, 40, "the run end")
        assert done["error"] is None and done["found"] is False
