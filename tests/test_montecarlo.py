"""Tests for gcs.study.montecarlo: runs over seeds, reach iterations, JSON/CSV/PNG outputs."""

from __future__ import annotations

import csv
import dataclasses
import json
import math
from pathlib import Path

import matplotlib.image as mpimg
import numpy as np
import pytest

import gcs.study.montecarlo as mc
from gcs.study.montecarlo import (
    CSV_COLUMNS,
    MonteCarloResult,
    MonteCarloRun,
    reach_iteration,
    run_montecarlo,
    write_montecarlo_outputs,
)
from planner.scenario import Scenario, minimal_scenario_dict

OPTIMIZERS = ["acor", "pso"]


def small_scenario() -> Scenario:
    d = minimal_scenario_dict()
    d["stop"] = {"mode": "segments", "segments": 2}
    d["acor"] = {"archive_size": 10, "new_solutions": 5, "iterations": 4}
    d["pso"] = {"swarm_size": 30, "iterations": 4}
    return Scenario.model_validate(d)


@pytest.fixture(scope="module")
def result() -> MonteCarloResult:
    return run_montecarlo(small_scenario(), 2, OPTIMIZERS, base_seed=2, progress=False)


def without_wall_time(run: MonteCarloRun) -> MonteCarloRun:
    return dataclasses.replace(run, wall_s=0.0)


def test_runs_cover_every_optimizer_and_seed_in_order(result: MonteCarloResult) -> None:
    assert [(r.optimizer, r.seed) for r in result.runs] == [("acor", 2), ("acor", 3), ("pso", 2), ("pso", 3)]
    for r in result.runs:
        assert r.ok, r.error
        assert r.segments == 2
        assert r.mean_J == pytest.approx(float(np.mean(r.segment_J)))
        assert len(r.best_J_per_iteration) == 2
        for h in r.best_J_per_iteration:
            assert len(h) == 4  # iterations setting, iteration 0 included
            finite = [v for v in h if math.isfinite(v)]
            assert finite == sorted(finite, reverse=True)  # best so far never gets worse
        assert r.detection_t_s is None  # the scenario has no target
        assert r.wall_s > 0
        assert r.stop_reason == "2 segments planned"


def test_same_seed_gives_identical_results_and_another_seed_differs(result: MonteCarloResult) -> None:
    again = run_montecarlo(small_scenario(), 1, OPTIMIZERS, base_seed=2, progress=False)
    first = [without_wall_time(r) for r in result.runs if r.seed == 2]
    assert [without_wall_time(r) for r in again.runs] == first
    other = [r for r in result.runs if r.seed == 3]
    assert [r.segment_J for r in other] != [r.segment_J for r in first]


def test_every_optimiser_solves_the_reference_plans_segment_problems_from_its_start_states(
        result: MonteCarloResult) -> None:
    assert [(p.seed, p.segment) for p in result.same_start] == [(2, 0), (2, 1), (3, 0), (3, 1)]
    for p in result.same_start:
        plan = mc.plan_mission(small_scenario(), "acor", np.random.default_rng(p.seed), seed=p.seed)
        seg = plan.segments[p.segment]  # the reference (first optimiser) plan's segment, as planned
        assert p.reference == "acor" and p.t_start_s == seg.t_start_s
        assert p.start_leader_m == pytest.approx(tuple(seg.trajectories["leader"][0, 1:3]), abs=1e-6)
        assert p.origin == ("optimizer", "optimizer")
        for opt in OPTIMIZERS:
            curve = p.curve(opt)
            assert curve and len(curve) == 4 and list(curve) == sorted(curve, reverse=True)
    # from segment 1 on the missions part: the PSO mission's own segment 1 starts elsewhere
    pso_plan = mc.plan_mission(small_scenario(), "pso", np.random.default_rng(2), seed=2)
    p1 = next(p for p in result.same_start if (p.seed, p.segment) == (2, 1))
    assert tuple(pso_plan.segments[1].trajectories["leader"][0, 1:3]) != pytest.approx(p1.start_leader_m)


def test_reach_table_compares_both_directions_on_the_shared_problems(result: MonteCarloResult) -> None:
    assert len(result.reach) == 2 * 2 * 2  # seeds x directions x segments
    by = {(x.seed, x.segment, x.optimizer): x for x in result.reach}
    same = {(p.seed, p.segment): p for p in result.same_start}
    for (seed, k, opt), x in by.items():
        ref = "pso" if opt == "acor" else "acor"
        assert x.reference == ref and x.same_start_state
        assert x.reference_final_J == same[(seed, k)].curve(ref)[-1]
        assert x.iteration == reach_iteration(same[(seed, k)].curve(opt), x.reference_final_J)
    # on the identical start state, at least one of the two reaches the other's final best
    for seed in (2, 3):
        a, p = by[(seed, 0, "acor")], by[(seed, 0, "pso")]
        assert a.iteration is not None or p.iteration is not None


def test_reach_iteration_is_first_iteration_at_or_below_target() -> None:
    assert reach_iteration([5.0, 4.0, 3.0, 3.0], 4.0) == 1
    assert reach_iteration([math.inf, 6.0, 3.0], 3.0) == 2
    assert reach_iteration([5.0, 4.5], 4.0) is None
    assert reach_iteration([], 4.0) is None
    assert reach_iteration([1.0], math.inf) is None


