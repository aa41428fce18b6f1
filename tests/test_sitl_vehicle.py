"""Behaviour of the simulated fixed-wing aircraft, its guidance and its telemetry."""

from __future__ import annotations

import math

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from gcs.protocol.detection import decode_detections
from gcs.protocol.items import MissionItemInt
from sitl_stub import guidance, telemetry
from sitl_stub.vehicle import (
    AirframeParams,
    CommandResult,
    FixedWingSim,
    FlightMode,
    MissionCurrentChanged,
    MissionEndAction,
    MissionItemReached,
    MissionRejected,
    SimEvent,
    StartState,
    StatusText,
    TargetDetected,
)

DT_S = 0.05
REL = mavlink2.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT


def _nav(
    sim: FixedWingSim,
    seq: int,
    x_m: float,
    y_m: float,
    alt_m: float = 100.0,
    command: int = 16,
    **params: float,
) -> MissionItemInt:
    lat, lon = sim.frame.to_wgs84(x_m, y_m)
    return MissionItemInt(
        seq=seq, frame=REL, command=command, x=round(lat * 1e7), y=round(lon * 1e7), z=alt_m, **params
    )  # type: ignore[arg-type]


def _home(sim: FixedWingSim) -> MissionItemInt:
    return _nav(sim, 0, 0.0, 0.0, 0.0)


def _run(sim: FixedWingSim, seconds: float) -> list[SimEvent]:
    events: list[SimEvent] = []
    for _ in range(round(seconds / DT_S)):
        events.extend(sim.step(DT_S))
    return events


def _airborne_sim(**kwargs: object) -> FixedWingSim:
    return FixedWingSim(start=StartState(airborne=True, altitude_m=100.0), **kwargs)  # type: ignore[arg-type]


def _reached(events: list[SimEvent]) -> list[int]:
    return [e.seq for e in events if isinstance(e, MissionItemReached)]


# --------------------------------------------------------------------------- guidance


def test_min_turn_radius_matches_paper_formula() -> None:
    bank = math.radians(33.0)
    n = 1.0 / math.cos(bank)
    expected = 57.0**2 / (9.80665 * math.sqrt(n * n - 1.0))
    assert guidance.min_turn_radius_m(57.0, bank) == pytest.approx(expected)
    assert guidance.max_turn_rate_rad_s(57.0, bank) == pytest.approx(57.0 / expected)


def test_l1_waypoint_turns_towards_track_from_either_side() -> None:
    limit = guidance.max_turn_rate_rad_s(20.0, 0.6)
    right_of_track = guidance.l1_waypoint((0.0, -50.0), 0.0, 20.0, (0.0, 0.0), (1000.0, 0.0), limit)
    left_of_track = guidance.l1_waypoint((0.0, 50.0), 0.0, 20.0, (0.0, 0.0), (1000.0, 0.0), limit)
    assert right_of_track.turn_rate_rad_s > 0.0  # counter-clockwise, back north to the track
    assert left_of_track.turn_rate_rad_s < 0.0
    assert abs(right_of_track.turn_rate_rad_s) <= limit
    assert right_of_track.crosstrack_m == pytest.approx(-50.0)


def test_l1_loiter_rejects_bad_direction() -> None:
    with pytest.raises(ValueError, match="direction"):
        guidance.l1_loiter((0.0, 0.0), 0.0, 20.0, (100.0, 0.0), 50.0, 0, 1.0)


def test_passed_finish_line_is_the_perpendicular_plane_through_the_waypoint() -> None:
    assert guidance.passed_finish_line((1000.0, 900.0), (0.0, 0.0), (1000.0, 0.0))
    assert not guidance.passed_finish_line((999.9, 0.0), (0.0, 0.0), (1000.0, 0.0))


# --------------------------------------------------------------------------- flight


def test_turn_rate_never_exceeds_speed_over_min_turn_radius() -> None:
    sim = _airborne_sim()
    sim.set_mission(
        [_home(sim), _nav(sim, 1, -2000.0, 0.0), _nav(sim, 2, -2000.0, 2000.0), _nav(sim, 3, 500.0, -500.0)]
    )
    sim.set_mode(FlightMode.AUTO)
    ratios = []
    for _ in range(round(200.0 / DT_S)):
        sim.step(DT_S)
        limit = sim.speed_m_s / guidance.min_turn_radius_m(sim.speed_m_s, sim.params.max_bank_rad)
        ratios.append(abs(sim.turn_rate_rad_s) / limit)
    assert max(ratios) <= 1.0 + 1e-9
    assert max(ratios) > 0.99  # the sharp turns do saturate


