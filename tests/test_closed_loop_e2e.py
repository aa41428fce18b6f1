"""Closed-loop search end to end: GCS runner + 3 simulated ArduPlanes over real UDP on 127.0.0.1.

Every run here is in simulated time (:mod:`gcs.search.simtime`, ``run_demo(sim_time=True)``):
the stub, the links and the runner in lockstep on one virtual clock, so each outcome is the same
for its seed on a quiet or a loaded machine (``tests/test_simtime_e2e.py`` checks two runs agree).
The stub still runs at its speed-up (simulated seconds per loop second), so every timing keeps the
meaning it had on the wall clock; planning takes zero loop time.
"""

from __future__ import annotations

import asyncio
import json
import os
import socket
from pathlib import Path

import numpy as np
import pytest

os.environ.setdefault("MAVLINK20", "1")
from pymavlink import mavutil  # noqa: E402

from gcs.files.scenario import load_scenario  # noqa: E402
from gcs.geo.local_frame import GeoOrigin, LocalFrame  # noqa: E402
from gcs.link.connection import MavLink  # noqa: E402
from gcs.search import simtime  # noqa: E402
from gcs.search.demo import DemoOptions, demo, run_demo  # noqa: E402
from gcs.search.runner import RunError, RunOptions, SearchRun  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
#: hang guard of every run, in simulated (loop) seconds
LIMIT_S = 1200.0


def _scenario2():
    return load_scenario(ROOT / "scenarios" / "scenario-2.json")


def _assert_search_ok(summary: dict, d_lf: float) -> None:
    assert summary["found"], summary["end_reason"]
    assert sum(summary["obstacle_or_geofence_incursions"].values()) == 0
    # 0.15 d_LF on the wall clock; in simulated time 0.08 (measured 2.9 % loss-free, 1.6 % after a cut)
    assert summary["formation_from_telemetry"]["distance_error_m"]["p95"] < 0.08 * d_lf


def test_demo_scenario2_headless_finds_the_target_keeping_formation_and_flying_between_segments(tmp_path) -> None:
    sc = _scenario2()
    record, summary = run_demo(sc, tmp_path, RunOptions(seed=1), DemoOptions(speedup=50.0, seed=1), sim_time=True,
                              sim_limit_s=LIMIT_S)
    _assert_search_ok(summary, sc.formation_distance_m)
    assert summary["segments"] >= 2
    assert all(v == 0 for v in summary["mission_current_regressions"].values())
    assert not any(summary["loitered_before_end"].values())
    # the run directory keeps everything needed to understand or replay it
    for name in ("scenario.json", "summary.json", "events.json", "tracks.png", "formation_telemetry.png", "mass.png"):
        assert (tmp_path / name).is_file(), name
    assert len(list((tmp_path / "segments").glob("segment_*.json"))) == summary["segments"]
    sent = [e for e in json.loads((tmp_path / "events.json").read_text())
            if e["kind"] == "uploaded" and e["vehicle"] == "leader"]
    assert len(list((tmp_path / "missions").glob("leader_upload_*.plan"))) == len(sent) >= 1  # one per upload sent
    on_disk = json.loads((tmp_path / "summary.json").read_text())
    assert on_disk["found"] is True and on_disk["detection"]["vehicle"] in ("leader", "follower_1", "follower_2")
    for name in ("leader", "follower_1", "follower_2"):
        log = mavutil.mavlink_connection(str(tmp_path / "tlogs" / f"{name}.tlog"))
        n = 0
        while log.recv_match(type="GLOBAL_POSITION_INT") is not None:
            n += 1
        assert n >= len(record.vehicles[name].track.t_s) > 20


