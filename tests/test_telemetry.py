"""Telemetry you can trust (issue 9): fix gating, receive-time pairing, bounded work, rate requests."""

from __future__ import annotations

import asyncio
import math
import os
import threading
from pathlib import Path
from typing import Any, cast

import numpy as np
import pytest

os.environ.setdefault("MAVLINK20", "1")
from pymavlink.dialects.v20 import ardupilotmega as mavlink2  # noqa: E402

from gcs.files.scenario import load_scenario  # noqa: E402
from gcs.geo.local_frame import GeoOrigin, LocalFrame  # noqa: E402
from gcs.link.commands import DATA_STREAM_OF, RateRequest  # noqa: E402
from gcs.link.connection import MavLink  # noqa: E402
from gcs.link.state import LinkState  # noqa: E402
from gcs.link.telemetry import DEFAULT_RATES_HZ, PositionFilter, RateMeter, step_points  # noqa: E402
from gcs.link.tlog import TlogWriter, read_tlog  # noqa: E402
from gcs.search.runner import RunOptions, SearchRun  # noqa: E402
from gcs.study.run_outputs import compute_summary  # noqa: E402
from gcs.study.tlog_metrics import tlog_formation  # noqa: E402
from sitl_stub.telemetry import detection_messages  # noqa: E402
from sitl_stub.vehicle import TargetDetected  # noqa: E402
from tests.test_link import fake_vehicle, run  # noqa: E402

pytestmark = pytest.mark.timeout(120)
ROOT = Path(__file__).resolve().parents[1]
ORIGIN = GeoOrigin(47.0, 8.0, 400.0)
FRAME = LocalFrame(ORIGIN)


def _to_local(lat: float, lon: float) -> tuple[float, float]:
    x, y = FRAME.to_local(lat, lon)
    return float(x), float(y)


def _e7(x_m: float, y_m: float) -> tuple[int, int]:
    lat, lon = FRAME.to_wgs84(x_m, y_m)
    return int(round(float(lat) * 1e7)), int(round(float(lon) * 1e7))


# --------------------------------------------------------------------------- the filter (sans-IO)


def test_zero_position_is_never_accepted_whatever_the_fix() -> None:
    f = PositionFilter(_to_local)
    f.gps_raw(6)
    assert f.position(0, 0, 1000, 1.0, 1e9) is None
    assert f.position(3, -4, 1100, 1.1, 1e9) is None  # ~1e-7 deg: still ArduPlane's "no origin yet"
    assert f.rejected["zero"] == 2
    lat, lon = _e7(100.0, 200.0)
    rep = f.position(lat, lon, 1200, 1.2, 1e9)
    assert rep is not None and abs(rep.x_m - 100.0) < 0.05 and abs(rep.y_m - 200.0) < 0.05


def test_positions_count_only_while_the_last_gps_raw_int_says_3d_fix() -> None:
    f = PositionFilter(_to_local)
    lat, lon = _e7(0.0, 0.0)
    f.gps_raw(1)
    assert f.position(lat, lon, 1000, 1.0, 0.0) is None
    f.gps_raw(2)  # 2-D fix: not enough
    assert f.position(lat, lon, 1100, 1.1, 0.0) is None
    f.gps_raw(3)
    assert f.position(lat, lon, 1200, 1.2, 0.0) is not None
    f.gps_raw(0)  # fix lost in flight
    assert f.position(lat, lon, 1300, 1.3, 0.0) is None
    assert f.rejected["no_fix"] == 3


def test_vehicle_without_gps_raw_int_gets_non_zero_positions_after_the_grace_period() -> None:
    f = PositionFilter(_to_local, no_gps_grace_s=3.0)
    lat, lon = _e7(10.0, 10.0)
    accepted = [f.position(lat, lon, 10_000 + 100 * k, 1.0 + 0.1 * k, 0.0) is not None for k in range(40)]
    assert accepted.index(True) == 30  # 3.0 vehicle s after the first non-zero report
    assert all(accepted[30:]) and f.rejected["grace"] == 30


