"""What the paper's scenarios must show (issue 2, "What must be shown")."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from track_checks import max_curvature_1_m

from gcs.files.scenario import load_scenario
from planner.belief import BeliefGrid
from planner.formation import formation_metrics, initial_follower_state
from planner.optim import ACOR, PSO, MaxIterations, minimize
from planner.problem import FleetState, MissionContext, SegmentProblem
from planner.search import VEHICLES, MissionPlan, SegmentPlan, initial_fleet_state, plan_mission, plan_segment

ROOT = Path(__file__).resolve().parents[1]
AZIMUTH_TOL_DEG = 2.0  # documented tracking tolerance of the measured azimuth (README)


@pytest.fixture(scope="module")
def plan1() -> MissionPlan:
    return plan_mission(load_scenario(ROOT / "scenarios/scenario-1.json"), "acor", np.random.default_rng(1), 1)


@pytest.fixture(scope="module")
def plan2() -> MissionPlan:
    return plan_mission(load_scenario(ROOT / "scenarios/scenario-2.json"), "acor", np.random.default_rng(1), 1)


def _metrics(plan: MissionPlan):
    t = plan.trajectories
    lead = t["leader"][:, 1:4]
    fol = np.stack([t["follower_1"][:, 1:4], t["follower_2"][:, 1:4]])
    return formation_metrics(lead, fol, plan.scenario.formation_distance_m)


def test_scenario1_every_segment_converges_within_30_and_most_within_17(plan1) -> None:
    conv = [s.converged_iteration for s in plan1.segments]
    assert len(conv) == 5
    assert max(conv) <= 30
    assert sum(c <= 17 for c in conv) >= 3
    for s in plan1.segments:
        assert s.best_J_per_iteration[-1] == pytest.approx(s.J)
        assert all(a >= b for a, b in zip(s.best_J_per_iteration, s.best_J_per_iteration[1:], strict=False))


def test_scenario1_formation_is_held(plan1) -> None:
    m = _metrics(plan1)
    d = plan1.scenario.formation_distance_m
    assert np.abs(m.distance_error_m).max() <= 0.1 * d
    assert m.azimuth_deg.min() >= 30 - AZIMUTH_TOL_DEG
    assert m.azimuth_deg.max() <= 90 + AZIMUTH_TOL_DEG
    assert np.all(m.elevation_deg == 0)


@pytest.mark.parametrize("fixture", ["plan1", "plan2"])
def test_every_vehicle_curvature_at_most_one_over_rmin(fixture, request) -> None:
    plan = request.getfixturevalue(fixture)
    rmin = plan.scenario.uav.min_turn_radius_m
    for name in VEHICLES:
        tr = plan.trajectories[name]
        assert max_curvature_1_m(tr) <= (1.0 / rmin) * 1.01, name


def test_trajectories_are_on_a_fixed_time_step(plan1) -> None:
    for name in VEHICLES:
        t = plan1.trajectories[name][:, 0]
        assert np.allclose(np.diff(t), plan1.dt_s)
    assert plan1.remaining_mass[-1] == pytest.approx(plan1.final_belief.mass)


def test_scenario2_stays_outside_grown_obstacles_narrows_and_finds_the_target(plan2) -> None:
    ctx = MissionContext.from_scenario(plan2.scenario)
    pts = np.concatenate([plan2.trajectories[n][:, 1:3] for n in VEHICLES])
    assert not ctx.obstacles.in_grown_exact(pts).any()
    assert not ctx.obstacles.outside_area(pts).any()
    # inside the corridor the formation is narrower than the 700 m free width; at 90 deg it is 1000 m
    lead = plan2.trajectories["leader"]
    in_corridor = (lead[:, 1] > 8750) & (lead[:, 1] < 11250)
    assert in_corridor.any()
    spread = np.abs(plan2.trajectories["follower_1"][:, 2] - plan2.trajectories["follower_2"][:, 2])
    assert spread[in_corridor].max() < 700
    assert _metrics(plan2).azimuth_deg[:, in_corridor].max() < 45
    assert plan2.detection is not None
    tgt = plan2.scenario.target
    assert tgt is not None
    assert math.hypot(plan2.detection.position_m[0] - tgt.x_m, plan2.detection.position_m[1] - tgt.y_m) <= 250


SEEDS_2 = range(1, 11)


@pytest.fixture(scope="module")
def plans2(plan2) -> dict[int, MissionPlan]:
    """Scenario II with its real Table 4 settings, ACO_R, seeds 1..10 (seed 1 is ``plan2``)."""
    sc = plan2.scenario
    out = {1: plan2}
    for seed in SEEDS_2[1:]:
        out[seed] = plan_mission(sc, "acor", np.random.default_rng(seed), seed)
    return out


def test_scenario2_finds_the_target_on_at_least_9_of_seeds_1_to_10(plans2) -> None:
    found = {seed: p.detection is not None for seed, p in plans2.items()}
    assert sum(found.values()) >= 9, {seed: p.stop_reason for seed, p in plans2.items()}
    tgt = plans2[1].scenario.target
    assert tgt is not None
    for p in plans2.values():
        if p.detection is not None:
            assert p.stop_reason == "target detected"
            assert math.hypot(p.detection.position_m[0] - tgt.x_m, p.detection.position_m[1] - tgt.y_m) <= 250
            assert p.detection.t_s < 600  # through the corridor on the way, no wandering in front of it


def test_scenario2_every_seed_stays_clear_of_obstacles_and_keeps_the_formation(plans2) -> None:
    ctx = MissionContext.from_scenario(plans2[1].scenario)
    d = ctx.distance_m
    relaxed_tol = 2.5 * AZIMUTH_TOL_DEG  # a relaxed (fallback) segment allows 2.5 x the tolerance
    for seed, p in plans2.items():
        pts = np.concatenate([p.trajectories[n][:, 1:3] for n in VEHICLES])
        assert not ctx.obstacles.in_grown_exact(pts).any(), seed
        assert not ctx.obstacles.outside_area(pts).any(), seed
        m = _metrics(p)
        assert np.abs(m.distance_error_m).max() <= 0.1 * d, seed
        assert m.azimuth_deg.min() >= 30 - relaxed_tol, seed
        assert m.azimuth_deg.max() <= 90 + AZIMUTH_TOL_DEG, seed
        assert m.follower_separation_m.min() >= 0.95 * 2 * p.scenario.uav.sensor_radius_m, seed


def test_a_dead_end_is_left_by_rechoosing_the_previous_segment(plans2) -> None:
    """Seed 6: plan_segment alone runs into a dead end in front of the corridor; plan_mission backtracks."""
    sc = plans2[6].scenario
    ctx = MissionContext.from_scenario(sc)
    rng = np.random.default_rng(6)
    state, belief = initial_fleet_state(ctx, sc), BeliefGrid.from_scenario(sc)
    steps = []
    while (step := plan_segment(ctx, state, belief, "acor", rng, len(steps))) is not None:
        steps.append(step)
        state, belief = step.next_state, step.belief
        assert len(steps) < 4
    assert len(steps) >= 1 and state.leader[0] < 9000  # stuck west of the ridge
    full = plans2[6]
    assert full.detection is not None
    n = len(steps)
    for a, b in zip(steps[:-1], full.segments[: n - 1], strict=True):
        assert np.array_equal(a.segment.trajectories["leader"], b.trajectories["leader"])
    assert not np.array_equal(steps[-1].segment.trajectories["leader"], full.segments[n - 1].trajectories["leader"])


def test_plan_segment_requiring_a_continuation_flies_through_seed_6s_dead_end(plans2) -> None:
    """What the closed-loop runner does (it cannot backtrack over uploaded segments)."""
    sc = plans2[6].scenario
    ctx = MissionContext.from_scenario(sc)
    rng = np.random.default_rng(6)
    state, belief = initial_fleet_state(ctx, sc), BeliefGrid.from_scenario(sc)
    assert sc.target is not None
    target = (sc.target.x_m, sc.target.y_m)
    steps = []
    while len(steps) < 10:
        step = plan_segment(ctx, state, belief, "acor", rng, len(steps), target, require_continuation=True)
        assert step is not None, f"dead end after {len(steps)} segments"
        steps.append(step)
        state, belief = step.next_state, step.belief
        if step.detection is not None:
            break
    assert steps[-1].detection is not None and state.leader[0] > 12000  # through the corridor
    grown = ctx.obstacles
    for st in steps:
        for name in VEHICLES:
            assert not grown.in_grown_exact(st.segment.trajectories[name][:, 1:3]).any()


def test_on_segment_reports_each_final_segment_once_in_order() -> None:
    from planner.scenario import Scenario, minimal_scenario_dict

    d = minimal_scenario_dict()
    d["stop"] = {"mode": "segments", "segments": 3}
    d["acor"] = {"archive_size": 10, "new_solutions": 5, "iterations": 3}
    seen: list[SegmentPlan] = []
    plan = plan_mission(Scenario.model_validate(d), "acor", np.random.default_rng(2), on_segment=seen.append)
    assert [s.index for s in seen] == [0, 1, 2]
    assert all(a is b for a, b in zip(seen, plan.segments, strict=True))


def _segment0_problem(seed: int) -> SegmentProblem:
    sc = load_scenario(ROOT / "scenarios/scenario-2.json")
    ctx = MissionContext.from_scenario(sc)
    lead = np.array([sc.start.x_m, sc.start.y_m, math.radians(sc.start.heading_deg)])
    psi0 = sc.formation.initial_azimuth_deg
    st = FleetState(0.0, lead, initial_follower_state(lead, ctx.follower, math.radians(psi0), ctx.speed_m_s), psi0)
    return SegmentProblem(ctx, st, BeliefGrid.from_scenario(sc))


REACH_TOL = 0.0025  # "reaches" = within 0.25 % of PSO's final best J (documented in the README)


def test_acor_reaches_psos_final_best_in_fewer_iterations_over_10_seeds() -> None:
    sc = load_scenario(ROOT / "scenarios/scenario-2.json")
    a, p = sc.acor, sc.pso
    acor_iters, pso_iters = [], []
    for seed in range(10):
        r_pso = minimize(_segment0_problem(seed), PSO(p.swarm_size, p.inertia, p.inertia_damping,
                         p.personal_coeff, p.global_coeff, np.random.default_rng(seed)), MaxIterations(p.iterations))
        r_aco = minimize(_segment0_problem(seed), ACOR(a.archive_size, a.new_solutions, a.xi, a.q,
                         a.heuristic_percent, np.random.default_rng(seed)), MaxIterations(a.iterations))
        h_aco = np.asarray(r_aco.best_f_per_iteration)
        reach = np.flatnonzero(h_aco <= r_pso.f * (1 + REACH_TOL))
        acor_iters.append(int(reach[0]) if reach.size else 10**6)
        pso_iters.append(r_pso.converged_iteration(rel_tol=REACH_TOL))
    wins = sum(x < y for x, y in zip(acor_iters, pso_iters, strict=True))
    assert wins >= 8, (acor_iters, pso_iters)
    assert np.median(acor_iters) < np.median(pso_iters)


@pytest.mark.parametrize("optimizer", ["acor", "pso"])
def test_same_seed_gives_the_same_plan(optimizer) -> None:
    from planner.scenario import Scenario, minimal_scenario_dict

    d = minimal_scenario_dict()
    d["stop"] = {"mode": "segments", "segments": 2}
    d["acor"] = {"archive_size": 12, "new_solutions": 6, "iterations": 4}
    d["pso"] = {"swarm_size": 12, "iterations": 4}
    sc = Scenario.model_validate(d)
    a = plan_mission(sc, optimizer, np.random.default_rng(7))
    b = plan_mission(sc, optimizer, np.random.default_rng(7))
    c = plan_mission(sc, optimizer, np.random.default_rng(8))
    for name in VEHICLES:
        assert np.array_equal(a.trajectories[name], b.trajectories[name])
    assert not np.array_equal(a.trajectories["leader"], c.trajectories["leader"])
