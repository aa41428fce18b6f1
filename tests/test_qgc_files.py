"""Tests for the mission file formats (QGC .plan, QGC WPL 110) and atomic writes."""

from __future__ import annotations

import dataclasses
import json
import math
import os
import stat
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from gcs.files.atomic import atomic_write_text
from gcs.files.qgc_plan import QgcPlan
from gcs.files.qgc_plan_read import qgc_plan_from_dict, read_qgc_plan
from gcs.files.qgc_plan_write import write_qgc_plan
from gcs.files.wpl import parse_wpl, read_wpl, write_wpl
from gcs.geo.local_frame import GeoOrigin, LocalFrame
from gcs.mission.build import build_vehicle_mission
from gcs.mission.fence import build_fence
from gcs.mission.mav_codes import (
    MAV_CMD_NAV_FENCE_CIRCLE_EXCLUSION,
    MAV_CMD_NAV_FENCE_RETURN_POINT,
    MAV_CMD_NAV_RALLY_POINT,
    MAV_CMD_NAV_TAKEOFF,
    MAV_FRAME_GLOBAL,
    MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
)
from gcs.mission.options import MissionOptions
from gcs.protocol.items import MissionItemInt, MissionType

FRAME = LocalFrame(GeoOrigin(-35.363262, 149.165237, 584.0))


def synthetic_samples() -> np.ndarray:
    """Straight east, 180 deg left arc, straight west with a speed change (1 s steps)."""
    rows = []
    rate, r = 0.1, 200.0
    for k in range(102):
        t = float(k)
        if t <= 30.0:
            rows.append([t, 20.0 * t, 0.0, 0.0, 20.0])
        elif t <= 30.0 + math.pi / rate:
            h = rate * (t - 30.0)
            rows.append([t, 600.0 + r * math.sin(h), r - r * math.cos(h), h, 20.0])
        else:
            tau = t - 30.0 - math.pi / rate
            rows.append([t, 600.0 - 20.0 * tau, 400.0, math.pi, 25.0 if tau > 20.0 else 20.0])
    return np.array(rows)


@pytest.fixture(scope="module")
def mission() -> list[MissionItemInt]:
    return build_vehicle_mission(synthetic_samples(), FRAME, MissionOptions())


@pytest.fixture(scope="module")
def fence() -> list[MissionItemInt]:
    grown = [
        [[300.0, 100.0], [400.0, 100.0], [400.0, 250.0], [300.0, 250.0]],
        [[-100.0, 300.0], [0.0, 350.0], [-50.0, 420.0], [-100.0, 300.0]],
    ]
    return build_fence(1000.0, 800.0, grown, FRAME)


# --- .plan ---------------------------------------------------------------------------------------


def test_plan_round_trip_gives_identical_mission_and_fence_items(
    tmp_path: Path, mission: list[MissionItemInt], fence: list[MissionItemInt]
) -> None:
    path = tmp_path / "leader.plan"
    write_qgc_plan(path, mission, fence)
    plan = read_qgc_plan(path)
    assert isinstance(plan, QgcPlan)
    assert plan.mission_items == tuple(mission)
    assert plan.fence_items == tuple(fence)
    assert plan.rally_items == ()
    assert (plan.firmware_type, plan.vehicle_type, plan.ground_station) == (3, 1, "mts-gcs")
    assert plan.cruise_speed_m_s == pytest.approx(20.0)  # first DO_CHANGE_SPEED


def test_plan_json_follows_the_qgc_layout_with_home_outside_the_items(
    tmp_path: Path, mission: list[MissionItemInt], fence: list[MissionItemInt]
) -> None:
    path = tmp_path / "leader.plan"
    write_qgc_plan(path, mission, fence, cruise_speed_m_s=22.0)
    data = json.loads(path.read_text())
    assert (data["fileType"], data["version"], data["groundStation"]) == ("Plan", 1, "mts-gcs")
    m = data["mission"]
    assert (m["version"], m["firmwareType"], m["vehicleType"], m["cruiseSpeed"]) == (2, 3, 1, 22.0)
    home = mission[0]
    assert m["plannedHomePosition"] == [home.x / 1e7, home.y / 1e7, home.z]
    assert len(m["items"]) == len(mission) - 1
    takeoff = m["items"][0]
    assert takeoff["command"] == MAV_CMD_NAV_TAKEOFF and takeoff["doJumpId"] == 1
    assert takeoff["type"] == "SimpleItem" and takeoff["autoContinue"] is True
    assert takeoff["frame"] == 3  # GLOBAL_RELATIVE_ALT, QGC's float frame
    assert takeoff["AltitudeMode"] == 1 and takeoff["AMSLAltAboveTerrain"] is None
    assert takeoff["Altitude"] == takeoff["params"][6] == MissionOptions().effective_takeoff_altitude_m
    assert all(len(it["params"]) == 7 for it in m["items"])
    gf = data["geoFence"]
    assert gf["version"] == 2 and gf["circles"] == []
    assert [p["inclusion"] for p in gf["polygons"]] == [True, False, False]
    assert [len(p["polygon"]) for p in gf["polygons"]] == [4, 4, 3]
    assert all(p["version"] == 1 for p in gf["polygons"])
    assert data["rallyPoints"] == {"points": [], "version": 2}


