"""The fused rollout (planner.rollout) gives the numbers of the separate reference kernels."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from gcs.files.scenario import load_scenario
from planner.belief import BeliefGrid
from planner.formation import initial_follower_state
from planner.problem import FleetState, MissionContext, SegmentProblem
from planner.rollout import rollout

ROOT = Path(__file__).resolve().parents[1]


def _problem(name: str, lead_pose: tuple[float, float, float], psi_deg: float) -> SegmentProblem:
    sc = load_scenario(ROOT / f"scenarios/{name}.json")
    ctx = MissionContext.from_scenario(sc)
    lead = np.array(lead_pose)
    fol = initial_follower_state(lead, ctx.follower, math.radians(psi_deg), ctx.speed_m_s)
    return SegmentProblem(ctx, FleetState(0.0, lead, fol, psi_deg), BeliefGrid.from_scenario(sc))


CASES = [
    ("scenario-1", (10000.0, 10000.0, 0.5), 60.0),
    ("scenario-2", (7000.0, 10000.0, 0.0), 60.0),  # in front of the corridor
    ("scenario-2", (1500.0, 1500.0, 2.5), 90.0),  # near the border, heading out
]


def _candidates(pb: SegmentProblem, seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    return pb.repair(np.concatenate([pb.random(150, rng), pb.heuristic(150, rng)]))


@pytest.mark.parametrize(("name", "pose", "psi"), CASES)
def test_fused_simulation_is_bitwise_the_reference_simulation(
    name: str, pose: tuple[float, float, float], psi: float
) -> None:
    pb = _problem(name, pose, psi)
    x = _candidates(pb, 1)
    for full in (False, True):
        a, r = pb.simulate(x, full_length=full), pb.simulate_reference(x, full_length=full)
        assert np.array_equal(a.count, r.count)
        assert np.array_equal(a.leader, r.leader)
        assert np.array_equal(a.followers, r.followers)
        assert np.array_equal(a.azimuth_rad, r.azimuth_rad)


@pytest.mark.parametrize(("name", "pose", "psi"), CASES)
def test_fused_evaluation_matches_the_reference_kernels(name: str, pose: tuple[float, float, float], psi: float) -> None:
    pb = _problem(name, pose, psi)
    x = _candidates(pb, 2)
    ref = pb.evaluate_reference(x)
    full = pb.evaluate(x, complete=True)
    fast = pb.evaluate(x)
    ok = ref.feasible
    assert 0 < ok.sum() < ok.size  # both kinds present
    assert np.array_equal(full.feasible, ok) and np.array_equal(fast.feasible, ok)
    assert np.array_equal(pb.feasible(x), ok)
    for key in ("J", "ET", "CB", "tail", "observed_mass"):
        assert np.array_equal(getattr(full, key), getattr(ref, key)), key
        assert np.array_equal(getattr(fast, key)[ok], getattr(ref, key)[ok]), key
    assert np.array_equal(fast.F, ref.F)


def test_early_exit_leaves_the_cost_of_infeasible_candidates_undefined() -> None:
    pb = _problem("scenario-2", (7000.0, 10000.0, 0.0), 60.0)
    x = _candidates(pb, 3)
    ev = pb.evaluate(x)
    bad = ~ev.feasible & ~np.isinf(pb.evaluate(x, complete=True).CB)  # stopped by a constraint
    assert bad.any()
    assert np.isnan(ev.J[bad]).all() and np.isnan(ev.ET[bad]).all() and np.isnan(ev.tail[bad]).all()
    assert np.isinf(ev.F[~ev.feasible]).all()


def test_rollout_refuses_counts_beyond_its_arrays() -> None:
    pb = _problem("scenario-1", (10000.0, 10000.0, 0.0), 60.0)
    x = _candidates(pb, 4)[:5]
    paths, count = pb._dubins(x)
    ctx = pb.ctx
    with pytest.raises(ValueError, match="count must lie in"):
        rollout(paths, count + 10_000, 50, 5, ctx.speed_m_s * ctx.dt_s, 60.0, x[:, 3], ctx.azimuth_rate_deg_s,
                ctx.dt_s, pb.state.followers, ctx.follower, ctx.obstacles, pb.limits)
