"""Tests for gcs.mission.build, placement, fence and from_plan: trajectory -> MAVLink mission items, geofence."""

from __future__ import annotations

import math
from dataclasses import replace
from typing import Any

import numpy as np
import pytest
from numpy.typing import NDArray
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from gcs.geo.local_frame import GeoOrigin, LocalFrame
from gcs.mission import mav_codes as mb
from gcs.mission.build import build_segment_items, build_vehicle_mission, last_commanded_speed
from gcs.mission.fence import build_fence
from gcs.mission.from_plan import build_mission_for_segments, fence_from_plan, missions_from_plan
from gcs.mission.mav_codes import (
    MAV_CMD_DO_CHANGE_SPEED,
    MAV_CMD_NAV_FENCE_POLYGON_VERTEX_EXCLUSION,
    MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION,
    MAV_CMD_NAV_LOITER_UNLIM,
    MAV_CMD_NAV_TAKEOFF,
    MAV_CMD_NAV_WAYPOINT,
    MAV_FRAME_GLOBAL,
    MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
)
from gcs.mission.options import MissionOptions
from gcs.protocol.items import MissionItemInt, MissionType

FRAME = LocalFrame(GeoOrigin(47.397742, 8.545594, 488.0))
OPTS = MissionOptions()


def make_trajectory(
    pieces: list[tuple[float, float, float]], dt_s: float = 1.0, heading0_rad: float = 0.0
) -> NDArray[np.float64]:
    """Sample a piecewise constant-turn-rate path exactly.

    ``pieces`` are ``(duration_s, turn_rate_rad_s, speed_m_s)``; the path starts
    at the origin heading ``heading0_rad``.  Speed is piecewise constant.
    """
    starts = [(0.0, 0.0, 0.0, heading0_rad)]  # t, x, y, h at the start of each piece
    for duration, rate, speed in pieces:
        t, x, y, h = starts[-1]
        x2, y2, h2 = _advance(x, y, h, rate, speed, duration)
        starts.append((t + duration, x2, y2, h2))
    t_end = starts[-1][0]
    times = np.arange(0.0, t_end + 1e-9, dt_s)
    rows = []
    for t in times:
        k = min(int(np.searchsorted([s[0] for s in starts[1:]], t, side="right")), len(pieces) - 1)
        t0, x0, y0, h0 = starts[k]
        _, rate, speed = pieces[k]
        x, y, h = _advance(x0, y0, h0, rate, speed, t - t0)
        rows.append([t, x, y, math.atan2(math.sin(h), math.cos(h)), speed])
    return np.array(rows)


def _advance(
    x: float, y: float, h: float, rate: float, speed: float, tau: float
) -> tuple[float, float, float]:
    if rate == 0.0:
        return x + speed * tau * math.cos(h), y + speed * tau * math.sin(h), h
    h2 = h + rate * tau
    r = speed / rate
    return x + r * (math.sin(h2) - math.sin(h)), y - r * (math.cos(h2) - math.cos(h)), h2


ARC_RATE = 0.1  # rad/s, radius 200 m at 20 m/s
ARC_S = math.pi / ARC_RATE
# straight east 600 m, 180 deg left arc (centre (600, 200)), straight west 400 m, then 25 m/s
SYNTHETIC = [(30.0, 0.0, 20.0), (ARC_S, ARC_RATE, 20.0), (20.0, 0.0, 20.0), (20.0, 0.0, 25.0)]


def local_xy(items: list[MissionItemInt]) -> NDArray[np.float64]:
    lat = np.array([it.x for it in items]) / 1e7
    lon = np.array([it.y for it in items]) / 1e7
    x, y = FRAME.to_local(lat, lon)
    return np.column_stack((x, y))


def waypoints(items: list[MissionItemInt]) -> list[MissionItemInt]:
    return [it for it in items if it.command == MAV_CMD_NAV_WAYPOINT and it.seq > 0]