def test_square_mission_from_the_ground_reaches_every_waypoint_in_order() -> None:
    sim = FixedWingSim()
    items = [
        _home(sim),
        MissionItemInt(seq=1, frame=REL, command=mavlink2.MAV_CMD_NAV_TAKEOFF, z=100.0),
        _nav(sim, 2, 3000.0, 0.0),
        _nav(sim, 3, 3000.0, 3000.0),
        _nav(sim, 4, 0.0, 3000.0),
        _nav(sim, 5, 0.0, 0.0),
    ]
    sim.set_mission(items)
    assert sim.set_mode(FlightMode.AUTO).result == CommandResult.ACCEPTED
    assert sim.arm().result == CommandResult.ACCEPTED
    events = _run(sim, 300.0)
    assert _reached(events) == [1, 2, 3, 4, 5]
    currents = [e.seq for e in events if isinstance(e, MissionCurrentChanged)]
    assert currents == [1, 2, 3, 4, 5]  # seq 1 queued by set_mission, reported by the first step
    assert sim.mission_complete
    assert sim.mode == FlightMode.RTL  # ArduPlane: mission end -> RTL
    assert sim.altitude_m == pytest.approx(100.0, abs=1.0)


def test_waypoint_passed_through_its_perpendicular_plane_counts_as_reached() -> None:
    sim = _airborne_sim()
    # Waypoint 400 m north of the straight line: never inside 10 m, but the plane is crossed.
    sim.set_mission(
        [
            _home(sim),
            _nav(sim, 1, 2000.0, 0.0, param2=10.0),
            _nav(sim, 2, 2000.0, 40.0, param2=1.0),
            _nav(sim, 3, 6000.0, 40.0),
        ]
    )
    sim.set_mode(FlightMode.AUTO)
    events = _run(sim, 100.0)
    texts = [e.text for e in events if isinstance(e, StatusText)]
    assert _reached(events)[:2] == [1, 2]
    assert any(t.startswith("Passed waypoint #") for t in texts)


def test_do_change_speed_changes_airspeed_within_limits() -> None:
    sim = _airborne_sim()
    sim.set_mission(
        [
            _home(sim),
            MissionItemInt(seq=1, frame=2, command=mavlink2.MAV_CMD_DO_CHANGE_SPEED, param2=45.0),
            _nav(sim, 2, 8000.0, 0.0),
        ]
    )
    sim.set_mode(FlightMode.AUTO)
    _run(sim, 30.0)
    assert sim.commanded_speed_m_s == 45.0
    assert sim.speed_m_s == pytest.approx(45.0, abs=0.1)
    outcome = sim.handle_command(mavlink2.MAV_CMD_DO_CHANGE_SPEED, [0.0, 500.0, 0, 0, 0, 0, 0])
    assert outcome.result == CommandResult.ACCEPTED
    _run(sim, 30.0)
    assert sim.speed_m_s == pytest.approx(sim.params.max_speed_m_s, abs=0.1)


def test_do_change_speed_between_waypoints_runs_when_the_previous_one_completes() -> None:
    sim = _airborne_sim()
    sim.set_mission(
        [
            _home(sim),
            _nav(sim, 1, 2000.0, 0.0),
            MissionItemInt(seq=2, frame=2, command=mavlink2.MAV_CMD_DO_CHANGE_SPEED, param2=65.0),
            _nav(sim, 3, 8000.0, 0.0),
        ]
    )
    sim.set_mode(FlightMode.AUTO)
    while sim.current_seq != 3:
        sim.step(DT_S)
        if sim.current_seq == 1:
            assert sim.commanded_speed_m_s == sim.params.cruise_speed_m_s
    assert sim.commanded_speed_m_s == 65.0
    assert math.hypot(sim.x_m - 2000.0, sim.y_m) <= sim.params.waypoint_radius_m + 5.0


