"""The real CLI against the stub fleet with its ArduPlane behaviours on (issue 9, "What must be shown").

The same assertions as ``tests/test_arduplane_sitl.py`` (real ArduPlane SITL),
here in the normal suite against three simulated ArduPlanes with
``SitlOptions(arduplane=ArduPlaneBehaviour())``: boot ``NO_SPACE``, prearm
refusals for 20 s, no fix (``lat = lon = 0``) for 9 s, 1 Hz streams until a
rate is asked, an own boot clock per vehicle, 655-item capacity and
normalised downloads (item 0 = home).  The fleet starts on the ground, 400 m
behind the formation's start slots as the SITL homes are, and runs in a
thread of the test process; ``mts-gcs`` runs as a subprocess as a user runs
it.  In file order: ``upload --fence`` (3/3 verified), ``download`` (equals
the plan, items compared with :func:`gcs.mission.compare.compare_items`),
``fly`` of ``scenarios/arduplane.json`` (>= 20 segments, ``completed``,
summary.json agreeing with :func:`arduplane_sitl.tlog_figures` from the
tlogs), then a fresh fleet flies more than 3600 s of search without
``NO_SPACE``, in simulated time (:mod:`gcs.search.simtime`: fleet and GCS in
this process on one simulated clock), where its verdict is asserted too.

Nothing here asserts a duration or a rate: the waits end on conditions and the
timeouts are hang guards only.  What a slow machine can change (the planner
falling behind a fast stub, so a vehicle holds at its last loiter) is not
asserted where it does not change the figure under test.
"""

from __future__ import annotations

import asyncio
import contextlib
import json
import math
import os
import threading
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from arduplane_sitl import (
    fly_to_completion,
    formation_homes,
    mission_answers,
    mts_gcs,
    origin_flag,
    origin_for,
    tlog_figures,
    to_local,
)

os.environ.setdefault("MAVLINK20", "1")
from pymavlink import mavutil  # noqa: E402

from gcs.files.qgc_plan_read import read_qgc_plan  # noqa: E402
from gcs.files.scenario import load_scenario  # noqa: E402
from gcs.geo.local_frame import GeoOrigin, LocalFrame  # noqa: E402
from gcs.mission.compare import compare_items  # noqa: E402
from gcs.mission.from_plan import fence_from_plan, missions_from_plan  # noqa: E402
from gcs.mission.options import MissionOptions  # noqa: E402
from gcs.protocol.items import MissionItemInt  # noqa: E402
from gcs.search import simtime  # noqa: E402
from gcs.search.demo import fly  # noqa: E402
from gcs.search.runner import RunOptions  # noqa: E402
from sitl_stub.arduplane import ArduPlaneBehaviour  # noqa: E402
from sitl_stub.server import SitlFleet, SitlOptions  # noqa: E402
from sitl_stub.vehicle import AirframeParams, StartState  # noqa: E402

pytestmark = pytest.mark.timeout(900)

REPO = Path(__file__).resolve().parent.parent
SCENARIO = REPO / "scenarios" / "arduplane.json"
LONG_SCENARIO = REPO / "scenarios" / "arduplane-long.json"
NAMES = ("leader", "follower_1", "follower_2")
BEHIND_M = 400.0  # as test_arduplane_sitl.py: room for the take-off run before the first waypoint
AUTO = 10
RTL = 11
#: the profile with every ArduPlane number (boot NO_SPACE 2 s, prearm 20 s, fix 9 s, 1 Hz, capacity 655)
PROFILE = ArduPlaneBehaviour()
#: stub speed-ups: the fly test at twice the SITL test's x8 (its 300 s look-ahead covers 20 of its 24
#: segments, so it never waits on the planner); the long flight (simulated time) at 50 simulated s per loop s
SPEEDUP = 16.0
LONG_SPEEDUP = 50.0
LONG_ITERATIONS = 15


def arduplane_airframe(scenario: dict[str, Any]) -> AirframeParams:
    """ArduPlane SITL's 'plane' as the stub flies it (AIRSPEED_MIN/MAX 10/30 EAS ~ x1.07 true, ROLL_LIMIT 65)."""
    u = scenario["uav"]
    return AirframeParams(cruise_speed_m_s=u["speed_m_s"], min_speed_m_s=10.0 * 1.07, max_speed_m_s=30.0 * 1.07,
                          max_bank_deg=65.0, waypoint_radius_m=60.0, loiter_radius_m=80.0,
                          sensor_radius_m=u["sensor_radius_m"])