def distance_to_synthetic_path(p: NDArray[np.float64]) -> NDArray[np.float64]:
    """Distance from points to the synthetic straight-arc-straight path."""
    x, y = p[:, 0], p[:, 1]
    d1 = np.where((x >= 0) & (x <= 600), np.abs(y), np.inf)
    d3 = np.where(x <= 600, np.abs(y - 400.0), np.inf)
    ang = np.arctan2(y - 200.0, x - 600.0)
    d2 = np.where(np.abs(ang) <= math.pi / 2 + 1e-9, np.abs(np.hypot(x - 600, y - 200) - 200.0), np.inf)
    return np.minimum(np.minimum(d1, d2), d3)


@pytest.fixture(scope="module")
def synthetic_mission() -> tuple[NDArray[np.float64], list[MissionItemInt]]:
    samples = make_trajectory(SYNTHETIC)
    # clearance 0: these tests are about the placement rule; the take-off run has tests of its own
    return samples, build_vehicle_mission(samples, FRAME, replace(OPTS, takeoff_clearance_m=0.0))


def test_constants_match_pymavlink() -> None:
    for name in [n for n in mb.__all__ if n.startswith("MAV_")]:
        assert getattr(mb, name) == getattr(mavlink2, name), name


def test_mission_starts_with_home_then_takeoff_and_ends_with_loiter(synthetic_mission: Any) -> None:
    samples, items = synthetic_mission
    assert [it.seq for it in items] == list(range(len(items)))
    home, takeoff, last = items[0], items[1], items[-1]
    assert (home.command, home.frame, home.current) == (MAV_CMD_NAV_WAYPOINT, MAV_FRAME_GLOBAL, 1)
    assert home.z == pytest.approx(488.0)
    assert takeoff.command == MAV_CMD_NAV_TAKEOFF
    assert takeoff.param1 == pytest.approx(15.0)
    assert takeoff.frame == MAV_FRAME_GLOBAL_RELATIVE_ALT_INT
    assert takeoff.z == pytest.approx(OPTS.effective_takeoff_altitude_m)
    assert last.command == MAV_CMD_NAV_LOITER_UNLIM
    np.testing.assert_allclose(local_xy([home, takeoff])[0], samples[0, 1:3], atol=0.02)
    np.testing.assert_allclose(local_xy([last])[0], samples[-1, 1:3], atol=0.02)
    assert [it.current for it in items] == [1] + [0] * (len(items) - 1)  # exactly one current item: home
    assert all(it.mission_type == MissionType.MISSION for it in items)


def test_waypoints_use_relative_alt_int_frame_with_acceptance_radius(synthetic_mission: Any) -> None:
    _, items = synthetic_mission
    wps = waypoints(items)
    assert len(wps) > 10
    for wp in wps:
        assert wp.frame == MAV_FRAME_GLOBAL_RELATIVE_ALT_INT
        assert wp.z == pytest.approx(120.0)
        assert wp.param2 == pytest.approx(60.0)
        assert isinstance(wp.x, int) and isinstance(wp.y, int)


def test_arc_gets_a_waypoint_at_least_every_15_degrees_on_the_path(synthetic_mission: Any) -> None:
    _, items = synthetic_mission
    xy = local_xy(waypoints(items))
    assert np.max(distance_to_synthetic_path(xy)) < 0.05  # on the path (1e-7 deg rounding ~ 1 cm)
    centre = np.array([600.0, 200.0])
    on_arc = np.abs(np.hypot(*(xy - centre).T) - 200.0) < 0.05
    on_arc &= xy[:, 0] >= 600.0 - 1e-6
    ang = np.unwrap(np.arctan2(xy[on_arc, 1] - 200.0, xy[on_arc, 0] - 600.0))
    assert ang[0] == pytest.approx(-math.pi / 2, abs=1e-4)  # arc start is a waypoint
    steps_deg = np.degrees(np.diff(ang))
    assert np.all(steps_deg > 0)
    assert np.all(steps_deg <= 15.0 + 0.01)  # 0.01 deg: lat/lon rounding to 1e-7 deg
    assert np.degrees(ang[-1] - ang[0]) > 180.0 - 15.0
    assert on_arc.sum() >= 13  # 180 / 15 = 12 parts -> at least 13 points