def test_plan_round_trips_nan_params_as_null_and_circles_return_point_and_rally(tmp_path: Path) -> None:
    home = MissionItemInt(seq=0, frame=MAV_FRAME_GLOBAL, command=16, x=-353632620, y=1491652370, z=584.0)
    wp = MissionItemInt(
        seq=1,
        frame=MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
        command=16,
        param4=math.nan,
        x=-353600000,
        y=1491600000,
        z=80,
    )
    fence = [
        MissionItemInt(
            seq=0,
            frame=MAV_FRAME_GLOBAL,
            command=MAV_CMD_NAV_FENCE_CIRCLE_EXCLUSION,
            current=1,  # the first fence item is the current one when read back
            param1=150.0,
            x=-353610000,
            y=1491610000,
            mission_type=MissionType.FENCE,
        ),
        MissionItemInt(
            seq=1,
            frame=MAV_FRAME_GLOBAL,
            command=MAV_CMD_NAV_FENCE_RETURN_POINT,
            x=-353620000,
            y=1491620000,
            z=100.0,
            mission_type=MissionType.FENCE,
        ),
    ]
    rally = [
        MissionItemInt(
            seq=0,
            frame=MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
            command=MAV_CMD_NAV_RALLY_POINT,
            x=-353630000,
            y=1491630000,
            z=90.0,
            mission_type=MissionType.RALLY,
        )
    ]
    path = tmp_path / "x.plan"
    write_qgc_plan(path, [home, wp], fence, rally_items=rally)
    assert json.loads(path.read_text())["mission"]["items"][0]["params"][3] is None
    plan = read_qgc_plan(path)
    back = plan.mission_items[1]
    assert math.isnan(back.param4)
    assert dataclasses.replace(back, param4=0.0) == dataclasses.replace(wp, param4=0.0)
    assert plan.fence_items == tuple(fence)
    assert plan.rally_items == tuple(rally)


def test_plan_written_by_qgroundcontrol_is_read_with_home_at_seq_0() -> None:
    data = {
        "fileType": "Plan",
        "geoFence": {"circles": [], "polygons": [], "version": 2},
        "groundStation": "QGroundControl",
        "mission": {
            "cruiseSpeed": 15,
            "firmwareType": 12,
            "globalPlanAltitudeMode": 1,
            "hoverSpeed": 5,
            "items": [
                {
                    "AMSLAltAboveTerrain": None,
                    "Altitude": 50,
                    "AltitudeMode": 0,
                    "autoContinue": True,
                    "command": 22,
                    "doJumpId": 1,
                    "frame": 3,
                    "params": [15, 0, 0, None, 47.3985099, 8.5451002, 50],
                    "type": "SimpleItem",
                }
            ],
            "plannedHomePosition": [47.3977419, 8.545594, 487.989],
            "vehicleType": 2,
            "version": 2,
        },
        "rallyPoints": {"points": [], "version": 2},
        "version": 1,
    }
    plan = qgc_plan_from_dict(data, source="docs-example.plan")
    home, takeoff = plan.mission_items
    assert (home.seq, home.command, home.frame, home.x, home.y, home.z) == (
        0,
        16,
        MAV_FRAME_GLOBAL,
        473977419,
        85455940,
        487.989,
    )
    assert (takeoff.seq, takeoff.command, takeoff.frame) == (1, 22, MAV_FRAME_GLOBAL_RELATIVE_ALT_INT)
    assert (takeoff.x, takeoff.y, takeoff.z, takeoff.param1) == (473985099, 85451002, 50.0, 15.0)
    assert math.isnan(takeoff.param4)
    assert (plan.firmware_type, plan.vehicle_type, plan.ground_station) == (12, 2, "QGroundControl")


