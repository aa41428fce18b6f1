"""Tests for gcs.study.figures: mission PNGs for ACO_R plans and plans without optimiser history."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import matplotlib.image as mpimg
import numpy as np
import pytest

from gcs.study.figures import write_plan_figures
from planner.scenario import Scenario, minimal_scenario_dict
from planner.search import MissionPlan, plan_mission

PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"
ALL_FIGURES = ["paths.png", "formation.png", "cost_boxplot.png", "convergence.png", "mass.png"]


def small_scenario() -> Scenario:
    d = minimal_scenario_dict()
    d["stop"] = {"mode": "segments", "segments": 2}
    d["acor"] = {"archive_size": 10, "new_solutions": 5, "iterations": 4}
    d["obstacles"] = [{"name": "block", "polygon_m": [[12000, 3000], [15000, 3000], [15000, 6000],
                                                      [12000, 6000]]}]
    d["target"] = {"x_m": 7750, "y_m": 7750}
    return Scenario.model_validate(d)


@pytest.fixture(scope="module")
def acor_plan() -> MissionPlan:
    return plan_mission(small_scenario(), "acor", np.random.default_rng(3), seed=3)


def lawnmower_like(plan: MissionPlan) -> MissionPlan:
    """The same mission with no optimiser history (as a lawnmower plan has)."""
    segs = tuple(
        dataclasses.replace(s, best_J_per_iteration=(), J_per_iteration=(), iterations_used=0,
                            converged_iteration=0, n_evaluations=0)
        for s in plan.segments
    )
    return dataclasses.replace(plan, optimizer="lawnmower", segments=segs)


def assert_valid_png(path: Path) -> None:
    data = path.read_bytes()
    assert data[:8] == PNG_SIGNATURE, f"{path.name} is not a PNG"
    assert len(data) > 10_000, f"{path.name} is only {len(data)} bytes"
    img = mpimg.imread(path)  # decodes the whole image
    assert img.ndim == 3 and img.shape[0] > 200 and img.shape[1] > 200


def test_acor_plan_figures_are_all_written_as_valid_pngs(acor_plan: MissionPlan, tmp_path: Path) -> None:
    assert len(acor_plan.segments) == 2
    out = tmp_path / "figs" / "nested"  # missing folders are created
    written = write_plan_figures(acor_plan, out)
    assert [p.name for p in written] == ALL_FIGURES
    for p in written:
        assert p.parent == out
        assert_valid_png(p)
    # atomic writes leave no temporary files behind
    assert sorted(f.name for f in out.iterdir()) == sorted(ALL_FIGURES)


def test_plan_without_iterations_skips_optimizer_figures_and_writes_the_others(
    acor_plan: MissionPlan, tmp_path: Path
) -> None:
    written = write_plan_figures(lawnmower_like(acor_plan), tmp_path)
    assert [p.name for p in written] == ["paths.png", "formation.png", "mass.png"]
    for p in written:
        assert_valid_png(p)
    assert not (tmp_path / "cost_boxplot.png").exists()
    assert not (tmp_path / "convergence.png").exists()


def test_existing_figure_is_replaced_by_a_new_png(acor_plan: MissionPlan, tmp_path: Path) -> None:
    (tmp_path / "paths.png").write_bytes(b"old junk")
    write_plan_figures(lawnmower_like(acor_plan), tmp_path)
    assert_valid_png(tmp_path / "paths.png")


def test_plan_with_no_segments_still_draws_the_map_only(acor_plan: MissionPlan, tmp_path: Path) -> None:
    empty = dataclasses.replace(
        acor_plan, segments=(), detection=None, stop_reason="no feasible segment from t=0 s",
        trajectories={k: np.empty((0, 5)) for k in acor_plan.trajectories},
        remaining_mass=np.empty(0), final_belief=acor_plan.initial_belief,
    )
    written = write_plan_figures(empty, tmp_path)
    assert [p.name for p in written] == ["paths.png"]
    assert_valid_png(written[0])


def test_out_dir_that_is_a_file_is_rejected_naming_out_dir(acor_plan: MissionPlan, tmp_path: Path) -> None:
    f = tmp_path / "not_a_folder"
    f.write_text("x")
    with pytest.raises(ValueError, match="out_dir"):
        write_plan_figures(acor_plan, f)


def test_malformed_trajectory_is_rejected_naming_the_vehicle(acor_plan: MissionPlan, tmp_path: Path) -> None:
    trajs = {**acor_plan.trajectories, "follower_2": np.zeros((3, 2))}
    bad = dataclasses.replace(acor_plan, trajectories=trajs)
    with pytest.raises(ValueError, match="follower_2"):
        write_plan_figures(bad, tmp_path)
    assert list(tmp_path.iterdir()) == []