def test_demo_at_speedup_1_on_a_simulated_clock_keeps_formation_within_4_percent_of_d_lf(tmp_path) -> None:
    """Lockstep at real-time rates: 10 Hz reports of vehicle time, every GCS timing in vehicle seconds.

    Only a simulated clock makes this cheap (219 s of flight in ~17 s wall) and exact: on the wall
    clock the same run takes 4 minutes, and at a speed-up the GCS sees fewer reports per second of flight.
    """
    sc = _scenario2()
    _, summary = run_demo(sc, tmp_path, RunOptions(seed=1), DemoOptions(speedup=1.0, seed=1), sim_time=True,
                          sim_limit_s=3600.0)
    assert summary["found"], summary["end_reason"]
    assert summary["verdict"] == "found" and not any(summary["loitered_before_end"].values())
    assert sum(summary["obstacle_or_geofence_incursions"].values()) == 0
    assert all(v == 0 for v in summary["mission_current_regressions"].values())
    # the default slot law, told the stub's 1 s speed lag: 1.7 % (seeds 1-3: 1.7/1.3/1.9 %; the lag law 1.4/1.2/2.2 %)
    assert summary["formation_from_telemetry"]["distance_error_m"]["p95"] < 0.04 * sc.formation_distance_m


def _position_reports_in_tlog(path: Path) -> int:
    log = mavutil.mavlink_connection(str(path))
    n = 0
    while log.recv_match(type="GLOBAL_POSITION_INT") is not None:
        n += 1
    return n


def test_demo_with_10_percent_loss_and_a_5_s_link_cut_still_finds_the_target(tmp_path) -> None:
    sc = _scenario2()
    record, summary = run_demo(
        sc, tmp_path, RunOptions(seed=1),
        DemoOptions(speedup=50.0, seed=2, loss=0.10, cut_vehicle=2, cut_at_wall_s=0.2, cut_duration_s=5.0),
        sim_time=True, sim_limit_s=LIMIT_S,
    )
    # what the issue asks of this run: still found, the cut visible, the other tlogs complete (the
    # formation and incursion figures are reported in summary.json; under loss + cut they are not
    # held to the loss-free bounds: 5.7-16 % p95 over 5 runs on the wall clock, 1.7 % in simulated time,
    # so the bound is the wall clock's loss-free one, 0.15 d_LF, instead of 0.5)
    assert summary["found"], summary["end_reason"]
    assert summary["formation_from_telemetry"]["distance_error_m"]["p95"] < 0.15 * sc.formation_distance_m
    kinds = [(e["kind"], e["vehicle"]) for e in summary["link_events"]]
    assert ("link_lost", "follower_2") in kinds  # the cut is visible in summary.json
    assert not any(v in ("leader", "follower_1") for _, v in kinds)
    assert summary["formation_from_telemetry"]["samples_without_reports"] > 0
    # nothing lost in the other vehicles' tlogs: every received position report is logged
    for name in ("leader", "follower_1"):
        assert _position_reports_in_tlog(tmp_path / "tlogs" / f"{name}.tlog") >= len(record.vehicles[name].track.t_s)


def test_vehicle_whose_link_returns_is_resumed_and_the_search_still_finds_the_target(tmp_path) -> None:
    sc = _scenario2()
    record, summary = run_demo(
        sc, tmp_path, RunOptions(seed=1),
        DemoOptions(speedup=15.0, seed=3, cut_vehicle=1, cut_at_wall_s=1.0, cut_duration_s=5.0),
        sim_time=True, sim_limit_s=LIMIT_S,
    )
    _assert_search_ok(summary, sc.formation_distance_m)
    kinds = [(e["kind"], e["vehicle"]) for e in summary["link_events"]]
    assert ("link_lost", "follower_1") in kinds and ("link_regained", "follower_1") in kinds
    lost = next(e["wall_s"] for e in summary["link_events"] if e["kind"] == "link_lost")
    back = next(e["wall_s"] for e in summary["link_events"] if e["kind"] == "link_regained")
    # cut 5 s = lost after 3 s of silence, back at the first heartbeat after it ends (was 0 .. 5 s on the wall clock)
    assert 1.9 < back - lost < 3.0
    # the vehicle kept flying and reported again after its link came back
    assert max(record.vehicles["follower_1"].track.t_s) > record.search_start_s + 1.2 * 15.0 * 6.0 * 0.5