@pytest.mark.parametrize(("param3", "direction"), [(800.0, -1), (-800.0, +1)])
def test_loiter_unlim_circles_at_the_loiter_radius(param3: float, direction: int) -> None:
    sim = _airborne_sim()
    centre = (2000.0, 1000.0)
    sim.set_mission([_home(sim), _nav(sim, 1, *centre, alt_m=120.0, command=17, param3=param3)])
    sim.set_mode(FlightMode.AUTO)
    _run(sim, 200.0)
    distances, rates = [], []
    for _ in range(round(150.0 / DT_S)):
        sim.step(DT_S)
        distances.append(math.hypot(sim.x_m - centre[0], sim.y_m - centre[1]))
        rates.append(sim.turn_rate_rad_s)
    assert min(distances) == pytest.approx(800.0, rel=0.01)
    assert max(distances) == pytest.approx(800.0, rel=0.01)
    assert all(r * direction > 0 for r in rates)  # +1 counter-clockwise, -1 clockwise
    assert sim.current_seq == 1 and not sim.mission_complete


def test_loiter_tighter_than_the_aircraft_can_turn_is_flown_at_min_radius() -> None:
    sim = _airborne_sim()
    sim.set_mission([_home(sim), _nav(sim, 1, 1500.0, 0.0, command=17, param3=100.0)])
    sim.set_mode(FlightMode.AUTO)
    _run(sim, 300.0)
    rmin = guidance.min_turn_radius_m(sim.speed_m_s, sim.params.max_bank_rad)
    assert math.hypot(sim.x_m - 1500.0, sim.y_m) == pytest.approx(rmin, rel=0.02)


def test_rtl_command_flies_home_and_loiters_there() -> None:
    sim = _airborne_sim()
    sim.set_mission([_home(sim), _nav(sim, 1, 6000.0, 0.0)])
    sim.set_mode(FlightMode.AUTO)
    _run(sim, 60.0)
    assert sim.x_m > 2500.0
    assert (
        sim.handle_command(mavlink2.MAV_CMD_NAV_RETURN_TO_LAUNCH, [0.0] * 7).result == CommandResult.ACCEPTED
    )
    assert sim.mode == FlightMode.RTL
    _run(sim, 250.0)
    distances = []
    for _ in range(200):
        sim.step(DT_S)
        distances.append(math.hypot(sim.x_m, sim.y_m))
    assert max(distances) < sim.params.loiter_radius_m * 1.05
    assert sim.altitude_m == pytest.approx(sim.params.rtl_altitude_m, abs=1.0)


def test_mission_end_can_loiter_instead_of_rtl() -> None:
    sim = _airborne_sim(params=AirframeParams(mission_end=MissionEndAction.LOITER))
    sim.set_mission([_home(sim), _nav(sim, 1, 1000.0, 0.0)])
    sim.set_mode(FlightMode.AUTO)
    _run(sim, 40.0)
    assert sim.mission_complete and sim.mode == FlightMode.AUTO


# --------------------------------------------------------------------------- sensor


def test_target_inside_the_sensor_disk_is_detected_once() -> None:
    sim = _airborne_sim(targets=[(3000.0, 200.0)])
    sim.set_mission([_home(sim), _nav(sim, 1, 6000.0, 0.0), _nav(sim, 2, 0.0, 0.0)])
    sim.set_mode(FlightMode.AUTO)
    detections = [e for e in _run(sim, 300.0) if isinstance(e, TargetDetected)]
    assert len(detections) == 1
    det = detections[0]
    assert (det.target_x_m, det.target_y_m) == (3000.0, 200.0)
    assert math.hypot(det.vehicle_x_m - 3000.0, det.vehicle_y_m - 200.0) <= sim.params.sensor_radius_m + 3.0
    assert sim.frame.to_local(det.target_lat_deg, det.target_lon_deg) == pytest.approx(
        (3000.0, 200.0), abs=1e-3
    )


def test_target_outside_the_sensor_disk_is_not_detected() -> None:
    sim = _airborne_sim(targets=[(3000.0, 400.0)])
    sim.set_mission([_home(sim), _nav(sim, 1, 6000.0, 0.0)])
    sim.set_mode(FlightMode.AUTO)
    events = _run(sim, 100.0)
    assert sim.x_m > 3500.0
    assert not [e for e in events if isinstance(e, TargetDetected)]