def test_each_straight_arc_junction_has_a_waypoint(synthetic_mission: Any) -> None:
    _, items = synthetic_mission
    xy = local_xy(waypoints(items))
    # arc entry falls on a sample (t = 30 s): exact
    assert np.min(np.hypot(*(xy - [600.0, 0.0]).T)) < 0.05
    # arc exit falls between samples 61 and 62: a waypoint within one time step (20 m)
    assert np.min(np.hypot(*(xy - [600.0, 400.0]).T)) < 20.0
    # the straights carry no other waypoints: first straight = start + junction only
    first_straight = (np.abs(xy[:, 1]) < 0.05) & (xy[:, 0] < 600.0 - 0.05)
    assert first_straight.sum() == 1


def test_do_change_speed_precedes_the_first_leg_at_the_new_speed(synthetic_mission: Any) -> None:
    samples, items = synthetic_mission
    speed_items = [(k, it) for k, it in enumerate(items) if it.command == MAV_CMD_DO_CHANGE_SPEED]
    assert [it.param2 for _, it in speed_items] == [pytest.approx(20.0), pytest.approx(25.0)]
    for k, it in speed_items:
        assert (it.param1, it.param3) == (0.0, -1.0)
        assert items[k + 1].command == MAV_CMD_NAV_WAYPOINT
    k0, _ = speed_items[0]
    assert items[k0 - 1].command == MAV_CMD_NAV_TAKEOFF  # initial speed right after takeoff
    k1, _ = speed_items[1]
    # the waypoint before the change is the last sample planned at 20 m/s
    last_slow = int(np.flatnonzero(samples[:, 4] < 22.0)[-1])
    np.testing.assert_allclose(local_xy([items[k1 - 1]])[0], samples[last_slow, 1:3], atol=0.05)


def test_fast_turn_is_interpolated_on_the_arc_when_one_step_exceeds_the_heading_step() -> None:
    rate = 2 * math.pi / 16.0  # 22.5 deg per 1 s sample, full circle in 16 s
    radius = 20.0 / rate
    samples = make_trajectory([(5.0, 0.0, 20.0), (16.0, rate, 20.0), (5.0, 0.0, 20.0)])
    items = build_segment_items(samples, FRAME, OPTS)
    xy = local_xy([it for it in items if it.command == MAV_CMD_NAV_WAYPOINT])
    centre = np.array([100.0, radius])
    on_arc = np.abs(np.hypot(*(xy - centre).T) - radius) < 0.05
    ang = np.unwrap(np.arctan2(xy[on_arc, 1] - centre[1], xy[on_arc, 0] - centre[0]))
    # 360 / 24 parts; 1e-7 deg lat/lon rounding (~1 cm) blurs angles at 51 m radius by ~0.01 deg
    np.testing.assert_allclose(np.degrees(np.diff(ang)), 15.0, atol=0.02)
    assert np.degrees(ang[-1] - ang[0]) == pytest.approx(360.0, abs=0.02)
    assert len(xy) == 1 + 25 + 1  # start, 25 arc points (both arc ends included), end


def test_s_turn_reversal_is_a_junction() -> None:
    # 40 deg left then 40 deg right: each piece needs 3 parts, the reversal is kept
    rate = math.radians(10.0)
    samples = make_trajectory([(4.0, rate, 20.0), (4.0, -rate, 20.0)])
    items = build_segment_items(samples, FRAME, OPTS)
    xy = local_xy([it for it in items if it.command == MAV_CMD_NAV_WAYPOINT])
    np.testing.assert_allclose(
        np.min(np.hypot(*(xy - samples[4, 1:3]).T)), 0.0, atol=0.05
    )  # sample 4 is the reversal
    assert len(xy) == 1 + 3 + 3  # start, 3 parts of 40 deg left, 3 parts of 40 deg right


