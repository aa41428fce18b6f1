"""Evaluation accounting: every candidate counts, budgets are never exceeded, paper counting is unchanged."""

from __future__ import annotations

import hashlib
import json
import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from planner.optim import ACOR, PSO, MaxIterations, acor_budget, build_algorithm, minimize
from planner.optim.base import NoFeasibleSolution
from planner.scenario import AcorSettings, PsoSettings, Scenario
from planner.search import MissionPlan, plan_mission

ROOT = Path(__file__).resolve().parents[1]
GOLDEN = json.loads((ROOT / "tests/data/optim_paper_plans_seed1.json").read_text())["plans"]


class _Ev:
    def __init__(self, f: np.ndarray) -> None:
        self.F = f


class CountingProblem:
    """A 4-variable problem (one periodic) with an infeasible half; counts every row it is given."""

    n_var = 4
    lower = np.array([0.0, -math.pi, -1.0, -1.0])
    upper = np.array([1.0, math.pi, 1.0, 1.0])
    periodic = np.array([False, True, False, False])

    def __init__(self, feasible_fraction: float = 0.5) -> None:
        self.calls: list[int] = []
        self.cut = 1.0 - feasible_fraction

    def evaluate(self, x: np.ndarray) -> _Ev:
        assert x.ndim == 2 and x.shape[0] >= 1, "evaluate called with an empty batch"
        self.calls.append(x.shape[0])
        f = (x[:, 0] - 0.7) ** 2 + (1 - np.cos(x[:, 1] - 2.0)) + x[:, 2] ** 2 + x[:, 3] ** 2
        return _Ev(np.where(x[:, 0] >= self.cut, f, np.inf))

    def random(self, n: int, rng: np.random.Generator) -> np.ndarray:
        return rng.uniform(self.lower, self.upper, size=(n, 4))

    def heuristic(self, n: int, rng: np.random.Generator) -> np.ndarray:
        x = self.random(n, rng)
        x[:, 0] = rng.uniform(0.6, 0.8, size=n)
        return x

    def repair(self, x: np.ndarray) -> np.ndarray:
        y = np.clip(x, self.lower, self.upper)
        y[:, 1] = (x[:, 1] + math.pi) % (2 * math.pi) - math.pi
        return y


@pytest.mark.parametrize("budget", [1, 7, 50, 333, 1000])
@pytest.mark.parametrize("counting", ["paper", "budget"])
def test_acor_never_asks_for_more_than_its_budget_and_counts_every_candidate(counting: str, budget: int) -> None:
    prob = CountingProblem(feasible_fraction=0.3)
    algo = ACOR(40, 15, 0.2, 0.1, 20, np.random.default_rng(3), counting=counting,  # type: ignore[arg-type]
                max_evaluations=budget)
    try:
        res = minimize(prob, algo, MaxIterations(1_000_000))
        assert res.n_evaluations == sum(prob.calls)
    except NoFeasibleSolution:
        assert budget < 40  # only a budget smaller than one archive can leave it empty
    assert sum(prob.calls) == algo.state.n_evaluations
    assert sum(prob.calls) <= budget
    assert sum(prob.calls) == budget or algo.state.n_evaluations < budget and not algo.state.budget_exhausted


def test_budget_counting_spends_exactly_archive_plus_h_per_iteration() -> None:
    a = AcorSettings(archive_size=40, new_solutions=15, iterations=20, counting="budget")
    prob = CountingProblem(feasible_fraction=1.0)  # the archive fills in one batch
    algo, iters = build_algorithm("acor", a, PsoSettings(), np.random.default_rng(5))
    res = minimize(prob, algo, MaxIterations(iters))
    assert acor_budget(a) == 40 + 15 * 20 == sum(prob.calls) == res.n_evaluations
    assert prob.calls[0] == 40 and set(prob.calls[1:]) == {15}  # one batch per iteration, none redrawn
    assert res.iterations == 21  # the archive (iteration 0) plus 20 batches