# --------------------------------------------------------------------------- commands


def test_arming_is_refused_before_ready_time_then_accepted() -> None:
    sim = FixedWingSim(arm_ready_after_s=5.0)
    refused = sim.handle_command(mavlink2.MAV_CMD_COMPONENT_ARM_DISARM, [1.0, 0, 0, 0, 0, 0, 0])
    assert refused.result == CommandResult.TEMPORARILY_REJECTED
    assert refused.texts and refused.texts[0].text.startswith("PreArm: ")
    assert not sim.armed
    _run(sim, 5.0)
    assert sim.handle_command(mavlink2.MAV_CMD_COMPONENT_ARM_DISARM, [1.0, 0, 0, 0, 0, 0, 0]).result == 0
    assert sim.armed


def test_force_arm_bypasses_prearm_and_disarm_in_flight_needs_force() -> None:
    sim = FixedWingSim(arm_ready_after_s=100.0)
    assert sim.arm(force=True).result == CommandResult.ACCEPTED
    flying = _airborne_sim()
    assert flying.handle_command(400, [0.0, 0, 0, 0, 0, 0, 0]).result == CommandResult.DENIED
    assert flying.handle_command(400, [0.0, 21196.0, 0, 0, 0, 0, 0]).result == CommandResult.ACCEPTED
    assert not flying.airborne and not flying.armed


def test_set_mode_accepts_arduplane_modes_and_denies_unknown_ones() -> None:
    sim = _airborne_sim()
    sim.set_mission([_home(sim), _nav(sim, 1, 2000.0, 0.0)])
    custom = float(mavlink2.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED)
    for mode in (FlightMode.GUIDED, FlightMode.RTL, FlightMode.LOITER, FlightMode.AUTO):
        outcome = sim.handle_command(mavlink2.MAV_CMD_DO_SET_MODE, [custom, float(mode), 0, 0, 0, 0, 0])
        assert outcome.result == CommandResult.ACCEPTED
        assert sim.mode == mode
    assert sim.handle_command(mavlink2.MAV_CMD_DO_SET_MODE, [custom, 7.0, 0, 0, 0, 0, 0]).result == 2
    assert sim.handle_command(12345, [0.0] * 7).result == CommandResult.UNSUPPORTED


def test_do_reposition_switches_to_guided_and_loiters_at_the_target() -> None:
    sim = _airborne_sim()
    lat, lon = sim.frame.to_wgs84(4000.0, 1000.0)
    reposition = mavlink2.MAV_CMD_DO_REPOSITION
    assert (
        sim.handle_command(reposition, [-1.0, 0.0, 0.0, 0.0, lat, lon, 150.0]).result == CommandResult.FAILED
    )
    flag = float(mavlink2.MAV_DO_REPOSITION_FLAGS_CHANGE_MODE)
    assert sim.handle_command(reposition, [-1.0, flag, 0.0, 0.0, lat, lon, 150.0]).result == 0
    assert sim.mode == FlightMode.GUIDED
    _run(sim, 250.0)
    assert math.hypot(sim.x_m - 4000.0, sim.y_m - 1000.0) == pytest.approx(
        sim.params.loiter_radius_m, rel=0.02
    )
    assert sim.altitude_m == pytest.approx(150.0, abs=1.0)


def test_mission_start_switches_to_auto_and_flies_from_item_one() -> None:
    sim = _airborne_sim()
    sim.set_mission([_home(sim), _nav(sim, 1, 2000.0, 0.0), _nav(sim, 2, 2000.0, 2000.0)])
    assert sim.mode == FlightMode.LOITER
    outcome = sim.handle_command(mavlink2.MAV_CMD_MISSION_START, [0.0] * 7)
    assert outcome.result == CommandResult.ACCEPTED
    assert sim.mode == FlightMode.AUTO
    assert _reached(_run(sim, 120.0)) == [1, 2]