def test_reboot_continues_vehicle_time_and_asks_for_the_fix_again() -> None:
    f = PositionFilter(_to_local)
    lat, lon = _e7(0.0, 0.0)
    f.gps_raw(3)
    a = f.position(lat, lon, 500_000, 10.0, 0.0)
    assert a is not None and a.vehicle_s == 500.0
    assert f.position(lat, lon, 499_900, 10.1, 0.0) is None  # reordered packet, not a reboot
    assert f.rejected["stale"] == 1 and f.reboots == 0
    assert f.position(lat, lon, 2_000, 11.0, 0.0) is None  # rebooted: no fix known yet
    assert f.reboots == 1
    f.gps_raw(3)
    b = f.position(lat, lon, 3_000, 11.2, 0.0)
    assert b is not None and b.boot_s == 3.0 and b.vehicle_s == 503.0  # vehicle seconds go on


def test_a_teleport_starts_a_new_piece_of_track_and_is_not_flown() -> None:
    f = PositionFilter(_to_local, max_speed_m_s=100.0)
    f.gps_raw(3)
    reps = [f.position(*_e7(x, 0.0), 1000 * (k + 1), float(k), 0.0) for k, x in
            enumerate([0.0, 25.0, 50.0, 900_000.0, 900_025.0])]
    assert [r.joined for r in reps if r is not None] == [False, True, True, False, True]
    assert f.jumps == 1


def test_gps_time_comes_from_system_time_on_the_vehicles_own_clock() -> None:
    f = PositionFilter(_to_local)
    f.gps_raw(3)
    f.system_time(1_700_000_000_000_000, 20_000)
    rep = f.position(*_e7(0.0, 0.0), 25_000, 1.0, 0.0)
    assert rep is not None and rep.gps_unix_s == pytest.approx(1_700_000_005.0)


def test_rate_meter_gives_vehicle_and_wall_hz_on_a_sliding_window() -> None:
    m = RateMeter(window_s=2.0)
    for k in range(100):  # 1 Hz vehicle first, seen 8 times faster in wall time ...
        m.add(k * 0.125, float(k))
    assert m.vehicle_hz() == pytest.approx(1.0) and m.wall_hz() == pytest.approx(8.0)
    t0, v0 = 100 * 0.125, 100.0
    for k in range(400):  # ... then 10 Hz vehicle: the window forgets the old rate
        m.add(t0 + k * 0.0125, v0 + k * 0.1)
    assert m.vehicle_hz() == pytest.approx(10.0) and m.wall_hz() == pytest.approx(80.0)
    assert m.count == 500


def test_step_points_are_at_most_the_spacing_apart_and_end_on_the_report() -> None:
    pts = step_points(0.0, 0.0, 0.0, 95.0, 40.0)
    assert pts.shape == (3, 2) and pts[-1].tolist() == [0.0, 95.0]
    assert np.all(np.diff(np.r_[0.0, pts[:, 1]]) <= 40.0 + 1e-9)


# --------------------------------------------------------------------------- in the runner


class _Link:
    """What the runner reads of a link while delivering a message (stamps, clock)."""

    def __init__(self) -> None:
        self.last_rx_s = math.nan
        self.last_rx_unix_s = math.nan

        self.rate_requests: list[dict[str, float]] = []
        self.lost_after_s = 3.0
        self.transfer_lock = threading.Lock()  # like a real link: cannot be pickled

    def now(self) -> float:
        return self.last_rx_s

    async def request_message_rates(self, rates_hz: dict[str, float]) -> RateRequest:
        self.rate_requests.append(dict(rates_hz))
        return RateRequest(rates_hz, {n: "ACCEPTED" for n in rates_hz}, {})


def _runner() -> tuple[SearchRun, list[_Link]]:
    sc = load_scenario(ROOT / "scenarios" / "scenario-2.json")
    links = [_Link(), _Link(), _Link()]
    return SearchRun(sc, cast(list[MavLink], links), FRAME), links


def _gpi(x_m: float, y_m: float, boot_ms: int, vx_m_s: float = 0.0, vy_m_s: float = 0.0) -> Any:
    lat, lon = _e7(x_m, y_m) if (x_m, y_m) != (0.0, 0.0) else (0, 0)
    return mavlink2.MAVLink_global_position_int_message(boot_ms, lat, lon, 400_000, 0, int(vy_m_s * 100),
                                                        int(vx_m_s * 100), 0, 0)