def test_budget_counting_redraws_only_the_archive_on_a_mostly_infeasible_problem() -> None:
    a = AcorSettings(archive_size=40, new_solutions=15, iterations=20, counting="budget")
    prob = CountingProblem(feasible_fraction=0.3)
    algo, iters = build_algorithm("acor", a, PsoSettings(), np.random.default_rng(5))
    res = minimize(prob, algo, MaxIterations(iters))
    rounds = next(i for i, n in enumerate(prob.calls) if n != 40)
    assert rounds > 1 and sum(prob.calls) == res.n_evaluations == 40 + 15 * 20
    assert set(prob.calls[rounds:-1]) == {15} and 1 <= prob.calls[-1] <= 15


def test_paper_counting_spends_more_than_the_nominal_budget_on_a_mostly_infeasible_problem() -> None:
    prob = CountingProblem(feasible_fraction=0.3)
    res = minimize(prob, ACOR(40, 15, 0.2, 0.1, 20, np.random.default_rng(5)), MaxIterations(20))
    assert res.n_evaluations == sum(prob.calls) > 40 + 15 * 19  # the redraw rule of Algorithm 1


@pytest.mark.parametrize("budget", [1, 79, 80, 81, 555])
def test_pso_truncates_its_last_move_to_the_budget(budget: int) -> None:
    prob = CountingProblem(feasible_fraction=1.0)
    p = PsoSettings(swarm_size=80, iterations=40, max_evaluations=budget)
    algo, iters = build_algorithm("pso", AcorSettings(), p, np.random.default_rng(2))
    res = minimize(prob, algo, MaxIterations(iters))
    assert sum(prob.calls) == res.n_evaluations == budget
    assert prob.calls[-1] == (budget - 1) % 80 + 1


def test_pso_counts_swarm_times_iterations_without_a_budget() -> None:
    prob = CountingProblem()
    res = minimize(prob, PSO(20, 1.0, 0.99, 1.9, 2.0, np.random.default_rng(0)), MaxIterations(7))
    assert sum(prob.calls) == res.n_evaluations == 140


def segments_sha256(plan: MissionPlan) -> str:
    """Everything a segment of plan.json carries, trajectories included, as one digest."""
    h = hashlib.sha256()
    for s in plan.segments:
        h.update(repr((s.index, s.t_start_s, s.t_end_s, s.waypoint_m, s.final_heading_rad, s.azimuth_deg, s.J,
                       s.ET, s.CB, s.tail, s.best_J_per_iteration, s.iterations_used, s.converged_iteration,
                       s.n_evaluations, s.origin)).encode())
        for a in s.J_per_iteration:
            h.update(np.asarray(a).tobytes())
        for k in sorted(s.trajectories):
            h.update(np.asarray(s.trajectories[k]).tobytes())
    return h.hexdigest()


def _scenario(name: str, **acor: Any) -> Scenario:
    d = json.loads((ROOT / f"scenarios/{name}.json").read_text())
    d["acor"].update(acor)
    return Scenario.model_validate(d)


@pytest.mark.parametrize("key", sorted(GOLDEN))
def test_paper_counting_reproduces_the_plans_from_before_budgets_bit_for_bit(key: str) -> None:
    name, optimizer = key.split(":")
    plan = plan_mission(_scenario(name), optimizer, np.random.default_rng(1), seed=1)
    want = GOLDEN[key]
    assert [s.n_evaluations for s in plan.segments] == want["n_evaluations"]
    assert [s.J for s in plan.segments] == want["J"]
    assert segments_sha256(plan) == want["sha256"]