def test_invalid_mission_is_rejected_and_old_mission_kept() -> None:
    sim = _airborne_sim()
    good = [_home(sim), _nav(sim, 1, 2000.0, 0.0)]
    sim.set_mission(good)
    bad = [_home(sim), MissionItemInt(seq=1, frame=mavlink2.MAV_FRAME_LOCAL_NED, command=16)]
    with pytest.raises(MissionRejected, match="frame") as info:
        sim.set_mission(bad)
    assert info.value.mav_mission_result == mavlink2.MAV_MISSION_UNSUPPORTED_FRAME
    assert sim.mission == tuple(good)


# --------------------------------------------------------------------------- mission replacement


def test_mission_replaced_mid_flight_keeps_its_index_and_flies_on_without_going_back() -> None:
    sim = FixedWingSim()
    takeoff = MissionItemInt(seq=1, frame=REL, command=mavlink2.MAV_CMD_NAV_TAKEOFF, z=100.0)
    sim.set_mission([_home(sim), takeoff, _nav(sim, 2, 3000.0, 0.0), _nav(sim, 3, 6000.0, 0.0)])
    sim.set_mode(FlightMode.AUTO)
    sim.arm()
    _run(sim, 10.0)
    while sim.current_seq != 3:
        sim.step(DT_S)
    _run(sim, 5.0)
    x_at_switch = sim.x_m
    heading_at_switch = sim.heading_rad
    # a different mission uploaded in flight: ArduPilot keeps the current index (3) and restarts it
    sim.set_mission([_home(sim), takeoff, _nav(sim, 2, 6000.0, 0.0), _nav(sim, 3, 8000.0, 0.0)])
    assert sim.current_seq == 3  # not the takeoff, not home, not back to 2
    xs, speeds, headings = [], [], []
    reached = []
    for _ in range(round(150.0 / DT_S)):
        reached += _reached(sim.step(DT_S))
        if reached:
            break
        xs.append(sim.x_m)
        speeds.append(sim.speed_m_s)
        headings.append(sim.heading_rad)
    assert all(b > a for a, b in zip([x_at_switch, *xs], xs, strict=False))  # never goes back
    assert min(speeds) >= sim.params.min_speed_m_s
    assert max(abs(guidance.wrap_pi(h - heading_at_switch)) for h in headings) < math.radians(5.0)
    assert reached == [3]
    assert sim.airborne


def test_mission_shorter_than_the_current_index_restarts_at_its_first_nav_item() -> None:
    sim = FixedWingSim()
    takeoff = MissionItemInt(seq=1, frame=REL, command=mavlink2.MAV_CMD_NAV_TAKEOFF, z=100.0)
    sim.set_mission([_home(sim), takeoff, _nav(sim, 2, 3000.0, 0.0), _nav(sim, 3, 6000.0, 0.0)])
    sim.set_mode(FlightMode.AUTO)
    sim.arm()
    while sim.current_seq != 3:
        sim.step(DT_S)
    sim.set_mission([_home(sim), takeoff, _nav(sim, 2, 9000.0, 0.0)])
    events = sim.drain_events()
    assert MissionCurrentChanged(2) in events
    assert sim.current_seq == 2 and sim.airborne and sim.mode == FlightMode.AUTO


def test_appended_mission_keeps_the_current_item_and_mission_current_never_goes_back() -> None:
    sim = FixedWingSim()
    takeoff = MissionItemInt(seq=1, frame=REL, command=mavlink2.MAV_CMD_NAV_TAKEOFF, z=100.0)
    first = [_home(sim), takeoff, _nav(sim, 2, 3000.0, 0.0), _nav(sim, 3, 6000.0, 0.0)]
    sim.set_mission(first)
    sim.set_mode(FlightMode.AUTO)
    sim.arm()
    while sim.current_seq != 3:
        sim.step(DT_S)
    _run(sim, 5.0)
    # the GCS appends the next segment: items 0..3 unchanged, 4..5 new
    sim.set_mission(first + [_nav(sim, 4, 9000.0, 0.0), _nav(sim, 5, 12000.0, 0.0)])
    assert sim.current_seq == 3
    seqs, reached = [], []
    for _ in range(round(200.0 / DT_S)):
        reached += _reached(sim.step(DT_S))
        seqs.append(sim.current_seq)
    assert all(b >= a for a, b in zip(seqs, seqs[1:], strict=False))
    assert reached[:3] == [3, 4, 5]
    assert sim.airborne