def _valid_plan_dict() -> dict[str, Any]:
    return {
        "fileType": "Plan",
        "version": 1,
        "mission": {
            "version": 2,
            "plannedHomePosition": [47.0, 8.0, 400.0],
            "items": [
                {"type": "SimpleItem", "command": 16, "frame": 3, "params": [0, 0, 0, 0, 47.1, 8.1, 100]}
            ],
        },
    }


@pytest.mark.parametrize(
    ("mutate", "message"),
    [
        (lambda d: d.update(fileType="Mission"), "fileType: expected 'Plan'"),
        (lambda d: d["mission"].update(version=3), "mission.version: expected 2"),
        (lambda d: d["mission"].pop("plannedHomePosition"), "mission.plannedHomePosition: missing"),
        (lambda d: d["mission"].update(plannedHomePosition=[47.0, 8.0]), "mission.plannedHomePosition"),
        (
            lambda d: d["mission"]["items"][0]["params"].pop(),
            r"mission.items\[0\].params: expected a list of 7",
        ),
        (
            lambda d: d["mission"]["items"][0].update(type="ComplexItem"),
            r"mission.items\[0\].type.*SimpleItem",
        ),
        (
            lambda d: d["mission"]["items"][0].update(command="16"),
            r"mission.items\[0\].command: expected an int",
        ),
        (lambda d: d["mission"]["items"][0]["params"].__setitem__(1, "x"), r"items\[0\].params\[1\]"),
        (
            lambda d: d.update(geoFence={"polygons": [{"inclusion": True, "polygon": [[1, 2], [3, 4]]}]}),
            r"geoFence.polygons\[0\].polygon: expected at least 3",
        ),
        (
            lambda d: d.update(
                geoFence={"polygons": [{"inclusion": True, "polygon": [[1, 2], [3, 4], [95, 1]]}]}
            ),
            r"geoFence.polygons\[0\].polygon\[2\]\[0\]: expected a latitude",
        ),
    ],
)
def test_malformed_plan_raises_value_error_naming_file_field_and_expectation(
    tmp_path: Path, mutate: Any, message: str
) -> None:
    data = _valid_plan_dict()
    qgc_plan_from_dict(data)  # the base document is valid
    mutate(data)
    path = tmp_path / "bad.plan"
    path.write_text(json.dumps(data))
    with pytest.raises(ValueError, match=message) as info:
        read_qgc_plan(path)
    assert str(path) in str(info.value)


def test_plan_that_is_not_json_reports_line_and_column(tmp_path: Path) -> None:
    path = tmp_path / "broken.plan"
    path.write_text('{\n  "fileType": "Plan",\n  oops\n}\n')
    with pytest.raises(ValueError, match=r"broken.plan: line 3 column 3: expected valid JSON"):
        read_qgc_plan(path)


def test_writing_a_plan_rejects_unrepresentable_items(tmp_path: Path, mission: list[MissionItemInt]) -> None:
    path = tmp_path / "x.plan"
    with pytest.raises(ValueError, match="mission_items: expected at least the home"):
        write_qgc_plan(path, [])
    with pytest.raises(ValueError, match=r"mission_items\[1\]: expected seq 1"):
        write_qgc_plan(path, [mission[0], mission[2]])
    with pytest.raises(ValueError, match=r"mission_items\[0\]: expected the home"):
        write_qgc_plan(path, [dataclasses.replace(mission[1], seq=0)])
    broken_fence = build_fence(100.0, 100.0, [], FRAME)[:3]  # 3 of the 4 announced vertices
    with pytest.raises(ValueError, match=r"fence_items\[0\]: polygon announces 4 vertices"):
        write_qgc_plan(path, mission, broken_fence)
    with pytest.raises(ValueError, match=r"fence_items\[0\]: expected mission_type 1"):
        write_qgc_plan(path, mission, mission)
    assert not path.exists()


# --- .waypoints ----------------------------------------------------------------------------------


def test_waypoints_round_trip_gives_identical_items(tmp_path: Path, mission: list[MissionItemInt]) -> None:
    path = tmp_path / "leader.waypoints"
    write_wpl(path, mission)
    assert read_wpl(path) == mission
    lines = path.read_text().splitlines()
    assert lines[0] == "QGC WPL 110"
    assert len(lines) == len(mission) + 1
    home_fields = lines[1].split("\t")
    assert len(home_fields) == 12
    assert home_fields[:4] == ["0", "1", "0", "16"]  # line 0 = home (the current item), frame GLOBAL
    assert lines[2].split("\t")[2] == "3"  # takeoff in GLOBAL_RELATIVE_ALT


