"""Stub dynamics like an ArduPlane's (issue 12): wind, airspeed vs ground speed, speed lag, roll lag, CLI.

Everything here runs in the simulator's own time (``FixedWingSim.step``): no wall clock.
"""

from __future__ import annotations

import argparse
import math
import statistics

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from gcs.protocol.items import MissionItemInt
from sitl_stub import telemetry
from sitl_stub.arduplane import arduplane_dynamics
from sitl_stub.cli import add_sitl_parser, options_from_args
from sitl_stub.dynamics import ARDUPLANE_ROLL, RollParams, WindField, roll_step
from sitl_stub.vehicle import AirframeParams, FixedWingSim, FlightMode, StartState

DT_S = 0.05
REL = mavlink2.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT
AP = AirframeParams(cruise_speed_m_s=22.0, min_speed_m_s=10.7, max_speed_m_s=32.1, max_bank_deg=65.0,
                    waypoint_radius_m=60.0, loiter_radius_m=80.0, sensor_radius_m=150.0)


def _nav(sim: FixedWingSim, seq: int, x_m: float, y_m: float) -> MissionItemInt:
    lat, lon = sim.frame.to_wgs84(x_m, y_m)
    return MissionItemInt(seq=seq, frame=REL, command=16, x=round(lat * 1e7), y=round(lon * 1e7), z=100.0)


def _flying_east(params: AirframeParams, to_x_m: float = 20000.0) -> FixedWingSim:
    sim = FixedWingSim(params=params, start=StartState(airborne=True, altitude_m=100.0))
    sim.set_mission([_nav(sim, 0, 0.0, 0.0), _nav(sim, 1, 1.0, 0.0), _nav(sim, 2, to_x_m, 0.0)])
    sim.set_mode(FlightMode.AUTO)
    return sim


def _run(sim: FixedWingSim, seconds: float) -> None:
    for _ in range(round(seconds / DT_S)):
        sim.step(DT_S)


def test_wind_from_the_west_blows_towards_the_east_and_from_the_north_towards_the_south() -> None:
    assert WindField(5.0, 270.0).mean_m_s() == pytest.approx((5.0, 0.0), abs=1e-12)
    assert WindField(5.0, 0.0).mean_m_s() == pytest.approx((0.0, -5.0), abs=1e-12)


def test_gusts_have_the_asked_rms_per_axis_and_are_reproducible_by_seed() -> None:
    w = WindField(0.0, 0.0, gust_m_s=2.0, seed=7)
    xs = [w.velocity_m_s(0.5 * i)[0] for i in range(20000)]
    assert statistics.fmean(x * x for x in xs) ** 0.5 == pytest.approx(2.0, rel=0.1)
    assert WindField(0.0, 0.0, gust_m_s=2.0, seed=7).velocity_m_s(123.4) == w.velocity_m_s(123.4)
    assert WindField(0.0, 0.0, gust_m_s=2.0, seed=8).velocity_m_s(123.4) != w.velocity_m_s(123.4)


def test_wind_field_refuses_a_negative_speed() -> None:
    with pytest.raises(ValueError, match="speed_m_s"):
        WindField(speed_m_s=-1.0)


def test_head_wind_slows_the_ground_speed_not_the_airspeed_and_telemetry_reports_ground_velocity() -> None:
    sim = _flying_east(AirframeParams(wind=WindField(8.0, 90.0)))  # from the east: head wind
    _run(sim, 120.0)
    assert sim.speed_m_s == pytest.approx(57.0, abs=0.1)  # airspeed
    gvx, gvy = sim.ground_velocity_m_s()
    assert gvx == pytest.approx(49.0, abs=0.5) and abs(gvy) < 0.5
    msg = telemetry.global_position_int(sim.state())
    assert msg.vy / 100.0 == pytest.approx(gvx, abs=0.02)  # east component, cm/s
    assert sim.x_m == pytest.approx(120.0 * 49.0, rel=0.05)


def test_l1_holds_the_track_in_a_cross_wind_by_crabbing() -> None:
    sim = _flying_east(AirframeParams(wind=WindField(10.0, 0.0)))  # from the north, across the track
    _run(sim, 60.0)
    ys = []
    for _ in range(200):
        _run(sim, 0.5)
        ys.append(sim.y_m)
    assert max(abs(y) for y in ys) < 5.0
    assert math.degrees(sim.heading_rad) == pytest.approx(math.degrees(math.asin(10.0 / 57.0)), abs=1.5)


