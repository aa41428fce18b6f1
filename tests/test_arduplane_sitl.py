"""The real CLI against three real ArduPlane SITL instances (issue 9, "What must be shown").

One fleet boots for the whole file (homes at the formation's start slots, boots
staggered so each instance has its own ``time_boot_ms``, speed-up 8) and the
tests run in file order on it: ``mts-gcs upload --fence`` (3/3 verified),
``mts-gcs download`` (equals the plan), then ``mts-gcs fly`` of
``scenarios/arduplane.json`` (>= 20 segments, ``completed``, every vehicle on
from its take-off without turning back, and summary.json agreeing with an
independent recomputation from the tlogs by wall time).

Skipped with one line naming ``MTS_ARDUPLANE`` when no binary is found; a
failure instead under ``MTS_REQUIRE_ARDUPLANE=1`` (``.ci/run``).  Timeouts are
hang guards only, far above what any machine speed needs; nothing asserts a
duration.
"""

from __future__ import annotations

import json
import math
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from arduplane_sitl import (
    ArduPlaneFleet,
    arduplane_fleet,
    fly_to_completion,
    formation_homes,
    mts_gcs,
    origin_flag,
    origin_for,
    require_binary,
    takeoff_figures,
    tlog_figures,
    to_local,
)

from gcs.geo.local_frame import GeoOrigin, LocalFrame
from gcs.mission.from_plan import missions_from_plan
from gcs.mission.options import MissionOptions

pytestmark = pytest.mark.timeout(1800)

REPO = Path(__file__).resolve().parent.parent
SCENARIO = REPO / "scenarios" / "arduplane.json"
NAMES = ("leader", "follower_1", "follower_2")
SPEEDUP = 8.0
#: how far a vehicle may come back towards home after its take-off (along the start heading): a
#: waypoint behind ArduPlane's climb-out point made each one loop back ~370 m (homes at the slots)
FLEW_BACK_MAX_M = 60.0
MAV_CMD_DO_CHANGE_SPEED = 178


@pytest.fixture(scope="module")
def scenario() -> dict[str, Any]:
    return dict(json.loads(SCENARIO.read_text()))


@pytest.fixture(scope="module")
def origin(scenario: dict[str, Any]) -> tuple[float, float, float]:
    return origin_for(scenario)


@pytest.fixture(scope="module")
def fleet(scenario: dict[str, Any], origin: tuple[float, float, float]) -> Iterator[ArduPlaneFleet]:
    require_binary()
    with arduplane_fleet(formation_homes(scenario, origin), speedup=SPEEDUP) as f:
        yield f


@pytest.fixture(scope="module")
def plan_path(tmp_path_factory: pytest.TempPathFactory) -> Path:
    require_binary()
    out = tmp_path_factory.mktemp("plan") / "plan.json"
    r = mts_gcs("plan", str(SCENARIO), "--seed", "1", "--out", str(out), "--quiet")
    assert r.returncode == 0, r.stderr
    return out


def test_upload_with_fence_exits_0_with_all_three_arduplanes_verified(
    fleet: ArduPlaneFleet, plan_path: Path, origin: tuple[float, float, float], tmp_path: Path
) -> None:
    r = mts_gcs("upload", str(plan_path), "--vehicles", ",".join(fleet.urls), *origin_flag(origin), "--fence",
                "--quiet", "--tlog-dir", str(tmp_path / "tlogs"))
    assert "3/3 vehicles verified" in r.stdout, r.stdout + r.stderr
    assert r.returncode == 0, r.stdout + r.stderr


def _expected(plan_path: Path, origin: tuple[float, float, float]) -> dict[str, Any]:
    plan = json.loads(plan_path.read_text())
    return missions_from_plan(plan, LocalFrame(GeoOrigin(*origin)), MissionOptions())


