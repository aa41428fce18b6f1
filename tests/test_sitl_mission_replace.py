"""A mission replaced in flight keeps the current index, whatever the new item there is.

The GCS appends follower segments whose first item, at the old final loiter's
``seq``, is a ``DO_CHANGE_SPEED``: the aircraft must run it and fly on to the
segment's first waypoint, never back to the first waypoint of the search.
"""

from __future__ import annotations

import math

from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from gcs.protocol.items import MissionItemInt
from sitl_stub import guidance
from sitl_stub.vehicle import (
    FixedWingSim,
    FlightMode,
    MissionCurrentChanged,
    MissionItemReached,
    SimEvent,
    StartState,
)

DT_S = 0.05
REL = mavlink2.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT
WAYPOINT = mavlink2.MAV_CMD_NAV_WAYPOINT
LOITER_UNLIM = mavlink2.MAV_CMD_NAV_LOITER_UNLIM
CHANGE_SPEED = mavlink2.MAV_CMD_DO_CHANGE_SPEED


def _nav(sim: FixedWingSim, seq: int, x_m: float, y_m: float, command: int = WAYPOINT) -> MissionItemInt:
    lat, lon = sim.frame.to_wgs84(x_m, y_m)
    return MissionItemInt(seq=seq, frame=REL, command=command, x=round(lat * 1e7), y=round(lon * 1e7), z=100.0)


def _speed(seq: int, speed_m_s: float) -> MissionItemInt:
    return MissionItemInt(seq=seq, frame=REL, command=CHANGE_SPEED, param1=0.0, param2=speed_m_s, param3=-1.0)


def _run(sim: FixedWingSim, seconds: float) -> list[SimEvent]:
    events: list[SimEvent] = []
    for _ in range(round(seconds / DT_S)):
        events.extend(sim.step(DT_S))
    return events


def _body(sim: FixedWingSim) -> list[MissionItemInt]:
    """Home and the first segment's waypoints (seq 0..3), flown east from the start."""
    return [_nav(sim, 0, 0.0, 0.0), _nav(sim, 1, 1000.0, 0.0), _nav(sim, 2, 2000.0, 0.0), _nav(sim, 3, 3000.0, 0.0)]


def _at_final_loiter(sim: FixedWingSim) -> list[MissionItemInt]:
    """Fly the first segment to its final loiter (seq 4 at x = 3000 m) and circle there for a while."""
    old = [*_body(sim), _nav(sim, 4, 3000.0, 0.0, LOITER_UNLIM)]
    sim.set_mission(old)
    sim.set_mode(FlightMode.AUTO)
    for _ in range(round(200.0 / DT_S)):
        sim.step(DT_S)
        if sim.current_seq == 4:
            break
    assert sim.current_seq == 4
    _run(sim, 30.0)
    assert sim.current_seq == 4 and not sim.mission_complete
    sim.drain_events()
    return old


def _current_changes(events: list[SimEvent]) -> list[int]:
    return [e.seq for e in events if isinstance(e, MissionCurrentChanged)]


def _reached(events: list[SimEvent]) -> list[int]:
    return [e.seq for e in events if isinstance(e, MissionItemReached)]


def test_upload_at_final_loiter_with_do_item_first_continues_forward_not_from_start() -> None:
    sim = FixedWingSim(start=StartState(airborne=True, altitude_m=100.0))
    _at_final_loiter(sim)
    target = (6000.0, 0.0)
    # the follower's appended segment: DO_CHANGE_SPEED at the old loiter's seq, then a waypoint further east
    sim.set_mission([*_body(sim), _speed(4, 65.0), _nav(sim, 5, *target), _nav(sim, 6, *target, LOITER_UNLIM)])
    assert sim.current_seq == 5  # >= the old loiter's seq 4, never back to 1
    assert sim.commanded_speed_m_s == 65.0  # the DO item ran
    events: list[SimEvent] = []
    xs: list[float] = []
    distances_m: list[float] = []
    heading_errors_rad: list[float] = []
    for _ in range(round(90.0 / DT_S)):
        step_events = sim.step(DT_S)
        events += step_events
        if 5 in _reached(step_events):
            break
        xs.append(sim.x_m)
        distances_m.append(math.hypot(target[0] - sim.x_m, target[1] - sim.y_m))
        bearing_rad = math.atan2(target[1] - sim.y_m, target[0] - sim.x_m)
        heading_errors_rad.append(abs(guidance.wrap_pi(sim.heading_rad - bearing_rad)))
    assert _reached(events) == [5]
    assert len(xs) * DT_S < 70.0  # the 2-3 km to the new waypoint, turn included, not the 6 km back and forth
    assert all(seq >= 4 for seq in _current_changes(events))
    assert min(xs) > 1500.0  # never heads back towards the search start (x = 0..1000 m)
    last_20_s = round(20.0 / DT_S)
    assert max(heading_errors_rad[-last_20_s:]) < math.radians(25.0)  # heading for the new waypoint
    assert all(b < a for a, b in zip(distances_m[-last_20_s:], distances_m[-last_20_s + 1 :], strict=False))
    assert sim.speed_m_s > 60.0
    assert sim.mode == FlightMode.AUTO