@dataclass
class StubFleet:
    """A :class:`SitlFleet` with the ArduPlane profile, driven by its own event loop in a thread."""

    fleet: SitlFleet
    loop: asyncio.AbstractEventLoop
    thread: threading.Thread

    @property
    def urls(self) -> list[str]:
        return [f"udp:127.0.0.1:{p}" for p in self.fleet.ports]

    def stop(self) -> None:
        with contextlib.suppress(Exception):
            asyncio.run_coroutine_threadsafe(self.fleet.stop(), self.loop).result(10)
        self.loop.call_soon_threadsafe(self.loop.stop)
        self.thread.join(10)


def stub_options(scenario: dict[str, Any], origin: tuple[float, float, float], speedup: float, seed: int,
                 slow_until_auto: bool = False) -> SitlOptions:
    """The fleet's options: grounded at the SITL tests' homes, the full ArduPlane profile on."""
    homes = formation_homes(scenario, origin, behind_m=BEHIND_M)
    xy = to_local(np.array([h[0] for h in homes]), np.array([h[1] for h in homes]), origin)
    heading = math.radians(scenario["start"]["heading_deg"])
    starts = tuple(StartState(x_m=float(x), y_m=float(y), heading_rad=heading) for x, y in xy)
    return SitlOptions(speedup=speedup, origin=GeoOrigin(*origin), starts=starts, seed=seed,
                       params=arduplane_airframe(scenario), arduplane=PROFILE, slow_until_auto=slow_until_auto)


@contextlib.contextmanager
def stub_fleet(scenario: dict[str, Any], origin: tuple[float, float, float], speedup: float,
               seed: int, slow_until_auto: bool = False) -> Iterator[StubFleet]:
    """Three grounded stub ArduPlanes at the SITL tests' homes, the full ArduPlane profile on; always stopped.

    ``slow_until_auto``: simulated time at real time until every vehicle is in AUTO, so a GCS
    started right after the fleet meets the boot stages (9 s without a fix, 20 s of prearm
    refusals) as it meets them on ArduPlane SITL, which boots when its client connects.
    """
    opts = stub_options(scenario, origin, speedup, seed, slow_until_auto)
    loop = asyncio.new_event_loop()
    thread = threading.Thread(target=loop.run_forever, name="stub-fleet", daemon=True)
    thread.start()
    fleet = SitlFleet(n=3, base_port=0, options=opts)
    sf = StubFleet(fleet, loop, thread)
    try:
        asyncio.run_coroutine_threadsafe(fleet.start(), loop).result(10)
        yield sf
    finally:
        sf.stop()


def boot_stages_seen(tlog: Path) -> tuple[int, int]:
    """Positions at lat = lon = 0 (before the fix) and refused arm commands (``COMMAND_ACK`` FAILED) in a tlog."""
    m = mavutil.mavlink_connection(str(tlog), dialect="ardupilotmega")
    zeros = refusals = 0
    try:
        while (msg := m.recv_match(type=["GLOBAL_POSITION_INT", "COMMAND_ACK"])) is not None:
            if msg.get_type() == "GLOBAL_POSITION_INT":
                zeros += msg.lat == 0 and msg.lon == 0
            elif msg.command == 400 and msg.result == 4:  # COMPONENT_ARM_DISARM, MAV_RESULT_FAILED
                refusals += 1
    finally:
        m.close()
    return zeros, refusals


# --------------------------------------------------------------------------- fixtures


@pytest.fixture(scope="module")
def scenario() -> dict[str, Any]:
    return dict(json.loads(SCENARIO.read_text()))


@pytest.fixture(scope="module")
def origin(scenario: dict[str, Any]) -> tuple[float, float, float]:
    return origin_for(scenario)


@pytest.fixture(scope="module")
def fleet(scenario: dict[str, Any], origin: tuple[float, float, float]) -> Iterator[StubFleet]:
    # on the ground with every boot stage on; the plan takes longer than they last (as wait_ready on SITL)
    with stub_fleet(scenario, origin, SPEEDUP, seed=9) as f:
        yield f


