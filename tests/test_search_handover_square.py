"""Expanding-square candidates of the sweep hand-over (planner.handover_square, issue 10)."""

from __future__ import annotations

import math
from dataclasses import replace
from types import SimpleNamespace
from typing import Any

import numpy as np
import pytest
from track_checks import assert_inside_and_flyable

from planner.baselines import datum_m
from planner.belief import BeliefGrid
from planner.handover import SweepHandover, SweepOption
from planner.handover_square import KIND, leg_masses, square_legs
from planner.lawnmower import _Setup
from planner.problem import MissionContext
from planner.scenario import Scenario
from planner.search import initial_fleet_state, plan_mission

SIZE_M = 30000.0
UAV = {"speed_m_s": 57, "max_bank_deg": 33, "sensor_radius_m": 250}
RING4 = {"kind": "distance_rings", "ipp_x_m": 15000.0, "ipp_y_m": 15000.0,
         "rings": {"r25_m": 1800.0, "r50_m": 4000.0, "r75_m": 7200.0, "r95_m": 12800.0}}


def _scenario(cap_s: float, **planning: Any) -> Scenario:
    return Scenario.model_validate({
        "name": "t", "area": {"width_m": SIZE_M, "height_m": SIZE_M, "nx": 50, "ny": 50}, "uav": UAV,
        "prior": RING4, "start": {"x_m": 15000.0, "y_m": 13000.0, "heading_deg": 90.0}, "planning": planning,
        "stop": {"mode": "segments", "segments": 1000, "time_cap_s": cap_s}})


def test_each_sample_counts_once_for_the_first_leg_whose_swath_covers_it() -> None:
    b = BeliefGrid.from_scenario(_scenario(4000.0))
    pts = [np.array([15000.0, 15000.0]), np.array([20000.0, 15000.0]), np.array([15000.0, 15000.0])]
    m = leg_masses(pts, b, 500.0)
    assert m.shape == (2,)
    assert m[0] > 0.0
    assert m[1] == 0.0  # the way back lies in the first leg's swath: nothing new
    assert m.sum() <= b.mass


def test_the_square_starts_outside_ground_already_searched_around_the_datum() -> None:
    s = _scenario(12000.0)
    ctx = MissionContext.from_scenario(s)
    st = _Setup.build(s, "x")
    b = BeliefGrid.from_scenario(s)
    gx, gy = b.sample_xy()
    dx, dy = datum_m(s)
    searched = b.observe(np.stack([gx[np.hypot(gx - dx, gy - dy) < 4000.0],
                                   gy[np.hypot(gx - dx, gy - dy) < 4000.0]], axis=1), ctx.sensor_radius_m)
    leader = np.array([s.start.x_m, s.start.y_m, math.radians(s.start.heading_deg)])
    fresh, _ = square_legs(st, leader, b, 12000.0, 0.003)
    trimmed, clamp = square_legs(st, leader, searched, 12000.0, 0.003)
    assert fresh and trimmed and 0 < clamp <= len(trimmed)
    first = [lg for lg in trimmed if lg.kind != "approach"][0]
    assert math.hypot(first.start[0] - dx, first.start[1] - dy) > 2500.0  # not back over the searched middle
    assert math.hypot(fresh[0].goal[0] - dx, fresh[0].goal[1] - dy) < 2000.0  # fresh: from the datum


def test_the_handover_offers_square_candidates_scored_like_the_lanes() -> None:
    s = _scenario(4000.0)
    ctx = MissionContext.from_scenario(s)
    h = SweepHandover.for_context(ctx)
    assert h is not None and not h.square  # off by default (see planner.handover)
    b = BeliefGrid.from_scenario(s)
    opts = h._square_options(initial_fleet_state(ctx, s), b)
    assert len(opts) >= 2  # the square alone and at least one square-then-lanes
    for o in opts:
        assert o.origin == KIND
        assert 0.0 < o.cost_s < b.mass * s.stop.time_cap_s
        assert 0.0 < o.covered_mass <= b.mass


def test_square_segments_keep_every_vehicle_inside_the_area_with_curvature_at_most_one_over_rmin(
        monkeypatch: pytest.MonkeyPatch) -> None:
    build = SweepHandover.for_context.__func__  # type: ignore[attr-defined]

    def with_square(cls: type[SweepHandover], ctx: MissionContext) -> SweepHandover | None:
        h = build(cls, ctx)
        if h is not None:
            h.square = True
        return h

    monkeypatch.setattr(SweepHandover, "for_context", classmethod(with_square))
    s = _scenario(4000.0)
    plan = plan_mission(s, "acor", np.random.default_rng(1), seed=1)
    squares = [seg for seg in plan.segments if seg.origin == KIND]
    assert squares, sorted({seg.origin for seg in plan.segments})
    assert_inside_and_flyable(squares, SIZE_M, s.uav.min_turn_radius_m)


def _fake_option(t0_s: float, goal_s: float) -> SweepOption:
    return SweepOption(t0_s, (), cost_s=100.0, covered_mass=0.5, duration_s=1000.0, full_duration_s=1000.0,
                       goal_s=goal_s)


def test_the_deadline_hands_over_only_when_no_sweep_from_the_segments_end_reaches_the_goal(
        monkeypatch: pytest.MonkeyPatch) -> None:
    s = _scenario(4000.0)
    ctx = MissionContext.from_scenario(s)
    h = SweepHandover.for_context(ctx)
    assert h is not None
    b = BeliefGrid.from_scenario(s)
    state = initial_fleet_state(ctx, s)
    nxt = replace(state, t_s=state.t_s + 100.0)
    step = SimpleNamespace(segment=SimpleNamespace(t_start_s=state.t_s, t_end_s=nxt.t_s), belief=b,
                           next_state=nxt)
    reach_after = {"yes": True}

    def option(self: SweepHandover, st: Any, belief: Any) -> SweepOption:
        if st.t_s == state.t_s or reach_after["yes"]:
            return _fake_option(st.t_s, 500.0)
        return _fake_option(st.t_s, math.inf)

    monkeypatch.setattr(SweepHandover, "option", option)
    h.restart(state.t_s, b.mass)  # no rate history yet: only the deadline can hand over
    assert h.hand_over(state, b, step) is None  # type: ignore[arg-type]
    reach_after["yes"] = False
    h.restart(state.t_s, b.mass)
    out = h.hand_over(state, b, step)  # type: ignore[arg-type]
    assert out is not None and out.t0_s == state.t_s
