"""``mts-gcs demo`` in wind: the flags reach the simulated airframes (issue 12)."""

from __future__ import annotations

import math

from gcs.cli.main import build_parser
from gcs.files.scenario import load_scenario
from gcs.search.demo import DemoOptions, airframe_for, demo_airframe, sim_run_options
from gcs.search.records import RunOptions
from sitl_stub.arduplane import ARDUPLANE_ROLL, ARDUPLANE_SPEED_TIME_CONSTANT_S
from sitl_stub.cli import wind_from_args
from sitl_stub.dynamics import WindField

SCENARIO = load_scenario("scenarios/scenario-2.json")


def test_demo_wind_flags_give_the_wind_field_the_stub_flies_in() -> None:
    args = build_parser().parse_args(["demo", "--wind-m-s", "5", "--wind-from-deg", "-90", "--gust-m-s", "1.5",
                                      "--seed", "3", "--arduplane-dynamics"])
    wind = wind_from_args(args)
    assert (wind.speed_m_s, wind.gust_m_s, wind.seed) == (5.0, 1.5, 3)
    assert args.arduplane_dynamics
    # from -90 deg is from the west (angles wrap): the air mass moves east
    vx, vy = WindField(speed_m_s=5.0, from_deg=wind.from_deg).velocity_m_s(0.0)
    assert math.isclose(vx, 5.0, abs_tol=1e-9) and math.isclose(vy, 0.0, abs_tol=1e-9)


def test_demo_airframe_is_calm_and_quick_by_default_and_arduplane_like_on_request() -> None:
    calm = demo_airframe(SCENARIO, DemoOptions())
    assert calm == airframe_for(SCENARIO) and calm.wind.calm
    windy = demo_airframe(SCENARIO, DemoOptions(wind=WindField(speed_m_s=5.0, from_deg=250.0),
                                                arduplane_dynamics=True))
    assert windy.wind.speed_m_s == 5.0 and windy.wind.from_deg == 250.0
    assert windy.speed_time_constant_s == ARDUPLANE_SPEED_TIME_CONSTANT_S and windy.roll == ARDUPLANE_ROLL
    assert windy.cruise_speed_m_s == calm.cruise_speed_m_s and windy.max_bank_deg == calm.max_bank_deg


def test_slot_law_is_the_default_of_demo_and_fly_and_lag_stays_selectable() -> None:
    p = build_parser()
    urls = "udp:127.0.0.1:1,udp:127.0.0.1:2,udp:127.0.0.1:3"
    assert p.parse_args(["demo"]).formation_law == "slot"
    fly = p.parse_args(["fly", "s.json", "--vehicles", urls])
    assert fly.formation_law == "slot" and fly.speed_time_constant_s == ARDUPLANE_SPEED_TIME_CONSTANT_S
    assert p.parse_args(["demo", "--formation-law", "lag"]).formation_law == "lag"
    assert p.parse_args(["fly", "s.json", "--vehicles", urls, "--speed-time-constant-s", "2.5"]).speed_time_constant_s == 2.5
    assert RunOptions().formation_law == "slot" and RunOptions().speed_time_constant_s == ARDUPLANE_SPEED_TIME_CONSTANT_S


def test_simulated_fleets_tell_the_slot_law_their_own_airspeed_lag() -> None:
    # the plain stub answers a speed command in 1 s; the schedule solved for ArduPlane's 6 s led every step
    assert sim_run_options(RunOptions(), 20.0).speed_time_constant_s == airframe_for(SCENARIO).speed_time_constant_s
    assert sim_run_options(RunOptions(), 20.0, speed_time_constant_s=6.0).speed_time_constant_s == 6.0