def _feed(run: SearchRun, i: int, link: _Link, msg: Any, rx_s: float) -> None:
    link.last_rx_s, link.last_rx_unix_s = rx_s, 1.7e9 + rx_s
    run._listener(run.vehicles[i])(msg)


def test_work_per_report_is_bounded_even_after_zeros_and_a_teleport() -> None:
    """Counts the coverage points each report adds (not time): a 1000 km jump adds one, not 25,000."""
    run, links = _runner()
    v = run.vehicles[0]
    tel = v.telemetry
    assert tel is not None
    fix = mavlink2.MAVLink_gps_raw_int_message(0, 3, 0, 0, 0, 0, 0, 0, 0, 10)
    _feed(run, 0, links[0], fix, 0.0)
    spacing, vmax = run.opts.densify_m, tel.filter.max_speed_m_s
    bound = math.ceil(vmax * tel.filter.max_join_gap_s / spacing)
    added = []
    x = 5000.0
    for k in range(200):
        if k < 50:
            msg = _gpi(0.0, 0.0, 1000 + 100 * k)  # ArduPlane before its EKF origin
        elif k == 120:
            msg = _gpi(1_000_000.0, 0.0, 1000 + 100 * k)  # a 1000 km teleport in 0.1 s
        else:
            x += 2.3
            msg = _gpi(x if k < 120 else 1_000_000.0 + 2.3 * (k - 120), 3000.0, 1000 + 100 * k, vx_m_s=23.0)
        before = sum(p.shape[0] for p in tel.pending_points)
        _feed(run, 0, links[0], msg, 0.0125 * k)
        added.append(sum(p.shape[0] for p in tel.pending_points) - before)
        assert added[-1] <= bound
    assert sum(added[:50]) == 0 and tel.filter.rejected["zero"] == 50
    assert added[120] == 1 and max(added) <= 2  # 2.3 m steps at 40 m spacing: one point each
    assert len(v.track.t_s) == 150
    belief = run.belief_from_reports()
    assert np.count_nonzero(belief.values == 0) > np.count_nonzero(run.belief0.values == 0)
    assert tel.pending_points == [] and run.belief_from_reports() is belief  # nothing new: no work


def test_vehicle_states_and_the_rate_event_report_the_received_position_rate() -> None:
    run, links = _runner()
    v = run.vehicles[1]
    tel = v.telemetry
    assert tel is not None
    tel.requested_hz = {"GLOBAL_POSITION_INT": 10.0}
    tel.requested_at_rx_s = 0.0
    _feed(run, 1, links[1], mavlink2.MAVLink_gps_raw_int_message(0, 6, 0, 0, 0, 0, 0, 0, 0, 10), 0.0)
    for k in range(800):  # 10 Hz vehicle at speed-up 8 for 10 wall seconds
        _feed(run, 1, links[1], _gpi(100.0 + 2.9 * k, 100.0, 5000 + 100 * k, vx_m_s=23.0), 0.0125 * k)
    events = [e for e in run.record.events if e.kind == "telemetry"]
    assert len(events) == 1 and "10.0 Hz vehicle time (80.0 Hz wall)" in events[0].message
    d = tel.summary()
    assert d["position_rate_vehicle_hz"] == pytest.approx(10.0)
    assert d["position_rate_wall_hz"] == pytest.approx(80.0)
    assert d["positions_accepted"] == 800