def test_mission_set_current_after_replacement_continues_with_that_item() -> None:
    sim = _airborne_sim()
    sim.set_mission([_home(sim), _nav(sim, 1, 5000.0, 0.0)])
    sim.set_mode(FlightMode.AUTO)
    _run(sim, 20.0)
    sim.set_mission(
        [_home(sim), _nav(sim, 1, 0.0, 0.0), _nav(sim, 2, 5000.0, 3000.0), _nav(sim, 3, 0.0, 3000.0)]
    )
    assert sim.set_current(2)
    assert sim.current_seq == 2
    events = _run(sim, 250.0)
    assert _reached(events)[:2] == [2, 3]
    assert not sim.set_current(99)


def test_mission_replaced_while_loitering_becomes_the_resume_point() -> None:
    sim = _airborne_sim()
    takeoff = MissionItemInt(seq=1, frame=REL, command=mavlink2.MAV_CMD_NAV_TAKEOFF, z=100.0)
    sim.set_mission([_home(sim), takeoff, _nav(sim, 2, 3000.0, 0.0)])
    assert sim.mode == FlightMode.LOITER and sim.current_seq == 2
    sim.set_mode(FlightMode.AUTO)
    assert _reached(_run(sim, 80.0)) == [2]


# --------------------------------------------------------------------------- telemetry


def test_heartbeat_reports_fixed_wing_arduplane_mode_and_armed_flag() -> None:
    sim = _airborne_sim()
    sim.set_mode(FlightMode.GUIDED)
    hb = telemetry.heartbeat(sim.state())
    assert hb.type == mavlink2.MAV_TYPE_FIXED_WING
    assert hb.autopilot == mavlink2.MAV_AUTOPILOT_ARDUPILOTMEGA
    assert hb.custom_mode == 15
    assert hb.base_mode & mavlink2.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
    assert hb.base_mode & mavlink2.MAV_MODE_FLAG_SAFETY_ARMED
    assert not telemetry.heartbeat(FixedWingSim().state()).base_mode & mavlink2.MAV_MODE_FLAG_SAFETY_ARMED


def test_global_position_int_encodes_position_velocity_and_heading() -> None:
    sim = FixedWingSim(
        start=StartState(x_m=100.0, y_m=200.0, heading_rad=0.5 * math.pi, airborne=True, altitude_m=80.0)
    )
    state = sim.state()
    msg = telemetry.global_position_int(state)
    assert msg.lat == round(state.lat_deg * 1e7) and msg.lon == round(state.lon_deg * 1e7)
    assert msg.relative_alt == 80000
    assert msg.alt == round((584.0 + 80.0) * 1000)
    assert msg.vx == round(57.0 * 100) and abs(msg.vy) <= 1  # flying north
    assert msg.hdg == 0
    packed = msg.pack(mavlink2.MAVLink(None, srcSystem=1, srcComponent=1))
    assert mavlink2.MAVLink(None).parse_char(packed).get_type() == "GLOBAL_POSITION_INT"


def test_detection_report_round_trips_through_the_wire_and_dedups_repeats() -> None:
    sim = _airborne_sim(targets=[(200.0, 0.0)])
    events = _run(sim, 1.0)
    detection = next(e for e in events if isinstance(e, TargetDetected))
    sender = mavlink2.MAVLink(None, srcSystem=2, srcComponent=1)
    wire = b"".join(m.pack(sender) for m in telemetry.detection_messages(detection) * 2)
    received = mavlink2.MAVLink(None).parse_buffer(wire)
    reports = decode_detections(received)
    assert len(reports) == 1
    report = reports[0]
    assert report.system_id == 2
    assert (report.lat_deg, report.lon_deg) == pytest.approx(
        (detection.target_lat_deg, detection.target_lon_deg), abs=1e-7
    )
    assert (report.x_m, report.y_m) == (200.0, 0.0)
    text = next(m for m in received if m.get_type() == "STATUSTEXT")
    assert text.severity == mavlink2.MAV_SEVERITY_NOTICE and text.text.startswith("MTS DETECT x=200.0 y=0.0")