def test_straight_line_keeps_only_its_ends() -> None:
    samples = make_trajectory([(50.0, 0.0, 20.0)])
    items = build_segment_items(samples, FRAME, OPTS, start_seq=5)
    assert [it.command for it in items] == [
        MAV_CMD_DO_CHANGE_SPEED,
        MAV_CMD_NAV_WAYPOINT,
        MAV_CMD_NAV_WAYPOINT,
    ]
    assert [it.seq for it in items] == [5, 6, 7]


def test_last_commanded_speed_suppresses_or_issues_the_initial_speed_command() -> None:
    samples = make_trajectory([(10.0, 0.0, 20.0)])
    same = build_segment_items(samples, FRAME, OPTS, last_commanded_speed_m_s=20.2)
    assert all(it.command != MAV_CMD_DO_CHANGE_SPEED for it in same)
    other = build_segment_items(samples, FRAME, OPTS, last_commanded_speed_m_s=18.0)
    assert other[0].command == MAV_CMD_DO_CHANGE_SPEED and other[0].param2 == pytest.approx(20.0)
    no_initial = build_segment_items(samples, FRAME, MissionOptions(command_initial_speed=False))
    assert all(it.command != MAV_CMD_DO_CHANGE_SPEED for it in no_initial)


def test_speed_within_tolerance_gives_no_change_command() -> None:
    samples = make_trajectory([(10.0, 0.0, 20.0), (10.0, 0.0, 20.4)])
    items = build_segment_items(samples, FRAME, OPTS)
    assert sum(it.command == MAV_CMD_DO_CHANGE_SPEED for it in items) == 1  # only the initial one


def test_home_position_option_and_no_takeoff_no_loiter() -> None:
    samples = make_trajectory([(10.0, 0.0, 20.0)])
    items = build_vehicle_mission(
        samples, FRAME, OPTS, home_m=(-50.0, 25.0), include_takeoff=False, final_loiter=False
    )
    np.testing.assert_allclose(local_xy(items[:1])[0], [-50.0, 25.0], atol=0.02)
    assert MAV_CMD_NAV_TAKEOFF not in [it.command for it in items]
    assert items[-1].command == MAV_CMD_NAV_WAYPOINT
    loiter = build_vehicle_mission(samples, FRAME, MissionOptions(loiter_radius_m=-150.0))[-1]
    assert loiter.param3 == pytest.approx(-150.0)


@pytest.mark.parametrize(
    ("samples", "message"),
    [
        (np.zeros((5, 4)), "shape"),
        (np.zeros((1, 5)), "at least 2 rows"),
        ([[0, 0, 0, 0, 20], [1, 0, 0, 0]], "samples"),
        (
            np.array([[0, 0, 0, 0, 20], [1, 0, 0, 0, 20], [2, 0, 0, 0, 20], [3, math.nan, 0, 0, 20]]),
            "x_m row 3",
        ),
        (np.array([[0, 0, 0, 0, 20], [0, 1, 0, 0, 20]]), "t_s must strictly increase"),
        (np.array([[0, 0, 0, 0, 20], [1, 1, 0, 0, 0]]), "speed_m_s must be > 0"),
        (np.array([[0, 0, 0, math.inf, 20], [1, 1, 0, 0, 20]]), "heading_rad"),
    ],
)
def test_bad_samples_raise_value_error_naming_the_field(samples: Any, message: str) -> None:
    with pytest.raises(ValueError, match=message):
        build_vehicle_mission(samples, FRAME, OPTS)