def test_rates_are_asked_again_after_a_link_regain_and_after_a_reboot() -> None:
    async def scenario() -> None:
        sr, links = _runner()
        v = sr.vehicles[0]
        sr._state_listener(v)(LinkState.UP, LinkState.LOST)
        sr._state_listener(v)(LinkState.LOST, LinkState.UP)
        await asyncio.gather(*sr._rate_tasks)
        assert len(links[0].rate_requests) == 1 and links[0].rate_requests[0] == dict(DEFAULT_RATES_HZ)
        fix = mavlink2.MAVLink_gps_raw_int_message(0, 3, 0, 0, 0, 0, 0, 0, 0, 10)
        _feed(sr, 0, links[0], fix, 1.0)
        _feed(sr, 0, links[0], _gpi(100.0, 100.0, 600_000), 1.1)
        _feed(sr, 0, links[0], _gpi(100.0, 100.0, 3_000), 1.2)  # time_boot_ms went back: rebooted
        await asyncio.gather(*sr._rate_tasks)
        assert len(links[0].rate_requests) == 2
        tel = v.telemetry
        assert tel is not None and tel.requests == 2 and tel.request_results["GLOBAL_POSITION_INT"] == "ACCEPTED"
        assert any("rebooted" in e.message for e in sr.record.events)

    run(scenario)


def test_formation_is_paired_by_gcs_receive_time_not_by_each_autopilots_boot_clock() -> None:
    """The follower booted 51.6 s after the leader (as on a real fleet): its boot clock is 51.6 s behind."""
    run, links = _runner()
    d = run.scenario.formation_distance_m
    fix = mavlink2.MAVLink_gps_raw_int_message(0, 3, 0, 0, 0, 0, 0, 0, 0, 10)
    for i in range(3):
        _feed(run, i, links[i], fix, 0.0)
    speed = 23.0
    boot0 = {0: 200_000, 1: 200_000 - 51_600, 2: 200_000 - 20_000}
    lateral = {0: 0.0, 1: -d * math.sin(math.radians(60)), 2: d * math.sin(math.radians(60))}
    back = {0: 0.0, 1: d * math.cos(math.radians(60)), 2: d * math.cos(math.radians(60))}
    for k in range(1200):  # 10 Hz each, in the same GCS instants
        rx = 10.0 + 0.0125 * k
        for i in range(3):
            x = 3000.0 + speed * 0.1 * k - back[i]
            msg = _gpi(x, 8000.0 + lateral[i], boot0[i] + 100 * k, vx_m_s=speed)
            _feed(run, i, links[i], msg, rx + 0.001 * i)
    run.record.search_start_rx_s, run.record.search_end_rx_s = 10.5, 24.0
    s = compute_summary(run.record)
    form = s["formation_from_telemetry"]
    assert form["distance_error_pct_of_dLF"]["p95"] < 2.0
    assert abs(form["min_follower_separation_m"] - 2 * d * math.sin(math.radians(60))) < 0.03 * d
    assert s["flight_time_s"] == pytest.approx((24.0 - 10.5) * 8.0, rel=0.02)  # leader seconds, not wall
    tb = s["time_base"]
    assert tb["vehicle_s_per_wall_s"] == pytest.approx(8.0, rel=1e-3)
    assert tb["window_unix_s"][0] == pytest.approx(1.7e9 + 10.5, abs=0.02)
    assert s["telemetry"]["follower_1"]["positions_accepted"] == 1200
    assert s["telemetry"]["follower_1"]["clock_behind_leader_s"] == pytest.approx(51.6, abs=0.05)
    flown = s["flown_distance_m"]["leader"]
    assert flown == pytest.approx(speed * 0.1 * 1199, rel=1e-3)


def test_detection_time_is_counted_on_the_detecting_vehicles_own_clock() -> None:
    run, links = _runner()
    fix = mavlink2.MAVLink_gps_raw_int_message(0, 3, 0, 0, 0, 0, 0, 0, 0, 10)
    _feed(run, 2, links[2], fix, 0.0)
    for k in range(100):  # follower_2's boot clock starts at 30 s when the GCS clock reads 1 s
        _feed(run, 2, links[2], _gpi(1000.0 + 2.3 * k, 1000.0, 30_000 + 100 * k, vx_m_s=23.0), 1.0 + 0.0125 * k)
    run.record.search_start_rx_s = 1.0 + 0.0125 * 20  # AUTO when its clock read 32.0 s
    lat, lon = FRAME.to_wgs84(1200.0, 1000.0)
    found = TargetDetected(0, 1200.0, 1000.0, float(lat), float(lon), 39.0, 1200.0, 1000.0)  # its clock: 39 s
    for k, msg in enumerate(detection_messages(found)):
        _feed(run, 2, links[2], msg, 2.3 + 0.001 * k)
    det = run.record.detection
    assert det is not None and det["vehicle"] == "follower_2"
    assert det["search_time_s"] == pytest.approx(7.0, abs=1e-6)


