"""The take-off part of mission building: no planned waypoint inside ArduPlane's take-off run (issue 9).

ArduPlane ends NAV_TAKEOFF straight ahead at its altitude and flies to the next
waypoint from where it is (no cross-track), so a waypoint behind the climb-out
point is flown back to.  These tests pin what the mission holds; the flight
itself is checked on ArduPlane SITL by ``benchmarks/arduplane_fly.py`` and
``tests/test_arduplane_sitl.py`` (homes at the start slots).
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest
from numpy.typing import NDArray

from gcs.geo.local_frame import GeoOrigin, LocalFrame
from gcs.mission.build import build_vehicle_mission
from gcs.mission.from_plan import build_mission_for_segments
from gcs.mission.mav_codes import (
    MAV_CMD_DO_CHANGE_SPEED,
    MAV_CMD_NAV_LOITER_UNLIM,
    MAV_CMD_NAV_TAKEOFF,
    MAV_CMD_NAV_WAYPOINT,
)
from gcs.mission.options import MissionOptions
from gcs.mission.takeoff import drop_takeoff_run, estimated_takeoff_run_m
from gcs.protocol.items import MissionItemInt

FRAME = LocalFrame(GeoOrigin(-35.38, 149.14, 584.0))
HEADING_RAD = math.radians(45.0)


def trajectory(duration_s: float = 60.0, rate_deg_s: float = 3.0, speed_m_s: float = 23.5,
               speed_after: tuple[float, float] | None = None, start: tuple[float, float] = (2000.0, 2000.0)
               ) -> NDArray[np.float64]:
    """A gentle constant-rate turn from ``start`` heading 45 deg: a waypoint every 15 deg (~117 m)."""
    t = np.arange(0.0, duration_s + 1e-9, 1.0)
    w = math.radians(rate_deg_s)
    h = HEADING_RAD + w * t
    r = speed_m_s / w
    x = start[0] + r * (np.sin(h) - math.sin(HEADING_RAD))
    y = start[1] - r * (np.cos(h) - math.cos(HEADING_RAD))
    v = np.full_like(t, speed_m_s)
    if speed_after is not None:
        v[t >= speed_after[0]] = speed_after[1]
    return np.column_stack([t, x, y, np.arctan2(np.sin(h), np.cos(h)), v])


def along_m(items: list[MissionItemInt], home: tuple[float, float]) -> NDArray[np.float64]:
    x, y = FRAME.to_local(np.array([it.x for it in items]) / 1e7, np.array([it.y for it in items]) / 1e7)
    return (np.asarray(x) - home[0]) * math.cos(HEADING_RAD) + (np.asarray(y) - home[1]) * math.sin(HEADING_RAD)


def nav_after_takeoff(items: list[MissionItemInt]) -> list[MissionItemInt]:
    return [it for it in items[2:] if it.command == MAV_CMD_NAV_WAYPOINT]


def test_first_waypoint_after_takeoff_lies_beyond_the_estimated_takeoff_run() -> None:
    samples = trajectory()
    opts = MissionOptions()
    items = build_vehicle_mission(samples, FRAME, opts)
    assert items[1].command == MAV_CMD_NAV_TAKEOFF
    assert items[1].z == pytest.approx(40.0)
    home = (float(samples[0, 1]), float(samples[0, 2]))
    first = nav_after_takeoff(items)[0]
    assert along_m([first], home)[0] >= estimated_takeoff_run_m(40.0) == opts.effective_takeoff_clearance_m


def test_only_the_waypoints_inside_the_run_are_left_out_and_the_rest_is_unchanged() -> None:
    samples = trajectory()
    home = (float(samples[0, 1]), float(samples[0, 2]))
    every = nav_after_takeoff(build_vehicle_mission(samples, FRAME, MissionOptions(takeoff_clearance_m=0.0)))
    kept = nav_after_takeoff(build_vehicle_mission(samples, FRAME, MissionOptions(takeoff_clearance_m=300.0)))
    a = along_m(every, home)
    inside = int(np.argmax(a >= 300.0))
    assert inside >= 2  # the test trajectory has waypoints inside the run to leave out
    assert np.all(a[:inside] < 300.0)
    assert [(it.x, it.y, it.z) for it in kept] == [(it.x, it.y, it.z) for it in every[inside:]]


def test_mission_keeps_seq_equal_to_index_and_one_current_item_after_the_drop() -> None:
    items = build_vehicle_mission(trajectory(), FRAME, MissionOptions())
    assert [it.seq for it in items] == list(range(len(items)))
    assert [it.current for it in items] == [1] + [0] * (len(items) - 1)
    assert items[-1].command == MAV_CMD_NAV_LOITER_UNLIM


def test_only_the_last_speed_change_inside_the_run_is_kept_before_the_first_waypoint() -> None:
    samples = trajectory(speed_after=(4.0, 18.0))  # the change starts ~90 m out, inside a 200 m run
    items = build_vehicle_mission(samples, FRAME, MissionOptions())
    assert items[2].command == MAV_CMD_DO_CHANGE_SPEED and items[2].param2 == pytest.approx(18.0)
    assert items[3].command == MAV_CMD_NAV_WAYPOINT
    assert sum(it.command == MAV_CMD_DO_CHANGE_SPEED for it in items) == 1


def test_a_trajectory_shorter_than_the_run_keeps_its_last_waypoint() -> None:
    samples = trajectory(duration_s=5.0)  # ~117 m
    every = nav_after_takeoff(build_vehicle_mission(samples, FRAME, MissionOptions(takeoff_clearance_m=0.0)))
    kept = nav_after_takeoff(build_vehicle_mission(samples, FRAME, MissionOptions()))
    assert len(every) >= 2
    assert [(it.x, it.y) for it in kept] == [(every[-1].x, every[-1].y)]


def test_clearance_is_measured_along_the_takeoff_heading_not_as_distance() -> None:
    # a waypoint 250 m to the side of a north-east take-off, 100 m ahead: inside a 200 m run
    home = (0.0, 0.0)
    ux, uy = math.cos(HEADING_RAD), math.sin(HEADING_RAD)
    side = (100.0 * ux - 250.0 * uy, 100.0 * uy + 250.0 * ux)
    ahead = (300.0 * ux, 300.0 * uy)
    wps = []
    for k, (x, y) in enumerate((side, ahead)):
        lat, lon = FRAME.to_wgs84(x, y)
        wps.append(MissionItemInt(seq=2 + k, frame=6, command=MAV_CMD_NAV_WAYPOINT, x=round(lat * 1e7),
                                  y=round(lon * 1e7), z=120.0))
    assert drop_takeoff_run(wps, FRAME, home, HEADING_RAD, 200.0) == wps[1:]
    assert drop_takeoff_run(wps, FRAME, home, HEADING_RAD, 0.0) == wps


def test_missions_without_takeoff_keep_every_waypoint() -> None:
    samples = trajectory()
    with_all = build_vehicle_mission(samples, FRAME, MissionOptions(), include_takeoff=False)
    zero = build_vehicle_mission(samples, FRAME, MissionOptions(takeoff_clearance_m=0.0), include_takeoff=False)
    assert with_all == zero
    plan = {"format": "mts-gcs-plan", "version": 1, "vehicles": ["leader"],
            "trajectories": {"leader": samples.tolist()},
            "segments": [{"t_start_s": 0.0, "t_end_s": 10.0}, {"t_start_s": 10.0, "t_end_s": 60.0}]}
    later = build_mission_for_segments(plan, "leader", [1], FRAME, MissionOptions())  # no take-off
    assert MAV_CMD_NAV_TAKEOFF not in [it.command for it in later]
    later_all = build_mission_for_segments(plan, "leader", [1], FRAME, MissionOptions(takeoff_clearance_m=0.0))
    assert later == later_all


def test_an_explicit_takeoff_altitude_moves_the_estimated_run() -> None:
    low = MissionOptions(takeoff_altitude_m=20.0).effective_takeoff_clearance_m
    high = MissionOptions(takeoff_altitude_m=120.0).effective_takeoff_clearance_m
    assert low < MissionOptions().effective_takeoff_clearance_m < high
    assert replace(MissionOptions(), takeoff_clearance_m=55.0).effective_takeoff_clearance_m == 55.0
