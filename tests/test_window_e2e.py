"""Rolling mission window and truthful verdict end to end: runner + 3 simulated ArduPlanes over UDP.

In simulated time (:mod:`gcs.search.simtime`): the fleet and the GCS share one clock, so the outcome
is the same for a seed whatever the machine's load.
"""

from __future__ import annotations

import asyncio
import json
import os
from pathlib import Path

os.environ.setdefault("MAVLINK20", "1")
from pymavlink import mavutil  # noqa: E402

import gcs.search.demo  # noqa: E402
from gcs.cli.main import main  # noqa: E402
from gcs.files.scenario import load_scenario  # noqa: E402
from gcs.search import simtime  # noqa: E402
from gcs.search.demo import DemoOptions, demo  # noqa: E402
from gcs.search.runner import RunOptions  # noqa: E402
from sitl_stub.server import SitlFleet  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
VEHICLES = ("leader", "follower_1", "follower_2")


def _mission_counts_sent(tlog: Path) -> list[int]:
    """``count`` of every MISSION list the GCS announced to the vehicle (MISSION_COUNT, from the tlog)."""
    log = mavutil.mavlink_connection(str(tlog))
    out = []
    while (m := log.recv_match(type="MISSION_COUNT")) is not None:
        if getattr(m, "mission_type", 0) == 0:
            out.append(int(m.count))
    return out


def test_small_capacity_rolls_the_window_several_times_without_no_space_or_regression_and_finds(tmp_path) -> None:
    sc = load_scenario(ROOT / "scenarios" / "scenario-2.json")
    cap = 60
    # a short look-ahead keeps the rest of the mission short, so the window can roll (the bridge needs the
    # flown part to be longer than the rest: capacity >= about 2 x rest + the new segment)
    opts = RunOptions(seed=1, max_mission_items=cap, lookahead_segments=1, lookahead_s=60.0)
    record, summary = simtime.run(demo(sc, tmp_path, opts, DemoOptions(speedup=30.0, seed=1, lookahead_wall_s=2.0)))
    assert summary["found"], summary["end_reason"]
    assert summary["verdict"] == "found", summary["verdict_reasons"]
    assert sum(summary["mission_window_rolls"].values()) >= 2
    events = json.loads((tmp_path / "events.json").read_text())
    events = events["events"] if isinstance(events, dict) else events
    assert not [e for e in events if "NO_SPACE" in e["message"] or "NoSpace" in e["message"]]
    for name in VEHICLES:
        counts = _mission_counts_sent(tmp_path / "tlogs" / f"{name}.tlog")
        assert counts and max(counts) <= cap, (name, counts)  # never more than the cap on the wire
        assert summary["mission_items_max"][name] <= cap
        assert summary["mission_current_regressions"][name] == 0
        assert not summary["loitered_before_end"][name]
        assert record.vehicles[name].seqmap.pending_base is None
    # the longest vehicle mission would have needed more than the cap without the window
    assert max(v.seqmap.base + len(v.mission) for v in record.vehicles.values()) > cap
    assert sum(summary["obstacle_or_geofence_incursions"].values()) == 0


def test_follower_cut_longer_than_the_link_loss_limit_makes_the_run_degraded_with_exit_3(tmp_path, capsys) -> None:
    rc = main(["demo", "--headless", "--sim-time", "--speedup", "40", "--seed", "1", "--run-dir", str(tmp_path),
               "--cut-vehicle", "2", "--cut-at-s", "0.2", "--cut-duration-s", "6", "--link-loss-limit-s", "1"])
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert rc == 3, capsys.readouterr().out
    assert summary["verdict"] == "degraded"
    assert any(r.startswith("follower_2: link lost for") for r in summary["verdict_reasons"])
    assert summary["link_lost_max_s"]["follower_2"] > 1.0
    assert "DEGRADED" in capsys.readouterr().out


def _fleet_with(monkeypatch, setup) -> list:
    """Have ``demo`` start its simulated fleet through ``setup(fleet)`` (test-only hook); returns the fleets."""
    made: list = []

    class Fleet(SitlFleet):
        async def __aenter__(self) -> SitlFleet:
            out = await super().__aenter__()
            made.append(self)
            setup(self)
            return out

    monkeypatch.setattr(gcs.search.demo, "SitlFleet", Fleet)
    return made


def test_capacity_is_learned_from_no_space_after_a_smaller_upload_and_the_search_stays_under_it(
        tmp_path, monkeypatch) -> None:
    capacity = 45  # the vehicles' real capacity, unknown to the GCS (max_mission_items 300)

    def setup(fleet: SitlFleet) -> None:
        for e in fleet.endpoints:
            e.mission_server.max_items = capacity

    _fleet_with(monkeypatch, setup)
    sc = load_scenario(ROOT / "scenarios" / "scenario-2.json")
    opts = RunOptions(seed=1, lookahead_segments=1, lookahead_s=60.0)
    record, summary = simtime.run(demo(sc, tmp_path, opts, DemoOptions(speedup=30.0, seed=1, lookahead_wall_s=2.0)))
    assert summary["found"], summary["end_reason"]
    assert summary["verdict"] == "found", summary["verdict_reasons"]  # learning refusals are not failed uploads
    learned = {n: c for n, c in summary["mission_capacity_learned"].items() if c is not None}
    assert learned and all(c < 300 for c in learned.values())
    for name in VEHICLES:
        counts = _mission_counts_sent(tmp_path / "tlogs" / f"{name}.tlog")
        over = [k for k, c in enumerate(counts) if c > capacity]
        if name in learned:
            # a few refusals (bisection between the longest accepted and the shortest refused list),
            # then it stays under the capacity
            assert 1 <= len(over) <= 4, (name, counts)
            later = counts[over[-1] + 1:]  # none when the target was found right after the last refusal
            assert learned[name] <= capacity and all(c <= learned[name] for c in later), (name, counts)
        else:
            assert not over and max(counts) <= capacity
        assert summary["mission_current_regressions"][name] == 0
        assert summary["mission_items_max"][name] <= capacity
    assert not any(summary["loitered_before_end"].values())


def test_uploads_that_keep_failing_make_the_run_degraded(tmp_path, monkeypatch) -> None:
    fleets = _fleet_with(monkeypatch, lambda fleet: None)

    async def refuse_follower_2_later(run) -> None:
        while run.phase != "flying":
            await asyncio.sleep(0.02)
        fleets[0].endpoints[2].mission_server.no_space_until = 1e12  # every MISSION_COUNT refused from now on

    sc = load_scenario(ROOT / "scenarios" / "scenario-2.json")
    opts = RunOptions(seed=1, upload_attempts=2, upload_backoff_s=0.05, upload_failure_limit=2,
                      lookahead_segments=1, lookahead_s=60.0)  # short look-ahead: several uploads in flight

    async def go():
        def on_run(run) -> None:
            asyncio.ensure_future(refuse_follower_2_later(run))
        return await demo(sc, tmp_path, opts, DemoOptions(speedup=30.0, seed=1, lookahead_wall_s=2.0),
                          on_run=on_run)

    record, summary = simtime.run(go())
    assert summary["verdict"] == "degraded", (summary["verdict"], summary["end_reason"])
    assert summary["upload_failures_consecutive_max"]["follower_2"] >= 2
    assert any(r.startswith("follower_2: ") and "consecutive failed uploads" in r for r in summary["verdict_reasons"])
    assert summary["upload_failures_consecutive_max"]["leader"] == 0