def test_upload_with_do_items_at_current_seq_runs_them_all_then_flies_the_next_nav_item() -> None:
    sim = FixedWingSim(start=StartState(airborne=True, altitude_m=100.0))
    _at_final_loiter(sim)
    sim.set_mission(
        [
            *_body(sim),
            _speed(4, 45.0),
            _speed(5, 62.0),  # the later DO item wins
            _nav(sim, 6, 5000.0, 0.0),
            _nav(sim, 7, 7000.0, 0.0),
            _nav(sim, 8, 7000.0, 0.0, LOITER_UNLIM),
        ]
    )
    events = sim.drain_events()
    assert _current_changes(events) == [6]  # straight from 4 to the next NAV item, no DO seq, nothing earlier
    assert sim.commanded_speed_m_s == 62.0
    events = _run(sim, 150.0)
    assert _reached(events)[:2] == [6, 7]
    assert sorted(_current_changes(events)) == _current_changes(events)  # MISSION_CURRENT never goes back
    assert sim.current_seq == 8 and not sim.mission_complete


def test_upload_with_waypoint_at_current_seq_restarts_that_item_from_here() -> None:
    sim = FixedWingSim(start=StartState(airborne=True, altitude_m=100.0))
    _at_final_loiter(sim)
    sim.set_mission([*_body(sim), _nav(sim, 4, 5000.0, 0.0), _nav(sim, 5, 5000.0, 0.0, LOITER_UNLIM)])
    assert sim.current_seq == 4
    assert not _current_changes(sim.drain_events())
    assert _reached(_run(sim, 80.0))[:1] == [4]
    assert sim.current_seq == 5


def test_upload_ending_with_do_items_at_current_seq_completes_the_mission() -> None:
    sim = FixedWingSim(start=StartState(airborne=True, altitude_m=100.0))
    _at_final_loiter(sim)
    sim.set_mission([*_body(sim), _speed(4, 50.0)])
    assert sim.commanded_speed_m_s == 50.0
    assert sim.mission_complete
    assert sim.mode == FlightMode.RTL  # ArduPlane's end of mission, not a restart from seq 1
    assert sim.current_seq == 4


def test_upload_while_paused_resumes_at_the_same_index_not_from_start() -> None:
    sim = FixedWingSim(start=StartState(airborne=True, altitude_m=100.0))
    sim.set_mission([*_body(sim), _nav(sim, 4, 3000.0, 0.0, LOITER_UNLIM)])
    sim.set_mode(FlightMode.AUTO)
    while sim.current_seq != 3:
        sim.step(DT_S)
    sim.set_mode(FlightMode.LOITER)  # the operator pauses the run
    _run(sim, 5.0)
    sim.set_mission([*_body(sim)[:3], _speed(3, 66.0), _nav(sim, 4, 3000.0, 0.0), _nav(sim, 5, 5000.0, 0.0)])
    assert sim.current_seq == 3
    assert sim.commanded_speed_m_s == sim.params.cruise_speed_m_s  # nothing runs until AUTO
    sim.drain_events()
    sim.set_mode(FlightMode.AUTO)
    events = sim.drain_events()
    assert _current_changes(events) == [4]
    assert sim.commanded_speed_m_s == 66.0
    assert _reached(_run(sim, 120.0))[:2] == [4, 5]


def test_upload_to_a_vehicle_that_never_started_the_mission_starts_at_the_first_waypoint() -> None:
    sim = FixedWingSim(start=StartState(airborne=True, altitude_m=100.0))
    sim.set_mission([*_body(sim), _nav(sim, 4, 3000.0, 0.0, LOITER_UNLIM)])
    sim.set_mission([*_body(sim), _speed(4, 66.0), _nav(sim, 5, 4000.0, 0.0)])
    sim.set_mode(FlightMode.AUTO)
    assert sim.current_seq == 1
    assert sim.commanded_speed_m_s == sim.params.cruise_speed_m_s
