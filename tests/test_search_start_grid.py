"""The first segment also weighs a deterministic grid over the decision box by the same J (planner.candidates)."""

from __future__ import annotations

import math
import sys
from pathlib import Path
from typing import Any

import numpy as np

from planner.belief import BeliefGrid
from planner.candidates import GRID_SHAPE, start_grid
from planner.problem import MissionContext, SegmentProblem
from planner.scenario import Scenario
from planner.search import initial_fleet_state, plan_mission

ROOT = Path(__file__).resolve().parents[1]


def _ring1_0(start_grid_on: bool) -> Scenario:
    sys.path.insert(0, str(ROOT / "benchmarks"))
    from search_effectiveness import build_instance  # the benchmark's ring1 instance 0 (r50 ~ 1 km)

    d: dict[str, Any] = build_instance("ring1", 0)
    d["planning"] = {"start_grid": start_grid_on}
    d["stop"] = {"mode": "segments", "segments": 1}
    return Scenario.model_validate(d)


def test_start_grid_spans_the_decision_box_and_respects_its_bounds() -> None:
    sc = _ring1_0(True)
    ctx = MissionContext.from_scenario(sc)
    pb = SegmentProblem(ctx, initial_fleet_state(ctx, sc), BeliefGrid.from_scenario(sc))
    x = start_grid(pb)
    assert x.shape == (math.prod(GRID_SHAPE), 4)
    assert (x[:, 0] >= ctx.waypoint_min_m - 1e-9).all() and (x[:, 0] <= ctx.waypoint_max_m + 1e-9).all()
    assert np.unique(np.round(x[:, 1], 9)).size == GRID_SHAPE[1]
    assert set(np.unique(x[:, 3])) == {ctx.azimuth_min_deg, pb.state.azimuth_deg, ctx.azimuth_max_deg}


def test_first_segment_takes_the_grid_when_its_j_is_lower_and_says_so() -> None:
    with_grid = plan_mission(_ring1_0(True), "acor", np.random.default_rng(0), seed=0).segments[0]
    alone = plan_mission(_ring1_0(False), "acor", np.random.default_rng(0), seed=0).segments[0]
    assert alone.origin == "optimizer"
    assert with_grid.J <= alone.J
    assert with_grid.n_evaluations == alone.n_evaluations + math.prod(GRID_SHAPE)  # the grid is counted
    # on this start the grid wins (ACO_R's J 103.9, the grid's 96.2: 72 % of the prior searched against 61 %)
    assert with_grid.origin == "grid"
    assert with_grid.J < 0.97 * alone.J
    assert with_grid.best_J_per_iteration == alone.best_J_per_iteration  # the optimiser's record is kept
    assert with_grid.J < with_grid.best_J_per_iteration[-1]
    assert with_grid.remaining_mass_end < alone.remaining_mass_end


def test_later_segments_do_not_evaluate_the_grid() -> None:
    d = _ring1_0(True).model_dump(mode="json")
    d["stop"] = {"mode": "segments", "segments": 3}
    plan = plan_mission(Scenario.model_validate(d), "acor", np.random.default_rng(0), seed=0)
    assert all(s.origin != "grid" for s in plan.segments[1:])
    assert all(s.n_evaluations < math.prod(GRID_SHAPE) for s in plan.segments[1:])


def test_a_budgeted_first_segment_spends_its_budget_only() -> None:
    d = _ring1_0(True).model_dump(mode="json")
    d["acor"]["max_evaluations"] = 500
    d["acor"]["counting"] = "budget"
    seg = plan_mission(Scenario.model_validate(d), "acor", np.random.default_rng(0), seed=0).segments[0]
    assert seg.origin == "optimizer" and seg.n_evaluations == 500