def test_calm_wind_and_instant_roll_leave_the_kinematic_model_unchanged() -> None:
    a, b = _flying_east(AirframeParams()), _flying_east(AirframeParams(wind=WindField(0.0)))
    _run(a, 30.0)
    _run(b, 30.0)
    assert (a.x_m, a.y_m, a.heading_rad) == (b.x_m, b.y_m, b.heading_rad)


def test_arduplane_speed_lag_reaches_63_percent_of_a_step_after_one_time_constant() -> None:
    p = arduplane_dynamics(AP)
    sim = _flying_east(p)
    _run(sim, 60.0)
    sim.handle_command(mavlink2.MAV_CMD_DO_CHANGE_SPEED, [0.0, 28.0, -1.0, 0, 0, 0, 0])
    _run(sim, p.speed_time_constant_s)
    assert (sim.speed_m_s - 22.0) / 6.0 == pytest.approx(1.0 - math.exp(-1.0), abs=0.03)
    assert p.speed_time_constant_s >= 5.0  # measured on ArduPlane SITL: 5-8 s


def test_roll_follows_its_command_with_a_lag_and_never_faster_than_the_rate_limit() -> None:
    params = RollParams(roll_time_constant_s=0.5, roll_rate_max_deg_s=30.0)
    bank, rates = 0.0, []
    for _ in range(100):  # 5 s of a full-rate turn command
        new, _ = roll_step(bank, 1.0, 22.0, math.radians(65.0), params, DT_S)
        rates.append((new - bank) / DT_S)
        bank = new
    assert max(rates) <= math.radians(30.0) + 1e-9
    assert bank == pytest.approx(math.radians(65.0), abs=1e-3)  # the bank limit, reached in the end
    assert rates[0] == pytest.approx(math.radians(30.0))  # rate-limited at first, not a step


def test_arduplane_roll_lag_makes_turn_entry_later_than_the_kinematic_model() -> None:
    def heading_after_turn(params: AirframeParams) -> float:
        sim = FixedWingSim(params=params, start=StartState(airborne=True, altitude_m=100.0))
        sim.set_mission([_nav(sim, 0, 0.0, 0.0), _nav(sim, 1, 1.0, 0.0), _nav(sim, 2, 0.0, 3000.0)])
        sim.set_mode(FlightMode.AUTO)
        _run(sim, 1.0)
        return sim.heading_rad

    assert abs(heading_after_turn(arduplane_dynamics(AP))) < abs(heading_after_turn(AP))
    assert ARDUPLANE_ROLL.roll_time_constant_s > 0.0


def _sitl_args(argv: list[str]) -> argparse.Namespace:
    parser = argparse.ArgumentParser(prog="mts-gcs")
    add_sitl_parser(parser.add_subparsers())
    return parser.parse_args(["sitl", *argv])


def test_cli_wind_flags_reach_the_airframe_and_arduplane_turns_on_its_dynamics() -> None:
    opts = options_from_args(_sitl_args(["--wind-m-s", "5", "--wind-from-deg", "270", "--gust-m-s", "1",
                                         "--arduplane"]))
    assert opts.params.wind.mean_m_s() == pytest.approx((5.0, 0.0), abs=1e-12)
    assert opts.params.wind.gust_m_s == 1.0
    assert opts.params.roll == ARDUPLANE_ROLL
    plain = options_from_args(_sitl_args([]))
    assert plain.params.wind.calm and plain.params.roll.roll_time_constant_s == 0.0


def test_cli_refuses_a_negative_wind_with_one_line_and_exit_2(capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as exc:
        _sitl_args(["--wind-m-s", "-5"])
    assert exc.value.code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert "--wind-m-s" in err[-1] and "Traceback" not in "".join(err)


def test_vfr_hud_and_wind_report_airspeed_ground_speed_and_the_wind_like_arduplane() -> None:
    sim = _flying_east(AirframeParams(wind=WindField(6.0, 90.0)))  # head wind from the east
    _run(sim, 120.0)
    hud, w = telemetry.vfr_hud(sim.state()), telemetry.wind(sim.state())
    assert hud.airspeed == pytest.approx(57.0, abs=0.1)
    assert hud.groundspeed == pytest.approx(51.0, abs=0.3)
    assert w.speed == pytest.approx(6.0, abs=0.05) and w.direction == pytest.approx(90.0, abs=1.0)