def test_fence_round_trips_through_waypoints_with_its_mission_type(
    tmp_path: Path, fence: list[MissionItemInt]
) -> None:
    path = tmp_path / "fence.waypoints"
    write_wpl(path, fence)
    assert read_wpl(path, mission_type=MissionType.FENCE) == fence


def test_waypoints_reader_accepts_the_mavlink_example_with_spaces_and_crlf() -> None:
    text = (
        "QGC WPL 110\r\n"
        "0 1 0 16 0.149999999999999994 0 0 0 8.54800000000000004 47.3759999999999977 550 1\r\n"
        "1\t0\t3\t16\t0.15\t0\t0\tnan\t8.548\t47.376\t50\t1\r\n"
        "\r\n"
    )
    items = parse_wpl(text)
    assert [it.seq for it in items] == [0, 1]
    assert (items[0].current, items[0].frame, items[0].x, items[0].y, items[0].z) == (
        1,
        0,
        85480000,
        473760000,
        550.0,
    )
    assert items[1].frame == MAV_FRAME_GLOBAL_RELATIVE_ALT_INT
    assert math.isnan(items[1].param4)


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("", "line 1: expected the header 'QGC WPL 110'"),
        ("QGC WPL 100\n", "line 1: expected the header"),
        ("QGC WPL 110\n0\t0\t0\t16\t0\t0\t0\t0\t1\t2\t3\n", "line 2: expected 12 tab-separated fields"),
        ("QGC WPL 110\n0\t0\t0\t16\t0\tx\t0\t0\t1\t2\t3\t1\n", "line 2: PARAM2: expected a number, got 'x'"),
        ("QGC WPL 110\n0\t0\t0\t16.5\t0\t0\t0\t0\t1\t2\t3\t1\n", "line 2: COMMAND: expected an integer"),
        ("QGC WPL 110\n1\t0\t0\t16\t0\t0\t0\t0\t1\t2\t3\t1\n", "line 2: INDEX: expected 0, got 1"),
        ("QGC WPL 110\n0\t2\t0\t16\t0\t0\t0\t0\t1\t2\t3\t1\n", "line 2: CURRENT_WP: expected 0 or 1"),
        ("QGC WPL 110\n0\t0\t0\t16\t0\t0\t0\t0\t1\t2\tinf\t1\n", "line 2: ALT: expected a finite number"),
    ],
)
def test_malformed_waypoints_raise_value_error_naming_file_line_and_field(
    tmp_path: Path, text: str, message: str
) -> None:
    path = tmp_path / "bad.waypoints"
    path.write_text(text)
    with pytest.raises(ValueError, match=message) as info:
        read_wpl(path)
    assert str(path) in str(info.value)


# --- atomic writes -------------------------------------------------------------------------------


def _fail_replace(src: Any, dst: Any) -> None:
    raise OSError("simulated crash before rename")


@pytest.mark.parametrize("writer", ["plan", "waypoints", "text"])
def test_failed_atomic_write_leaves_the_old_file_intact_and_no_temp_file(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, mission: list[MissionItemInt], writer: str
) -> None:
    path = tmp_path / f"out.{writer}"
    path.write_text("old content\n")
    monkeypatch.setattr(os, "replace", _fail_replace)
    with pytest.raises(OSError, match="simulated crash"):
        if writer == "plan":
            write_qgc_plan(path, mission)
        elif writer == "waypoints":
            write_wpl(path, mission)
        else:
            atomic_write_text(path, "new content\n")
    assert path.read_text() == "old content\n"
    assert sorted(p.name for p in tmp_path.iterdir()) == [path.name]


def test_atomic_write_replaces_content_and_keeps_permissions(tmp_path: Path) -> None:
    path = tmp_path / "f.txt"
    path.write_text("old")
    os.chmod(path, 0o600)
    atomic_write_text(path, "new")
    assert path.read_text() == "new"
    assert stat.S_IMODE(path.stat().st_mode) == 0o600
    fresh = tmp_path / "g.txt"
    atomic_write_text(fresh, "x")
    assert stat.S_IMODE(fresh.stat().st_mode) == 0o644
    with pytest.raises(ValueError, match="parent folder"):
        atomic_write_text(tmp_path / "missing" / "h.txt", "x")
    with pytest.raises(ValueError, match="existing folder"):
        atomic_write_text(tmp_path, "x")