@pytest.mark.parametrize(
    ("kwargs", "field"),
    [
        ({"altitude_m": 0.0}, "altitude_m"),
        ({"max_heading_step_deg": 0.0}, "max_heading_step_deg"),
        ({"max_heading_step_deg": math.nan}, "max_heading_step_deg"),
        ({"acceptance_radius_m": -1.0}, "acceptance_radius_m"),
        ({"speed_tolerance_m_s": 0.0}, "speed_tolerance_m_s"),
        ({"takeoff_altitude_m": -5.0}, "takeoff_altitude_m"),
        ({"takeoff_pitch_deg": 60.0}, "takeoff_pitch_deg"),
        ({"takeoff_clearance_m": -1.0}, "takeoff_clearance_m"),
        ({"takeoff_clearance_m": math.nan}, "takeoff_clearance_m"),
        ({"loiter_radius_m": math.inf}, "loiter_radius_m"),
        ({"turn_rate_tolerance_deg_s": 0.0}, "turn_rate_tolerance_deg_s"),
    ],
)
def test_mission_options_reject_bad_values_naming_the_field(kwargs: dict[str, Any], field: str) -> None:
    with pytest.raises(ValueError, match=field):
        MissionOptions(**kwargs)


def test_takeoff_altitude_defaults_to_40_m_or_the_cruise_altitude_when_lower() -> None:
    assert MissionOptions(altitude_m=150.0).effective_takeoff_altitude_m == 40.0
    assert MissionOptions(altitude_m=30.0).effective_takeoff_altitude_m == 30.0
    assert MissionOptions(altitude_m=150.0, takeoff_altitude_m=150.0).effective_takeoff_altitude_m == 150.0


# --- plan.json -----------------------------------------------------------------------------------


def make_plan() -> dict[str, Any]:
    leader = make_trajectory(SYNTHETIC)
    follower = leader.copy()
    follower[:, 2] -= 300.0
    follower[:, 4] = np.where(leader[:, 0] > 40.0, 22.0, 20.0)
    return {
        "format": "mts-gcs-plan",
        "version": 1,
        "scenario": {"area": {"width_m": 2000.0, "height_m": 1500.0}, "obstacles": []},
        "grown_obstacles_m": [[[900.0, 900.0], [1100.0, 900.0], [1100.0, 1100.0], [900.0, 900.0]]],
        "dt_s": 1.0,
        "vehicles": ["leader", "follower_1"],
        "segments": [
            {"index": 0, "t_start_s": 0.0, "t_end_s": 50.0, "waypoint_m": [0, 0], "final_heading_rad": 0.0},
            {"index": 1, "t_start_s": 50.0, "t_end_s": 101.0, "waypoint_m": [0, 0], "final_heading_rad": 0.0},
        ],
        "trajectories": {"leader": leader.tolist(), "follower_1": follower.tolist()},
    }


def test_missions_from_plan_builds_one_full_mission_per_vehicle() -> None:
    plan = make_plan()
    missions = missions_from_plan(plan, FRAME, OPTS)
    assert list(missions) == ["leader", "follower_1"]
    for name, items in missions.items():
        assert items[0].command == MAV_CMD_NAV_WAYPOINT and items[0].frame == MAV_FRAME_GLOBAL
        assert items[1].command == MAV_CMD_NAV_TAKEOFF
        assert items[-1].command == MAV_CMD_NAV_LOITER_UNLIM
        home_xy = np.array(plan["trajectories"][name][0][1:3])
        np.testing.assert_allclose(local_xy(items[:1])[0], home_xy, atol=0.02)
    follower_speeds = [it.param2 for it in missions["follower_1"] if it.command == MAV_CMD_DO_CHANGE_SPEED]
    assert follower_speeds == [pytest.approx(20.0), pytest.approx(22.0)]