def test_budget_counting_plans_report_exactly_the_budget_per_segment_and_repeat_per_seed() -> None:
    sc = _scenario("scenario-1", counting="budget", max_evaluations=400)
    a = plan_mission(sc, "acor", np.random.default_rng(4), seed=4)
    b = plan_mission(sc, "acor", np.random.default_rng(4), seed=4)
    assert segments_sha256(a) == segments_sha256(b)
    assert {s.n_evaluations for s in a.segments if s.origin == "optimizer"} == {400}


@pytest.mark.parametrize("budget", [1, 39, 41, 250, 777])
def test_acor_plus_spends_exactly_its_budget_and_never_more(budget: int) -> None:
    prob = CountingProblem(feasible_fraction=0.3)
    a = AcorSettings(archive_size=40, new_solutions=15, iterations=20, max_evaluations=budget)
    algo, iters = build_algorithm("acor+", a, PsoSettings(), np.random.default_rng(8))
    try:
        res = minimize(prob, algo, MaxIterations(iters))
        assert res.n_evaluations == budget
    except NoFeasibleSolution:
        assert budget < 40
    assert sum(prob.calls) == algo.state.n_evaluations <= budget


def test_acor_plus_beats_acor_at_the_same_budget_on_a_smooth_problem_over_10_seeds() -> None:
    plus, paper = [], []
    for seed in range(10):
        for name, out in (("acor+", plus), ("acor", paper)):
            a = AcorSettings(archive_size=40, new_solutions=15, iterations=30, counting="budget")
            algo, iters = build_algorithm(name, a, PsoSettings(), np.random.default_rng(seed))
            res = minimize(CountingProblem(feasible_fraction=0.5), algo, MaxIterations(iters))
            assert res.n_evaluations == 40 + 15 * 30
            out.append(res.f)
    assert sum(x < y for x, y in zip(plus, paper, strict=True)) >= 9
    # the final compass search (optimum 0 at (0.7, 2, 0, 0)); on this unimodal problem the coordinate
    # scans (64 evaluations per burst) cannot pay off: median 0.0012 without them, 0.0041 with (paper 0.030)
    assert np.median(plus) < 0.2 * np.median(paper)


def test_acor_plus_gives_the_same_plan_for_the_same_seed() -> None:
    sc = _scenario("scenario-1", max_evaluations=300)
    a = plan_mission(sc, "acor+", np.random.default_rng(2), seed=2)
    b = plan_mission(sc, "acor+", np.random.default_rng(2), seed=2)
    assert segments_sha256(a) == segments_sha256(b)
    assert {s.n_evaluations for s in a.segments if s.origin == "optimizer"} == {300}


@pytest.mark.parametrize("optimizer,acor", [("acor", {}), ("acor", {"counting": "budget"}), ("acor+", {}), ("pso", {})])
def test_plan_reports_every_candidate_its_optimiser_evaluated(
    optimizer: str, acor: dict[str, Any], monkeypatch: pytest.MonkeyPatch
) -> None:
    import planner.search as search

    counted: list[int] = []
    real = search.minimize

    class Counting:
        def __init__(self, inner: Any) -> None:
            self.inner, self.rows = inner, 0
            self.n_var, self.lower, self.upper, self.periodic = inner.n_var, inner.lower, inner.upper, inner.periodic

        def evaluate(self, x: np.ndarray) -> Any:
            self.rows += np.atleast_2d(x).shape[0]
            return self.inner.evaluate(x)

        def __getattr__(self, name: str) -> Any:
            return getattr(self.inner, name)

    def counting_minimize(problem: Any, algorithm: Any, termination: Any) -> Any:
        wrapped = Counting(problem)
        res = real(wrapped, algorithm, termination)
        counted.append(wrapped.rows)
        assert res.n_evaluations == wrapped.rows
        return res

    monkeypatch.setattr(search, "minimize", counting_minimize)
    plan = plan_mission(_scenario("scenario-1", **acor), optimizer, np.random.default_rng(3), seed=3)
    used = [s.n_evaluations for s in plan.segments if s.origin == "optimizer"]
    assert used and all(n in counted for n in used)
