"""Core-first (nested) sweeps of the hand-over (planner.handover_nested, issue 10)."""

from __future__ import annotations

import math

import numpy as np

from planner.baselines import datum_m
from planner.belief import BeliefGrid
from planner.handover import SweepHandover
from planner.handover_nested import nested_options
from planner.problem import MissionContext
from planner.scenario import Scenario
from planner.search import initial_fleet_state

SIZE_M = 30000.0
UAV = {"speed_m_s": 57, "max_bank_deg": 33, "sensor_radius_m": 250}
RING4 = {"kind": "distance_rings", "ipp_x_m": 15000.0, "ipp_y_m": 15000.0,
         "rings": {"r25_m": 1800.0, "r50_m": 4000.0, "r75_m": 7200.0, "r95_m": 12800.0}}


def _setup(cap_s: float) -> tuple[SweepHandover, MissionContext, Scenario]:
    s = Scenario.model_validate({
        "name": "t", "area": {"width_m": SIZE_M, "height_m": SIZE_M, "nx": 50, "ny": 50}, "uav": UAV,
        "prior": RING4, "start": {"x_m": 15000.0, "y_m": 13000.0, "heading_deg": 90.0},
        "stop": {"mode": "segments", "segments": 1000, "time_cap_s": cap_s}})
    ctx = MissionContext.from_scenario(s)
    h = SweepHandover.for_context(ctx)
    assert h is not None
    h.prior_mass = BeliefGrid.from_scenario(s).mass
    return h, ctx, s


def _farthest_lane_end_m(legs: tuple, centre: tuple[float, float]) -> float:
    return max(math.hypot(float(lg.goal[0]) - centre[0], float(lg.goal[1]) - centre[1]) for lg in legs)


def test_a_core_first_sweep_flies_the_dense_middle_first_then_covers_the_rest_by_the_cap() -> None:
    h, ctx, s = _setup(12300.0)
    b = BeliefGrid.from_scenario(s)
    state = initial_fleet_state(ctx, s)
    single = [o for k in range(len(h.layouts)) if (o := h._option(k, state, b, False)) is not None]
    nested = nested_options(h, state, b)
    assert single and nested
    centre = datum_m(s)
    for o in nested:
        # its first lanes stay well inside the single sweep's extent (the core), the whole still reaches the goal
        first = o.legs[: max(2, len(o.legs) // 4)]
        assert _farthest_lane_end_m(first, centre) < 0.8 * _farthest_lane_end_m(o.legs, centre)
        assert o.covered_mass <= b.mass + 1e-12
    assert any(math.isfinite(o.goal_s) for o in nested)
    # on this ring prior the core first beats the single nearest-first sweep (the order its outer part flies)
    assert min(o.cost_s for o in nested) < min(o.cost_s for o in single)


def test_offering_nested_sweeps_never_makes_the_chosen_sweep_worse() -> None:
    h, ctx, s = _setup(12300.0)
    b = BeliefGrid.from_scenario(s)
    state = initial_fleet_state(ctx, s)
    with_nested = h.option(state, b)
    h.nested = False
    without = h.option(state, b)
    assert with_nested is not None and without is not None
    assert with_nested.cost_s <= without.cost_s  # more candidates under the same rule: never a worse choice
    assert np.isfinite(with_nested.goal_s)