@pytest.fixture(scope="module")
def plan_path(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("plan") / "plan.json"
    r = mts_gcs("plan", str(SCENARIO), "--seed", "1", "--out", str(out), "--quiet")
    assert r.returncode == 0, r.stderr
    return out


def _expected(plan_path: Path, origin: tuple[float, float, float]) -> dict[str, list[MissionItemInt]]:
    plan = json.loads(plan_path.read_text())
    return dict(missions_from_plan(plan, LocalFrame(GeoOrigin(*origin)), MissionOptions()))


# --------------------------------------------------------------------------- a. b. upload, download


def test_upload_with_fence_exits_0_with_all_three_stub_arduplanes_verified(
    fleet: StubFleet, plan_path: Path, origin: tuple[float, float, float], tmp_path: Path
) -> None:
    assert all(e.arduplane is not None for e in fleet.fleet.endpoints)
    r = mts_gcs("upload", str(plan_path), "--vehicles", ",".join(fleet.urls), *origin_flag(origin), "--fence",
                "--quiet", "--tlog-dir", str(tmp_path / "tlogs"))
    assert "3/3 vehicles verified" in r.stdout, r.stdout + r.stderr
    assert r.returncode == 0, r.stdout + r.stderr


def test_download_from_each_stub_arduplane_equals_the_planned_mission(
    fleet: StubFleet, plan_path: Path, origin: tuple[float, float, float], tmp_path: Path
) -> None:
    expected = _expected(plan_path, origin)
    for i, name in enumerate(NAMES):
        out = tmp_path / f"{name}.plan"
        r = mts_gcs("download", "--vehicle", fleet.urls[i], "--out", str(out), "--fence")
        assert r.returncode == 0, r.stdout + r.stderr
        got = read_qgc_plan(out)
        want = expected[name]
        n_got = len(got.mission_items)
        assert n_got == len(want), f"{name}: {n_got} items on the vehicle, {len(want)} planned"
        # item 0 is the vehicle's home (the stub's, as ArduPlane's): command, seq and type compared only
        diffs = compare_items(want, list(got.mission_items), compare_home=False)
        assert diffs == (), f"{name}: " + "; ".join(map(str, diffs[:5]))
        assert got.mission_items[1:] != tuple(want[1:])  # the stub gave back its stored form, not our bytes
        fence = fence_from_plan(json.loads(plan_path.read_text()), LocalFrame(GeoOrigin(*origin)))
        diffs = compare_items(fence, list(got.fence_items))
        assert diffs == (), f"{name} fence: " + "; ".join(map(str, diffs[:5]))


# --------------------------------------------------------------------------- c. fly, summary vs the tlogs


def test_fly_arduplane_scenario_on_the_stub_completes_20_segments_and_summary_agrees_with_the_tlogs(
    fleet: StubFleet, scenario: dict[str, Any], origin: tuple[float, float, float], tmp_path: Path
) -> None:
    run_dir = tmp_path / "run"
    summary = fly_to_completion(SCENARIO, scenario, fleet.urls, origin, run_dir, timeout_s=600)
    # the stub's behaviours were met: 1 Hz until asked (rates requested), own boot clocks
    for name in NAMES:
        assert summary["telemetry"][name]["positions_accepted"] > 20, name
    offsets = [e.arduplane.boot_offset_s for e in fleet.fleet.endpoints if e.arduplane is not None]
    assert len(set(offsets)) == 3, offsets

    d_lf = scenario.get("formation", {}).get("distance_m", 2 * scenario["uav"]["sensor_radius_m"])
    area = (scenario["area"]["width_m"], scenario["area"]["height_m"])
    # the summary's rules on the tlogs (tlog_figures), with the run's PositionFilter jump limit
    jump_m_s = max(60.0, 3.0 * float(load_scenario(SCENARIO).uav.speed_range_m_s[1]))
    ind = tlog_figures(run_dir, origin, area, d_lf, max_speed_m_s=jump_m_s)
    for name in NAMES:
        s_m, t_m = summary["flown_distance_m"][name], ind["flown_distance_m"][name]
        assert t_m > 5000.0, f"{name} flew only {t_m:.0f} m by its tlog"
        assert math.isclose(s_m, t_m, rel_tol=0.02), f"{name} flown: summary {s_m:.0f} m, tlog {t_m:.0f} m"
        assert ind["incursions"][name] == 0, name
    form = summary["formation_from_telemetry"]
    sep_s, sep_t = form["min_follower_separation_m"], ind["min_follower_separation_m"]
    assert math.isclose(sep_s, sep_t, rel_tol=0.02), f"min separation: summary {sep_s:.1f} m, tlog {sep_t:.1f} m"
    print(f"\nstub fly: {summary['segments']} segments, {summary['flight_time_s']:.0f} s flight, "
          f"{summary['wall_time_s']:.1f} s wall; flown summary/tlog "
          + ", ".join(f"{n} {summary['flown_distance_m'][n]:.0f}/{ind['flown_distance_m'][n]:.0f} m" for n in NAMES)
          + f"; min separation {sep_s:.1f}/{sep_t:.1f} m; distance error p95 "
          f"{form['distance_error_m']['p95']:.1f}/{ind['formation_distance_error_m']['p95']:.1f} m")
    # error figures are small numbers: they agree within 2 % of d_LF
    for stat in ("mean", "p95"):
        e_s, e_t = form["distance_error_m"][stat], ind["formation_distance_error_m"][stat]
        assert abs(e_s - e_t) <= 0.02 * d_lf, f"distance error {stat}: summary {e_s:.1f} m, tlog {e_t:.1f} m"


# --------------------------------------------------------------------------- d. >= 3600 s without NO_SPACE


def long_variant(tmp_path: Path) -> Path:
    """``arduplane-long.json`` with segments ~1.7 times as long (7-10 Rmin) and a cheaper ACO_R.

    Fewer segments, plans and uploads per second of flight, so the GCS keeps
    ahead of a fast stub; the airframe, area, prior and time cap are unchanged.
    """
    sc = json.loads(LONG_SCENARIO.read_text())
    sc["name"] = "arduplane-long-stub"
    sc["acor"]["iterations"] = LONG_ITERATIONS
    sc.setdefault("planning", {}).update(waypoint_distance_min_rmin=7.0, waypoint_distance_max_rmin=10.0)
    out = tmp_path / "arduplane-long-stub.json"
    out.write_text(json.dumps(sc))
    return out


def test_fly_more_than_3600_s_of_search_on_the_stub_arduplanes_without_no_space_or_holding(tmp_path: Path) -> None:
    """As ``test_arduplane_long.py``, in simulated time (:mod:`gcs.search.simtime`).

    The stub fleet and :func:`gcs.search.demo.fly` share one simulated clock in this process
    (real UDP, real pymavlink), so planning and uploading the missions of up to ~550 items cost
    the vehicles no flight however loaded the machine is.  On the wall clock at speed-up 50 a
    loaded machine fell behind and the vehicles held at their last loiter, so the verdict could
    not be asserted; here it is: the run is not degraded and no vehicle holds before the end.
    """
    path = long_variant(tmp_path)
    scenario = json.loads(path.read_text())
    origin = origin_for(scenario)
    run_dir = tmp_path / "run"
    capacity = PROFILE.mission_capacity
    opts = stub_options(scenario, origin, LONG_SPEEDUP, seed=3, slow_until_auto=True)

    async def main() -> dict[str, Any]:
        async with SitlFleet(n=3, base_port=0, options=opts) as fleet:
            urls = [f"udp:127.0.0.1:{p}" for p in fleet.ports]
            # the window bounded by the stub's capacity, as a user who knows the autopilot's 655 would
            _, summary = await fly(load_scenario(path), urls, GeoOrigin(*origin), run_dir,
                                   RunOptions(seed=1, max_mission_items=capacity))
            return summary

    simtime.run(main(), limit_s=3600.0)  # hang guard: simulated loop seconds (the flight is ~75 of them)
    summary = json.loads((run_dir / "summary.json").read_text())
    assert summary["clock"] == "simulated"
    assert summary["flight_time_s"] >= 3600.0, summary["end_reason"]
    assert summary["end_reason"].startswith("time cap reached"), summary["end_reason"]
    # no hidden target: the time cap ends it "not_found"; never "degraded" (the wall clock's loaded-machine outcome)
    assert summary["verdict"] != "degraded" and summary["verdict_reasons"] == [], summary.get("verdict_reasons")
    assert not any(summary["loitered_before_end"].values()), summary["loitered_before_end"]
    for name in NAMES:
        no_space, largest, modes = mission_answers(run_dir / "tlogs" / f"{name}.tlog")
        assert no_space == 0, f"{name}: {no_space} NO_SPACE answers in flight (largest upload {largest} items)"
        assert 0 < largest <= capacity, f"{name}: an upload of {largest} items (the stub holds {capacity})"
        assert summary["mission_items_max"][name] <= capacity, name
        assert modes[:1] == [AUTO] and RTL not in modes, f"{name}: modes in flight {modes}"
    # without the window the followers' missions would have outgrown the capacity
    assert sum(summary["mission_window_rolls"].values()) >= 1, summary["mission_window_rolls"]
    print(f"\nstub long (simulated time): {summary['segments']} segments, {summary['flight_time_s']:.0f} s flight, "
          f"{summary['wall_time_s']:.1f} s loop time, verdict {summary.get('verdict')}, items max "
          f"{summary['mission_items_max']}, rolls {summary['mission_window_rolls']}, "
          f"held {summary['loitered_before_end']}; boot stages seen (zero positions, arm refusals) "
          f"{[boot_stages_seen(run_dir / 'tlogs' / f'{n}.tlog') for n in NAMES]}")


# --------------------------------------------------------------------------- mts-gcs demo's stub profile


def test_demo_flies_the_arduplane_profile_by_default_with_its_boot_stages_over(monkeypatch) -> None:
    import gcs.search.demo
    from gcs.cli.main import build_parser
    from gcs.files.scenario import load_scenario
    from gcs.search.demo import DEMO_ARDUPLANE, DemoOptions, stub_behaviour
    from gcs.search.runner import RunOptions
    from web.fleet import SitlFleetProvider

    seen: list[SitlOptions] = []

    class Refuse(Exception):
        pass

    class Fleet(SitlFleet):
        async def __aenter__(self) -> SitlFleet:
            seen.append(self.options)
            raise Refuse  # what demo() would start is all this test needs

    monkeypatch.setattr(gcs.search.demo, "SitlFleet", Fleet)
    sc = load_scenario(REPO / "scenarios" / "scenario-2.json")
    for dopts in (DemoOptions(), DemoOptions(stub_profile="kind")):
        with pytest.raises(Refuse):
            asyncio.run(gcs.search.demo.demo(sc, Path("unused"), RunOptions(), dopts))
    assert seen[0].arduplane == DEMO_ARDUPLANE and seen[1].arduplane is None
    # airborne at the scenario start: booted long ago, the rest is ArduPlane's
    ap = DEMO_ARDUPLANE
    assert (ap.fix_delay_s, ap.arm_ready_s, ap.boot_no_space_s) == (0.0, 0.0, 0.0)
    assert ap.normalise_download and ap.mission_capacity == 655 and ap.default_interval_s == 1.0
    assert ap.boot_offsets_s is None and ap.boot_offset_max_s > 0  # own boot clock per vehicle
    # the command line: arduplane unless asked, an unknown profile refused by argparse
    parser = build_parser()
    assert parser.parse_args(["demo", "--headless"]).stub_profile == "arduplane"
    assert parser.parse_args(["demo", "--stub-profile", "kind"]).stub_profile == "kind"
    with pytest.raises(SystemExit):
        parser.parse_args(["demo", "--stub-profile", "px4"])
    with pytest.raises(ValueError, match="stub_profile"):
        stub_behaviour("px4")
    # the panel's simulated fleet takes the same profile (mts-gcs demo without --headless)
    provider = SitlFleetProvider(stub_profile="arduplane")

    async def start() -> list[Any]:
        await provider.prepare(sc, fresh=True)
        try:
            assert provider.fleet is not None
            return [e.arduplane for e in provider.fleet.endpoints]
        finally:
            await provider.close()

    assert all(a is not None for a in asyncio.run(start()))
    assert provider.describe()["stub_profile"] == "arduplane"