# --------------------------------------------------------------------------- the link: stamps and rate requests


def test_the_stamp_listeners_see_is_the_one_written_in_the_tlog(tmp_path: Path) -> None:
    stamps: list[tuple[float, float]] = []
    path = tmp_path / "v.tlog"

    async def scenario() -> None:
        vehicle = await fake_vehicle()
        with TlogWriter(path) as writer:
            async with MavLink(f"udp:127.0.0.1:{vehicle.port}", tlog=writer) as link:
                link.add_listener(lambda m: stamps.append((link.last_rx_s, link.last_rx_unix_s))
                                  if m.get_type() == "GLOBAL_POSITION_INT" else None)
                await vehicle.wait_for(lambda m: m.get_type() == "HEARTBEAT")
                for k in range(5):
                    vehicle.send(_gpi(10.0 * k, 0.0, 1000 + 100 * k))
                    await asyncio.sleep(0.02)
                await asyncio.sleep(0.1)

    run(scenario)
    logged = [r.timestamp_s for r in read_tlog(path) if r.message.get_type() == "GLOBAL_POSITION_INT"]
    assert len(stamps) == 5 and logged == pytest.approx([u for _, u in stamps], abs=1e-6)
    assert all(b[0] >= a[0] for a, b in zip(stamps, stamps[1:], strict=False))  # monotonic link clock


def test_rates_refused_by_set_message_interval_fall_back_to_request_data_stream() -> None:
    async def scenario() -> None:
        vehicle = await fake_vehicle()

        def answer(msg: Any) -> None:
            if msg.get_type() == "COMMAND_LONG" and msg.command == mavlink2.MAV_CMD_SET_MESSAGE_INTERVAL:
                ok = int(msg.param1) == mavlink2.MAVLINK_MSG_ID_GLOBAL_POSITION_INT
                vehicle.send(mavlink2.MAVLink_command_ack_message(
                    msg.command, mavlink2.MAV_RESULT_ACCEPTED if ok else mavlink2.MAV_RESULT_UNSUPPORTED,
                    0, 0, 255, 190))

        vehicle.on_message = answer
        async with MavLink(f"udp:127.0.0.1:{vehicle.port}") as link:
            await vehicle.wait_for(lambda m: m.get_type() == "HEARTBEAT")
            vehicle.send(vehicle.heartbeat())
            await link.wait_heartbeat(5.0)
            res = await link.request_message_rates(DEFAULT_RATES_HZ, timeout_s=0.5)
            assert res.results["GLOBAL_POSITION_INT"] == "ACCEPTED" and res.results["VFR_HUD"] == "UNSUPPORTED"
            asked = {int(m.param1): m.param2 for m in vehicle.of_type("COMMAND_LONG")}
            assert asked[mavlink2.MAVLINK_MSG_ID_GLOBAL_POSITION_INT] == pytest.approx(100_000.0)  # us: 10 Hz
            assert not res.all_accepted
            streams = await vehicle.wait_for(lambda m: m.get_type() == "REQUEST_DATA_STREAM"
                                             and m.req_stream_id == DATA_STREAM_OF["VFR_HUD"])
            assert streams.req_message_rate == 4 and streams.start_stop == 1
            assert DATA_STREAM_OF["GLOBAL_POSITION_INT"] not in res.fallback_streams
            with pytest.raises(ValueError, match="message"):
                await link.set_message_interval("NO_SUCH_MESSAGE", 5.0)

    run(scenario)


# --------------------------------------------------------------------------- real ArduPlane SITL