def test_outputs_are_written_with_one_csv_row_per_optimizer_and_run(
    result: MonteCarloResult, tmp_path: Path
) -> None:
    out = tmp_path / "mc"
    paths = write_montecarlo_outputs(result, out)
    assert [p.name for p in paths] == [
        "montecarlo.json", "montecarlo.csv", "montecarlo.parquet", "montecarlo_meanJ.png",
        "montecarlo_convergence.png",
    ]
    assert sorted(f.name for f in out.iterdir()) == sorted(p.name for p in paths)  # no temp files left

    with (out / "montecarlo.csv").open(newline="") as f:
        rows = list(csv.DictReader(f))
    assert len(rows) == 2 * len(OPTIMIZERS)
    assert tuple(rows[0].keys()) == CSV_COLUMNS
    assert [(r["optimizer"], int(r["seed"])) for r in rows] == [(r.optimizer, r.seed) for r in result.runs]
    for row, run in zip(rows, result.runs, strict=True):
        assert float(row["mean_J"]) == run.mean_J
        assert row["detection_t_s"] == ""
        assert int(row["segments"]) == 2

    doc = json.loads((out / "montecarlo.json").read_text())
    assert doc["scenario"] == "minimal"
    assert doc["runs_per_optimizer"] == 2
    assert len(doc["runs"]) == 4 and len(doc["reach"]) == len(result.reach)
    assert doc["summary"]["optimizers"]["acor"]["runs"] == 2
    assert doc["summary"]["reach"]["acor_reaches_pso/segment_0"]["comparisons"] == 2

    for name in ("montecarlo_meanJ.png", "montecarlo_convergence.png"):
        data = (out / name).read_bytes()
        assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 10_000
        assert mpimg.imread(out / name).shape[0] > 200


def test_mean_convergence_averages_runs_per_segment(result: MonteCarloResult) -> None:
    curves = result.mean_convergence("acor")
    assert len(curves) == 2
    for k, (mean, std, n) in enumerate(curves):
        assert n == 2
        stack = np.array([r.best_J_per_iteration[k] for r in result.runs_for("acor")])
        np.testing.assert_allclose(mean, stack.mean(axis=0))
        np.testing.assert_allclose(std, stack.std(axis=0), atol=1e-12)


def test_failed_plan_is_recorded_and_study_continues(monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> None:
    real = mc.plan_mission

    def flaky(scenario: Scenario, optimizer: str, rng: np.random.Generator, seed: int | None = None):  # type: ignore[no-untyped-def]
        if optimizer == "pso":
            raise RuntimeError("the optimiser found no feasible solution")
        return real(scenario, optimizer, rng, seed=seed)

    monkeypatch.setattr(mc, "plan_mission", flaky)
    res = run_montecarlo(small_scenario(), 1, OPTIMIZERS, base_seed=2, progress=False)
    acor, pso = res.runs
    assert acor.ok and not pso.ok
    assert pso.error == "the optimiser found no feasible solution"
    assert math.isnan(pso.mean_J) and pso.segments == 0
    assert res.same_start and all(p.curve("pso") for p in res.same_start)  # the shared problems still compare
    write_montecarlo_outputs(res, tmp_path)
    rows = list(csv.DictReader((tmp_path / "montecarlo.csv").open(newline="")))
    assert rows[1]["mean_J"] == "" and rows[1]["error"] == "the optimiser found no feasible solution"
    doc = json.loads((tmp_path / "montecarlo.json").read_text())  # strict JSON: NaN written as null
    assert doc["runs"][1]["mean_J"] is None
    assert doc["summary"]["optimizers"]["pso"]["failed"] == 1


def test_failed_reference_plan_is_named_in_fig10_and_failed_runs_counted_in_fig9(
        monkeypatch: pytest.MonkeyPatch) -> None:
    def no_plan(*_a: object, **_k: object) -> None:  # the reference's planning raises, as plan_mission can
        raise RuntimeError("no feasible first segment")

    monkeypatch.setattr(mc, "solve_same_start", no_plan)
    res = run_montecarlo(small_scenario(), 1, OPTIMIZERS, base_seed=4, progress=False)
    assert not res.runs[0].ok and res.runs[1].ok and res.same_start == () and res.reach == ()
    fig10 = mc.convergence_figure(res)
    assert "reference plan failed for seed 4" in fig10.texts[0].get_text()
    fig9 = mc.meanj_figure(res)
    labels = [t.get_text() for t in fig9.axes[0].get_xticklabels()]
    assert labels == ["ACOR\nn=0, 1 failed", "PSO\nn=1"], labels
    assert "failed run (no plan)" in [t.get_text() for t in fig9.axes[0].get_legend().get_texts()]


def test_fig10_panels_say_same_start_and_n(result: MonteCarloResult) -> None:
    fig = mc.convergence_figure(result)
    titles = [ax.get_title() for ax in fig.axes if ax.get_visible()]
    assert titles == ["segment 0: same start state, n=2 seeds", "segment 1: same start state, n=2 seeds"]
    for ax in fig.axes:
        assert [t.get_text() for t in ax.get_legend().get_texts()] == ["ACOR (n=2)", "PSO (n=2)"]


@pytest.mark.parametrize(
    ("kwargs", "field"),
    [
        ({"runs": 0}, "runs"),
        ({"optimizers": []}, "optimizers"),
        ({"optimizers": ["acor", "acor"]}, "optimizers"),
        ({"optimizers": ["ga"]}, "optimizers"),
        ({"base_seed": -1}, "base_seed"),
    ],
)
def test_invalid_arguments_are_rejected_naming_the_field(kwargs: dict[str, object], field: str) -> None:
    args: dict[str, object] = {"runs": 1, "optimizers": ["acor"], "base_seed": 0, "progress": False, **kwargs}
    with pytest.raises(ValueError, match=field):
        run_montecarlo(small_scenario(), **args)  # type: ignore[arg-type]
