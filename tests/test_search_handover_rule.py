"""The hand-over rule the closed loop follows (planner.handover_rule): the same decision as plan_mission."""

from __future__ import annotations

import numpy as np
from test_search_handover import RING4, _scenario

from planner.belief import BeliefGrid
from planner.handover_rule import HandoverMemory, HandoverRule
from planner.mission_plan import SegmentStep
from planner.problem import MissionContext
from planner.search import initial_fleet_state, plan_mission, plan_segment


def _ring4(cap_s: float = 4000.0) -> tuple[MissionContext, SegmentStep, np.random.Generator]:
    """RING4 (r50 4 km) from 1 km south of the IPP, and its first segment planned as plan_mission plans it."""
    sc = _scenario(RING4, {"x_m": 15000.0, "y_m": 14000.0, "heading_deg": 0.0}, cap_s=cap_s)
    ctx = MissionContext.from_scenario(sc)
    rng = np.random.default_rng(1)
    step = plan_segment(ctx, initial_fleet_state(ctx, sc), BeliefGrid.from_scenario(sc), "acor", rng, 0)
    assert step is not None
    return ctx, step, rng


def test_decide_is_not_armed_before_two_percent_of_the_prior_is_searched_and_keeps_no_memory() -> None:
    ctx, step, _ = _ring4()
    belief0 = BeliefGrid.from_scenario(ctx.scenario)
    rule = HandoverRule.for_context(ctx, belief0.mass)
    assert rule is not None
    out = rule.decide(HandoverMemory(), initial_fleet_state(ctx, ctx.scenario), belief0, step, 0, 1000)
    assert out.steps == (step,) and out.memory == HandoverMemory() and not out.swept


def test_decide_hands_over_to_the_same_sweep_plan_mission_flies() -> None:
    ctx, step0, rng = _ring4()
    step1 = plan_segment(ctx, step0.next_state, step0.belief, "acor", rng, 1)  # plan_mission's next draw
    rule = HandoverRule.for_context(ctx, 1.0)
    assert rule is not None
    out = rule.decide(HandoverMemory(), step0.next_state, step0.belief, step1, 1, 1000)
    plan = plan_mission(ctx.scenario, "acor", np.random.default_rng(1), seed=1)
    assert out.swept and plan.segments[1].origin == "sweep"
    assert [s.segment.index for s in out.steps] == list(range(1, 1 + len(out.steps)))
    assert len(out.steps) == len(plan.segments) - 1
    for got, want in zip(out.steps, plan.segments[1:], strict=True):
        assert got.segment.origin == want.origin
        for name in ("leader", "follower_1", "follower_2"):
            np.testing.assert_array_equal(got.segment.trajectories[name], want.trajectories[name])
    # each step ends where the next starts; the memory restarts at the sweep's end
    for a, b in zip(out.steps[:-1], out.steps[1:], strict=True):
        assert a.next_state.t_s == b.segment.t_start_s
        np.testing.assert_array_equal(a.next_state.leader, b.segment.trajectories["leader"][0, 1:4])
    end = out.steps[-1]
    assert out.memory == HandoverMemory(((end.next_state.t_s, end.belief.mass),))
    assert end.belief.mass == plan.final_belief.mass


def test_an_mts_segment_after_arming_is_added_to_the_memory() -> None:
    ctx, step0, rng = _ring4(cap_s=100000.0)
    rule = HandoverRule.for_context(ctx, 1.0)
    assert rule is not None
    # a long rate window: the rate test cannot pass yet, and no deadline near: MTS keeps the segment
    mem = HandoverMemory(((0.0, 1.0),))
    step1 = plan_segment(ctx, step0.next_state, step0.belief, "acor", rng, 1)
    assert step1 is not None
    rule._handover().window_segments = 50  # type: ignore[union-attr]
    out = rule.decide(mem, step0.next_state, step0.belief, step1, 1, 1000)
    assert out.steps == (step1,)
    assert out.memory.history == ((0.0, 1.0), (step1.next_state.t_s, step1.belief.mass))
