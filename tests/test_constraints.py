"""The fused numba constraint/CB kernel agrees with the plain numpy reference."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from gcs.files.scenario import load_scenario
from planner.belief import BeliefGrid
from planner.cost import coverage_bandwidth
from planner.formation import initial_follower_state
from planner.problem import FleetState, MissionContext, SegmentProblem

ROOT = Path(__file__).resolve().parents[1]


def _problem() -> SegmentProblem:
    sc = load_scenario(ROOT / "scenarios/scenario-2.json")
    ctx = MissionContext.from_scenario(sc)
    lead = np.array([7000.0, 10000.0, 0.0])
    fol = initial_follower_state(lead, ctx.follower, math.radians(60.0), ctx.speed_m_s)
    return SegmentProblem(ctx, FleetState(0.0, lead, fol, 60.0), BeliefGrid.from_scenario(sc))


def test_numba_constraint_check_matches_numpy_reference_near_the_corridor() -> None:
    pb = _problem()
    x = pb.repair(pb.random(400, np.random.default_rng(5)))
    tr = pb.simulate(x)
    fast = pb.constraint_violation(tr)
    ref = pb.constraint_violation_reference(tr)
    assert 0.05 < fast.mean() < 0.995  # a mix of feasible and infeasible candidates
    assert np.array_equal(fast, ref)


def test_cb_in_evaluate_matches_the_numpy_coverage_bandwidth() -> None:
    pb = _problem()
    x = pb.repair(pb.random(50, np.random.default_rng(6)))
    ev = pb.evaluate(x, complete=True)
    tr = pb.simulate(x)
    h = pb.ctx.horizon_steps
    cb = coverage_bandwidth(tr.leader[:, :h], tr.followers[:, :, :h], tr.valid[:, :h], pb.ctx.sensor_radius_m)
    assert np.allclose(ev.CB, cb, rtol=1e-12)


def test_feasible_only_agrees_with_evaluate() -> None:
    pb = _problem()
    x = pb.random(300, np.random.default_rng(8))
    assert np.array_equal(pb.feasible(x), pb.evaluate(x).feasible)