def test_mission_for_a_later_segment_keeps_home_and_slices_the_trajectory() -> None:
    plan = make_plan()
    items = build_mission_for_segments(plan, "leader", [1], FRAME, OPTS)
    assert items[0].command == MAV_CMD_NAV_WAYPOINT and items[0].seq == 0
    np.testing.assert_allclose(local_xy(items[:1])[0], [0.0, 0.0], atol=0.02)  # home = first sample
    assert MAV_CMD_NAV_TAKEOFF not in [it.command for it in items]
    assert items[-1].command == MAV_CMD_NAV_LOITER_UNLIM
    wps = local_xy(waypoints(items))
    leader = np.array(plan["trajectories"]["leader"])
    np.testing.assert_allclose(wps[0], leader[50, 1:3], atol=0.02)  # first waypoint at t_start_s
    np.testing.assert_allclose(wps[-1], leader[101, 1:3], atol=0.02)
    first = build_mission_for_segments(plan, "leader", [0], FRAME, OPTS)
    assert first[1].command == MAV_CMD_NAV_TAKEOFF
    both = build_mission_for_segments(plan, "leader", [0, 1], FRAME, OPTS)
    assert both == missions_from_plan(plan, FRAME, OPTS)["leader"]


def _mavsdk_upload_problem(items: list[MissionItemInt]) -> str | None:
    """MAVSDK 4.x's checks before an upload (``UploadWorkItem::start``), or None when it would send the list."""
    if not items:
        return "no items"
    if [it.seq for it in items] != list(range(len(items))):
        return "seq is not the list index"
    if sum(it.current for it in items) != 1:
        return f"current sums to {sum(it.current for it in items)}, expected exactly 1"
    if len({it.mission_type for it in items}) != 1:
        return "mixed mission types"
    return None


def test_every_built_mission_and_fence_has_exactly_one_current_item_the_first() -> None:
    plan = make_plan()
    samples = make_trajectory([(10.0, 0.0, 20.0)])
    built = [
        *missions_from_plan(plan, FRAME, OPTS).values(),
        build_mission_for_segments(plan, "follower_1", [1], FRAME, OPTS),  # no takeoff
        build_mission_for_segments(plan, "leader", [1], FRAME, OPTS, final_loiter=False, last_commanded_speed_m_s=20.0),
        build_vehicle_mission(samples, FRAME, OPTS, include_takeoff=False, final_loiter=False),
        fence_from_plan(plan, FRAME),
        build_fence(100.0, 100.0, [], FRAME),
    ]
    for items in built:
        assert _mavsdk_upload_problem(items) is None
        assert [it.current for it in items] == [1] + [0] * (len(items) - 1)
    # the stretch builder makes items to append after a home: none of them is current
    assert all(it.current == 0 for it in build_segment_items(samples, FRAME, OPTS, start_seq=1))


@pytest.mark.parametrize(
    ("mutate", "vehicle", "indices", "message"),
    [
        (lambda p: p.update(format="other"), "leader", [0], "plan.format"),
        (lambda p: p.update(version=2), "leader", [0], "plan.version"),
        (lambda p: None, "follower_9", [0], "follower_9"),
        (lambda p: None, "leader", [], "segment_indices"),
        (lambda p: None, "leader", [1, 0], "consecutive"),
        (lambda p: None, "leader", [2], r"\[0, 1\]"),
        (lambda p: p["trajectories"].pop("leader"), "leader", [0], "plan.trajectories.leader"),
        (lambda p: p["trajectories"]["leader"][3].__setitem__(2, math.nan), "leader", [0], "y_m row 3"),
    ],
)
def test_malformed_plan_raises_value_error_naming_the_field(
    mutate: Any, vehicle: str, indices: list[int], message: str
) -> None:
    plan = make_plan()
    mutate(plan)
    with pytest.raises(ValueError, match=message):
        build_mission_for_segments(plan, vehicle, indices, FRAME, OPTS)


# --- fence ---------------------------------------------------------------------------------------


