"""Sweep hand-over (planner.handover): MTS segments must beat sweeping the remaining belief (issue 10)."""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import pytest
from track_checks import assert_inside_and_flyable

from planner.handover import ORIGIN, SweepHandover
from planner.lawnmower import plan_lawnmower
from planner.problem import MissionContext
from planner.scenario import Scenario
from planner.search import initial_fleet_state, plan_mission

SIZE_M = 30000.0
UAV = {"speed_m_s": 57, "max_bank_deg": 33, "sensor_radius_m": 250}


def _scenario(prior: dict[str, Any], start: dict[str, float], cap_s: float | None = None,
              target: tuple[float, float] | None = None, **planning: Any) -> Scenario:
    """The benchmark's 30 km area (50 x 50 cells); ``cap_s`` None: the parallel sweep's full-coverage time."""
    d: dict[str, Any] = {"name": "t", "area": {"width_m": SIZE_M, "height_m": SIZE_M, "nx": 50, "ny": 50},
                         "uav": UAV, "prior": prior, "start": start, "planning": planning,
                         "stop": {"mode": "segments", "segments": 1000, "time_cap_s": 200000.0}}
    if cap_s is None:
        cap_s = plan_lawnmower(Scenario.model_validate(d)).duration_s
    d["stop"]["time_cap_s"] = cap_s
    if target is not None:
        d["target"] = {"x_m": target[0], "y_m": target[1]}
        d["stop"]["mode"] = "detection"
    return Scenario.model_validate(d)


UNIFORM = {"kind": "grid", "values": np.ones((50, 50)).tolist()}
UNIFORM_START = {"x_m": 14893.4, "y_m": 11004.9, "heading_deg": 67.8}  # benchmark instance uniform-3
# benchmark instance ring1-0: the former planner ended with "no feasible segment from t=8571 s"
RING1 = {"kind": "distance_rings", "ipp_x_m": 16348.3, "ipp_y_m": 15646.2,
         "rings": {"r25_m": 429.2, "r50_m": 953.8, "r75_m": 1716.8, "r95_m": 3052.1}}
RING1_START = {"x_m": 17843.0, "y_m": 14239.6, "heading_deg": 150.3}
RING4 = {"kind": "distance_rings", "ipp_x_m": 15000.0, "ipp_y_m": 15000.0,
         "rings": {"r25_m": 1800.0, "r50_m": 4000.0, "r75_m": 7200.0, "r95_m": 12800.0}}


def test_a_uniform_prior_is_covered_98_percent_within_the_sweeps_full_coverage_time() -> None:
    s = _scenario(UNIFORM, UNIFORM_START)
    plan = plan_mission(s, "acor", np.random.default_rng(3), seed=3)
    sweep = plan_lawnmower(s)
    assert plan.duration_s <= s.stop.time_cap_s
    assert 1.0 - plan.final_belief.mass / plan.initial_belief.mass >= 0.98
    # the baseline sweep leaves its edge strips: the hand-over's lanes reach the edges
    assert plan.final_belief.mass < sweep.final_belief.mass
    assert any(seg.origin == ORIGIN for seg in plan.segments)


def test_the_ring1_plan_that_ended_with_no_feasible_segment_now_searches_until_no_probability_is_left() -> None:
    s = _scenario(RING1, RING1_START)
    plan = plan_mission(s, "acor", np.random.default_rng(0), seed=0)
    assert not plan.stop_reason.startswith("no feasible segment"), plan.stop_reason
    assert plan.stop_reason.startswith("belief exhausted")
    assert plan.final_belief.mass <= 1e-6 * plan.initial_belief.mass
    assert plan.duration_s <= s.stop.time_cap_s


def test_acor_plans_the_segments_while_the_belief_is_concentrated_then_hands_over_to_the_sweep() -> None:
    s = _scenario(RING1, RING1_START)
    plan = plan_mission(s, "acor", np.random.default_rng(0), seed=0)
    origins = [seg.origin for seg in plan.segments]
    assert origins[0] in ("optimizer", "grid") and ORIGIN in origins  # grid: the start grid's J beat ACO_R's
    first_sweep = origins.index(ORIGIN)
    assert first_sweep >= 2  # the first segments around the IPP are MTS's (by J), not the sweep's
    assert set(origins[1:first_sweep]) == {"optimizer"}
    # each recorded segment continues exactly where the previous one ended (leader and followers)
    for a, b in zip(plan.segments[:-1], plan.segments[1:], strict=True):
        for name in ("leader", "follower_1", "follower_2"):
            np.testing.assert_allclose(a.trajectories[name][-1], b.trajectories[name][0], atol=1e-9)


def test_sweep_segments_keep_every_vehicle_inside_the_area_with_curvature_at_most_one_over_rmin() -> None:
    s = _scenario(RING4, {"x_m": 15000.0, "y_m": 14000.0, "heading_deg": 0.0}, cap_s=4000.0)
    plan = plan_mission(s, "acor", np.random.default_rng(1), seed=1)
    sweeps = [seg for seg in plan.segments if seg.origin == ORIGIN]
    assert sweeps
    assert_inside_and_flyable(sweeps, SIZE_M, s.uav.min_turn_radius_m)


def test_the_handover_decision_does_not_depend_on_the_hidden_target() -> None:
    blind = _scenario(RING1, RING1_START, cap_s=2500.0)
    t = next(seg for seg in plan_mission(blind, "acor", np.random.default_rng(0), seed=0).segments
             if seg.origin == ORIGIN)
    # a target on that first sweep leg's far end: the plan with the target is the blind plan cut there
    row = t.trajectories["leader"][-1]
    seen = _scenario(RING1, RING1_START, cap_s=2500.0, target=(float(row[1]), float(row[2])))
    a = plan_mission(blind, "acor", np.random.default_rng(0), seed=0)
    b = plan_mission(seen, "acor", np.random.default_rng(0), seed=0)
    assert b.detection is not None and b.stop_reason == "target detected"
    n = b.trajectories["leader"].shape[0]
    np.testing.assert_array_equal(a.trajectories["leader"][:n], b.trajectories["leader"])
    assert [g.origin for g in b.segments] == [g.origin for g in a.segments[:len(b.segments)]]


def test_switching_the_handover_off_gives_only_optimizer_segments() -> None:
    s = _scenario(RING1, RING1_START, cap_s=2500.0, sweep_handover=False)
    plan = plan_mission(s, "acor", np.random.default_rng(0), seed=0)
    assert all(seg.origin != ORIGIN for seg in plan.segments)
    assert SweepHandover.for_context(MissionContext.from_scenario(s)) is None


def test_a_sweep_option_scores_the_truncated_expected_time_and_prefers_less_left_behind() -> None:
    s = _scenario(UNIFORM, UNIFORM_START)
    ctx = MissionContext.from_scenario(s)
    h = SweepHandover.for_context(ctx)
    assert h is not None
    from planner.belief import BeliefGrid

    b = BeliefGrid.from_scenario(s)
    state = initial_fleet_state(ctx, s)
    opt = h.option(state, b)
    assert opt is not None
    cap = s.stop.time_cap_s
    # between "found at once" (0) and "never found" (mass x cap); covering ~everything by the cap
    assert 0.0 < opt.cost_s < b.mass * cap
    assert opt.covered_mass >= 0.98 * b.mass
    # a uniform prior swept at a constant rate: about half the cap
    assert opt.cost_s / (b.mass * cap) == pytest.approx(0.5, abs=0.1)
    assert math.isfinite(opt.cost_s)