def test_download_from_each_arduplane_equals_the_planned_mission(
    fleet: ArduPlaneFleet, plan_path: Path, origin: tuple[float, float, float], tmp_path: Path
) -> None:
    expected = _expected(plan_path, origin)
    for i, name in enumerate(NAMES):
        out = tmp_path / f"{name}.plan"
        r = mts_gcs("download", "--vehicle", fleet.urls[i], "--out", str(out), "--fence")
        assert r.returncode == 0, r.stdout + r.stderr
        got = json.loads(out.read_text())["mission"]["items"]  # the .plan's items: seq 1.. (home is separate)
        want = expected[name][1:]
        assert len(got) == len(want), f"{name}: {len(got)} items on the vehicle, {len(want)} planned"
        for k, (g, w) in enumerate(zip(got, want, strict=True), start=1):
            where = f"{name} item {k}"
            assert g["command"] == w.command, where
            p = g["params"]
            for j, wp in enumerate((w.param1, w.param2, w.param3, w.param4)):
                gp = p[j]
                if isinstance(wp, float) and math.isnan(wp):
                    assert gp is None or (isinstance(gp, float) and math.isnan(gp)), f"{where} param{j + 1}"
                else:
                    assert gp is not None and math.isclose(gp, wp, rel_tol=1e-6, abs_tol=1e-6), \
                        f"{where} param{j + 1}: {gp} != {wp}"
            if w.command == MAV_CMD_DO_CHANGE_SPEED:
                continue  # a DO item's position fields carry nothing
            assert abs(p[4] - w.x / 1e7) <= 1.01e-7 and abs(p[5] - w.y / 1e7) <= 1.01e-7, where
            assert abs(p[6] - w.z) <= 0.01, f"{where} altitude {p[6]} != {w.z}"


def test_fly_arduplane_scenario_completes_20_segments_and_summary_agrees_with_the_tlogs(
    fleet: ArduPlaneFleet, scenario: dict[str, Any], origin: tuple[float, float, float], tmp_path: Path
) -> None:
    run_dir = tmp_path / "run"
    # ~1-2 min wall expected
    summary = fly_to_completion(SCENARIO, scenario, fleet.urls, origin, run_dir, timeout_s=900)

    homes = fleet.homes
    home_xy = to_local(np.array([h[0] for h in homes]), np.array([h[1] for h in homes]), origin)
    for i, name in enumerate(NAMES):
        tk = takeoff_figures(run_dir / "tlogs" / f"{name}.tlog", home_xy[i],
                             math.radians(scenario["start"]["heading_deg"]), origin)
        assert tk["takeoff_end_along_m"] is not None, f"{name}: never left NAV_TAKEOFF"
        assert tk["flew_back_after_takeoff_m"] <= FLEW_BACK_MAX_M, f"{name} turned back after take-off: {tk}"
    d_lf = scenario.get("formation", {}).get("distance_m", 2 * scenario["uav"]["sensor_radius_m"])
    area = (scenario["area"]["width_m"], scenario["area"]["height_m"])
    ind = tlog_figures(run_dir, origin, area, d_lf)
    for name in NAMES:
        s_m, t_m = summary["flown_distance_m"][name], ind["flown_distance_m"][name]
        assert t_m > 5000.0, f"{name} flew only {t_m:.0f} m by its tlog"
        assert math.isclose(s_m, t_m, rel_tol=0.02), f"{name} flown: summary {s_m:.0f} m, tlog {t_m:.0f} m"
        assert ind["incursions"][name] == 0, name
    form = summary["formation_from_telemetry"]
    sep_s, sep_t = form["min_follower_separation_m"], ind["min_follower_separation_m"]
    assert math.isclose(sep_s, sep_t, rel_tol=0.02), f"min separation: summary {sep_s:.1f} m, tlog {sep_t:.1f} m"
    # error figures are small numbers: they agree within 2 % of d_LF
    for stat in ("mean", "p95"):
        e_s, e_t = form["distance_error_m"][stat], ind["formation_distance_error_m"][stat]
        assert abs(e_s - e_t) <= 0.02 * d_lf, f"distance error {stat}: summary {e_s:.1f} m, tlog {e_t:.1f} m"