def test_fence_has_area_inclusion_and_obstacle_exclusions() -> None:
    plan = make_plan()
    fence = fence_from_plan(plan, FRAME)
    assert [it.seq for it in fence] == list(range(len(fence)))
    assert all(it.mission_type == MissionType.FENCE and it.frame == MAV_FRAME_GLOBAL for it in fence)
    inc = [it for it in fence if it.command == MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION]
    exc = [it for it in fence if it.command == MAV_CMD_NAV_FENCE_POLYGON_VERTEX_EXCLUSION]
    assert len(inc) == 4 and all(it.param1 == 4.0 for it in inc)
    assert len(exc) == 3 and all(it.param1 == 3.0 for it in exc)  # closed ring: repeat dropped
    np.testing.assert_allclose(local_xy(inc), [[0, 0], [2000, 0], [2000, 1500], [0, 1500]], atol=0.02)
    np.testing.assert_allclose(local_xy(exc), [[900, 900], [1100, 900], [1100, 1100]], atol=0.02)


def test_fence_rejects_degenerate_obstacles_and_bad_area() -> None:
    with pytest.raises(ValueError, match=r"grown_obstacles_m\[1\]"):
        build_fence(100.0, 100.0, [[[0, 0], [1, 0], [1, 1]], [[0, 0], [1, 1]]], FRAME)
    with pytest.raises(ValueError, match=r"grown_obstacles_m\[0\]"):
        build_fence(100.0, 100.0, [[[0.0, 0.0], [1.0, math.nan], [1.0, 1.0]]], FRAME)
    with pytest.raises(ValueError, match="area_height_m"):
        build_fence(100.0, -1.0, [], FRAME)
    assert len(build_fence(100.0, 100.0, [], FRAME)) == 4


def test_file_frame_mapping_round_trips_the_frames_mts_gcs_uses() -> None:
    for frame in (mb.MAV_FRAME_GLOBAL, mb.MAV_FRAME_MISSION, mb.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, 11):
        assert mb.from_file_frame(mb.to_file_frame(frame)) == frame
    assert mb.to_file_frame(MAV_FRAME_GLOBAL_RELATIVE_ALT_INT) == mb.MAV_FRAME_GLOBAL_RELATIVE_ALT


def test_heading_wrap_through_pi_is_not_mistaken_for_a_full_turn() -> None:
    # start heading 170 deg, turn 40 deg left through +-180 deg (heading column wraps to -170)
    rate = math.radians(10.0)
    samples = make_trajectory([(4.0, rate, 20.0)], heading0_rad=math.radians(170.0))
    assert samples[:, 3].min() < 0 < samples[:, 3].max()  # the column really wraps
    items = build_segment_items(samples, FRAME, OPTS)
    assert sum(it.command == MAV_CMD_NAV_WAYPOINT for it in items) == 1 + 3  # 40 deg -> 3 parts


def test_two_samples_turning_more_than_the_step_are_split_on_their_arc() -> None:
    rate = math.radians(45.0)
    samples = make_trajectory([(1.0, rate, 20.0)])
    items = build_segment_items(samples, FRAME, OPTS)
    xy = local_xy([it for it in items if it.command == MAV_CMD_NAV_WAYPOINT])
    assert len(xy) == 1 + 3  # 45 deg -> 3 parts of 15 deg
    radius = 20.0 / rate
    np.testing.assert_allclose(np.hypot(xy[:, 0], xy[:, 1] - radius), radius, atol=0.02)


def test_last_commanded_speed_chains_segment_uploads() -> None:
    plan = make_plan()
    first = build_mission_for_segments(plan, "follower_1", [0], FRAME, OPTS)
    assert last_commanded_speed(first) == pytest.approx(22.0)
    second = build_mission_for_segments(
        plan, "follower_1", [1], FRAME, OPTS, last_commanded_speed_m_s=last_commanded_speed(first)
    )
    assert all(it.command != MAV_CMD_DO_CHANGE_SPEED for it in second)  # still 22 m/s: nothing to send
    assert last_commanded_speed(second) is None