def test_arduplane_accepts_set_message_interval_and_sends_positions_at_the_asked_rate() -> None:
    """Real ArduPlane SITL (tests/arduplane_sitl.py: $MTS_ARDUPLANE or the shared binary; skipped with one
    line naming the variable where there is none, a failure under MTS_REQUIRE_ARDUPLANE=1)."""
    rows: list[tuple[int, int, int | None]] = []
    fix: list[int] = []

    async def scenario(url: str) -> None:
        link = MavLink(url)
        for _ in range(50):
            try:
                await link.open()
                break
            except OSError:
                await asyncio.sleep(0.2)
        try:
            link.add_listener(lambda m: fix.append(int(m.fix_type)) if m.get_type() == "GPS_RAW_INT" else (
                rows.append((int(m.time_boot_ms), int(m.lat), fix[-1] if fix else None))
                if m.get_type() == "GLOBAL_POSITION_INT" else None))
            await link.wait_heartbeat(60.0)
            res = await link.request_message_rates(DEFAULT_RATES_HZ)
            assert res.all_accepted, res.summary()
            start = len(rows)
            for _ in range(600):  # 100 reports after the new rate settled, however slow the machine
                if len(rows) >= start + 120:
                    break
                await asyncio.sleep(0.1)
            window = rows[start + 20:]
            assert len(window) >= 100, f"only {len(window)} positions after the request"
            rate = (len(window) - 1) / ((window[-1][0] - window[0][0]) / 1000.0)
            assert 9.0 <= rate <= 11.0, rate  # vehicle Hz: independent of the machine's speed
        finally:
            await link.close()

    from tests.arduplane_sitl import CMAC, arduplane_fleet

    # ready=False: the GCS connects while the vehicle boots, so the reports before the fix are seen too
    with arduplane_fleet([CMAC], speedup=4.0, ready=False) as fleet:
        run(lambda: scenario(fleet.urls[0]))
    # early in the boot ArduPlane sends positions without a 3-D fix (lat 0 first, then non-zero ones):
    # exactly what the gate drops; at the end every report has its fix and a real position
    assert any(f is None or f < 3 for _, _, f in rows[:20])
    assert all(f is not None and f >= 3 and lat != 0 for _, lat, f in rows[-10:])


# --------------------------------------------------------------------------- summary vs the tlogs


def test_summary_formation_agrees_with_a_recomputation_from_the_tlogs_by_wall_time(tmp_path: Path) -> None:
    from gcs.search.demo import DemoOptions, demo

    sc = load_scenario(ROOT / "scenarios" / "scenario-2.json")
    sc = sc.model_copy(update={"stop": sc.stop.model_copy(update={"mode": "segments", "segments": 3})})
    _, summary = asyncio.run(demo(sc, tmp_path, RunOptions(seed=1), DemoOptions(speedup=50.0, seed=1)))
    d = sc.formation_distance_m
    tb = summary["time_base"]
    again = tlog_formation(tmp_path / "tlogs", d, tb["window_unix_s"], step_s=tb["grid_step_wall_s"])
    form = summary["formation_from_telemetry"]
    assert again["samples"] >= 0.9 * summary["flight_time_s"]  # about one sample per leader second
    p95 = form["distance_error_m"]["p95"]
    assert abs(again["distance_error_m_p95"] - p95) <= 0.02 * max(p95, 1.0)
    sep = form["min_follower_separation_m"]
    assert abs(again["min_follower_separation_m"] - sep) <= 0.02 * sep
    for name in ("leader", "follower_1", "follower_2"):
        assert summary["telemetry"][name]["positions_accepted"] > 20


def test_a_run_record_with_its_telemetry_pickles_for_the_output_worker() -> None:
    import pickle
    from dataclasses import replace

    sr, links = _runner()
    _feed(sr, 0, links[0], mavlink2.MAVLink_gps_raw_int_message(0, 3, 0, 0, 0, 0, 0, 0, 0, 10), 0.0)
    _feed(sr, 0, links[0], _gpi(100.0, 100.0, 5000), 0.1)
    rec = sr.record
    rec.vehicles = {n: replace(v, link=None) for n, v in rec.vehicles.items()}  # type: ignore[arg-type]
    back = pickle.loads(pickle.dumps(rec))
    assert back.vehicles["leader"].track.x_m == pytest.approx([100.0], abs=0.05)
    tel = back.vehicles["leader"].telemetry
    assert tel is not None and tel.filter.position(*_e7(110.0, 100.0), 5100, 0.2, 0.0) is not None