def test_cancelled_run_tells_vehicles_to_loiter_and_writes_summary_with_found_false(tmp_path) -> None:
    sc = _scenario2()

    async def main() -> None:
        task = asyncio.ensure_future(demo(sc, tmp_path, RunOptions(seed=1), DemoOptions(speedup=20.0)))
        await asyncio.sleep(6.0)  # simulated seconds
        task.cancel()
        with pytest.raises(asyncio.CancelledError):
            await task

    simtime.run(main(), limit_s=LIMIT_S)
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["found"] is False
    assert summary["end_reason"] == "cancelled by the operator"
    events = json.loads((tmp_path / "events.json").read_text())
    assert any("LOITER" in e["message"] for e in events)


def test_fly_refuses_a_vehicle_that_is_not_a_fixed_wing_ardupilot(tmp_path) -> None:
    from pymavlink.dialects.v20 import ardupilotmega as mavlink2

    sc = _scenario2()

    async def main() -> str:
        socks = [socket.socket(socket.AF_INET, socket.SOCK_DGRAM) for _ in range(3)]
        for s in socks:
            s.bind(("127.0.0.1", 0))
            s.setblocking(False)
        ports = [s.getsockname()[1] for s in socks]
        links = [MavLink(f"udp:127.0.0.1:{p}", name=n) for p, n in zip(ports, ("leader", "follower_1", "follower_2"), strict=True)]
        mav = mavlink2.MAVLink(None, srcSystem=7, srcComponent=1)
        hb = mav.heartbeat_encode(mavlink2.MAV_TYPE_QUADROTOR, mavlink2.MAV_AUTOPILOT_PX4, 0, 0, 0).pack(mav)

        async def fake_vehicles() -> None:
            while True:
                for s in socks:
                    try:
                        _, addr = s.recvfrom(4096)
                        s.sendto(hb, addr)
                    except BlockingIOError:
                        pass
                await asyncio.sleep(0.05)

        feeder = asyncio.ensure_future(fake_vehicles())
        try:
            for link in links:
                await link.open()
            run = SearchRun(sc, links, LocalFrame(GeoOrigin(-35.36, 149.16, 584.0)),
                            RunOptions(heartbeat_timeout_s=5.0))
            with pytest.raises(RunError) as info:
                await run.run()
            return str(info.value)
        finally:
            feeder.cancel()
            for link in links:
                await link.close()
            for s in socks:
                s.close()

    msg = simtime.run(main(), limit_s=LIMIT_S)
    assert "fixed-wing ArduPilot" in msg and "type 2" in msg and "leader" in msg


def test_vehicles_that_run_out_of_uploaded_segments_hold_then_fly_on_without_going_back(tmp_path) -> None:
    """No look-ahead at a high speed-up: vehicles reach their final loiter before the next segment.

    The appended mission must take them on from where they hold (the old loiter's item becomes a
    waypoint, the autopilot keeps its index, the GCS sets the rejoin item), never back along the
    mission (before the fix the followers flew back to the search start, ~10 km from the leader).
    The holds themselves still break the formation (vehicles several km apart) and can touch the
    confidence areas (README, known gaps), so only the absence of a return is asserted here.
    """
    sc = _scenario2()
    dry = RunOptions(seed=4, lookahead_segments=1, lookahead_s=0.0, lookahead_cycles=0.0)
    # 10 ms of radio latency makes every upload of the growing mission take seconds of loop time: the
    # vehicles reach their final loiter before the next segment is on board (planning takes none)
    record, summary = run_demo(sc, tmp_path, dry, DemoOptions(speedup=200.0, seed=4, latency_ms=10.0,
                                                              lookahead_wall_s=0.0), sim_time=True, sim_limit_s=LIMIT_S)
    assert any(summary["loitered_before_end"].values()), "the look-ahead did not run dry: nothing was tested"
    assert summary["found"], summary["end_reason"]
    assert all(v == 0 for v in summary["mission_current_regressions"].values())
    assert any("rejoins its plan" in e.message for e in record.events)
    for name, v in record.vehicles.items():  # once at the ridge (x > 8 km), nobody heads back to the start
        x = np.asarray(v.track.x_m)
        past = np.flatnonzero(x > 8000.0)
        assert past.size and x[past[0]:].min() > 5000.0, name
