"""The planner in a scenario's wind plans ground tracks the aircraft can fly there (issue 12, planner/wind.py)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from track_checks import max_curvature_1_m

from gcs.files.scenario import load_scenario
from planner.belief import BeliefGrid
from planner.problem import MissionContext
from planner.scenario import Wind
from planner.search import initial_fleet_state, plan_segment
from planner.wind import ground_speed_range_m_s, ground_turn_radius_m, trochoid_curvature_range_1_m

SCENARIO = Path(__file__).resolve().parents[1] / "scenarios" / "scenario-2.json"


def test_a_calm_wind_block_plans_exactly_like_no_wind() -> None:
    sc = load_scenario(SCENARIO)
    calm = sc.model_copy(update={"wind": Wind(speed_m_s=0.0, from_deg=250.0)})
    a, b = MissionContext.from_scenario(sc), MissionContext.from_scenario(calm)
    assert (a.rmin_m, a.follower) == (b.rmin_m, b.follower)


def test_wind_widens_the_ground_turn_radius_and_narrows_the_follower_ground_speeds() -> None:
    sc = load_scenario(SCENARIO)
    windy = sc.model_copy(update={"wind": Wind(speed_m_s=5.0, from_deg=250.0, gust_m_s=1.0)})
    a, b = MissionContext.from_scenario(sc), MissionContext.from_scenario(windy)
    v = sc.uav.speed_m_s
    assert b.rmin_m == pytest.approx(a.rmin_m * (1.0 + 6.0 / v) ** 2)
    lo, hi = sc.uav.speed_range_m_s
    assert (b.follower.speed_min_m_s, b.follower.speed_max_m_s) == pytest.approx(
        (lo + (1 - lo / v) * 6.0, hi - (hi / v - 1) * 6.0))
    # the planned ground circle flown downwind (ground speed V + w) needs exactly the bank limit: the
    # least curvature of a turn at that bank; upwind the same bank would turn tighter than calm
    k_least, k_most = trochoid_curvature_range_1_m(a.rmin_m, v, 6.0)
    assert 1.0 / b.rmin_m == pytest.approx(k_least) and k_most > 1.0 / a.rmin_m


def test_a_segment_planned_in_wind_keeps_its_ground_curvature_and_speeds_flyable() -> None:
    sc = load_scenario(SCENARIO)
    sc = sc.model_copy(update={"wind": Wind(speed_m_s=5.0, from_deg=250.0)})
    ctx = MissionContext.from_scenario(sc)
    step = plan_segment(ctx, initial_fleet_state(ctx, sc), BeliefGrid.from_scenario(sc), "acor",
                        np.random.default_rng(1), 0)
    assert step is not None
    lead = step.segment.trajectories["leader"]
    rg = ground_turn_radius_m(sc.uav.min_turn_radius_m, sc.uav.speed_m_s, 5.0)
    assert max_curvature_1_m(lead) <= 1.02 / rg  # 1 s rows: the chord under-reads the arc by < 1 %
    lo, hi = ground_speed_range_m_s(*sc.uav.speed_range_m_s, 5.0, sc.uav.speed_m_s)
    for name in ("follower_1", "follower_2"):
        v = step.segment.trajectories[name][:, 4]
        assert v.min() >= lo - 1e-6 and v.max() <= hi + 1e-6, (name, v.min(), v.max())


def test_a_wind_too_strong_for_the_airframe_is_refused_naming_the_field() -> None:
    sc = load_scenario(SCENARIO)
    data = sc.model_dump()
    data["wind"] = {"speed_m_s": 40.0, "from_deg": 0.0}
    data["uav"]["speed_m_s"] = 30.0
    with pytest.raises(ValueError, match="wind.speed_m_s"):
        type(sc).model_validate(data)
