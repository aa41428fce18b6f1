"""IAMSAR baselines (expanding square, sector search) flown by the formation: curvature, area, pattern."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
from test_search_long_horizon import ring_scenario  # tests/ is on sys.path (rootdir-relative import mode)
from track_checks import max_curvature_1_m

from gcs.cli.main import main
from gcs.files.plan import read_plan
from gcs.files.scenario import load_scenario
from planner.baselines import datum_m, plan_baseline
from planner.problem import MissionContext
from planner.scenario import Scenario
from planner.search import VEHICLES, MissionPlan

ROOT = Path(__file__).resolve().parents[1]


def _no_target(s: Scenario, cap_s: float = 20000.0) -> Scenario:
    return s.model_copy(update={"target": None, "stop": s.stop.model_copy(update={"mode": "segments",
                                                                                   "time_cap_s": cap_s})})


@pytest.fixture(scope="module")
def plans() -> dict[tuple[str, str], MissionPlan]:
    ring = _no_target(ring_scenario(0.0, 5000.0))
    sc2 = load_scenario(ROOT / "scenarios/scenario-2.json")
    return {(sname, b): plan_baseline(s, b) for sname, s in (("ring", ring), ("scenario-2", sc2))
            for b in ("expanding-square", "sector")}


@pytest.mark.parametrize("key", [("ring", "expanding-square"), ("ring", "sector"),
                                 ("scenario-2", "expanding-square"), ("scenario-2", "sector")])
def test_baseline_keeps_every_vehicle_inside_the_area_clear_of_obstacles_with_curvature_at_most_one_over_rmin(
    plans: dict[tuple[str, str], MissionPlan], key: tuple[str, str]
) -> None:
    plan = plans[key]
    assert plan.optimizer == key[1] and plan.segments
    ctx = MissionContext.from_scenario(plan.scenario)
    rmin = plan.scenario.uav.min_turn_radius_m
    for name in VEHICLES:
        tr = plan.trajectories[name]
        assert max_curvature_1_m(tr) <= (1.0 / rmin) * 1.01, name
        assert not ctx.obstacles.outside_area(tr[:, 1:3]).any(), name
        assert not ctx.obstacles.in_grown_exact(tr[:, 1:3]).any(), name
    assert all(s.origin == key[1] for s in plan.segments)


def test_expanding_square_sweeps_the_datums_surroundings(
    plans: dict[tuple[str, str], MissionPlan]
) -> None:
    plan = plans[("ring", "expanding-square")]
    assert plan.stop_reason.startswith("expanding-square pattern flown")
    b0, b1 = plan.initial_belief, plan.final_belief
    gx, gy = b0.sample_xy()
    dx, dy = datum_m(plan.scenario)
    near = np.hypot(gx - dx, gy - dy) <= 6000.0
    # within 6 km of the datum at most 5 % of the mass is left (seams at the corners and the first loops)
    assert float(b1.values[near].sum()) <= 0.05 * float(b0.values[near].sum())


def test_sector_search_passes_through_the_datum_once_per_triangle(
    plans: dict[tuple[str, str], MissionPlan]
) -> None:
    plan = plans[("ring", "sector")]
    lead = plan.trajectories["leader"]
    dx, dy = datum_m(plan.scenario)
    near = np.hypot(lead[:, 1] - dx, lead[:, 2] - dy) <= plan.scenario.uav.sensor_radius_m
    passes = int(np.count_nonzero(np.diff(near.astype(int)) == 1)) + int(near[0])
    assert passes >= 6  # 2 patterns x 3 triangles (the start is at the datum)
    # the vertices lie on a circle of the 75 % mass radius around the datum
    far = np.hypot(lead[:, 1] - dx, lead[:, 2] - dy).max()
    assert 4000.0 < far < 8000.0


def test_cli_plans_a_baseline_into_the_same_plan_json(tmp_path: Path) -> None:
    out = tmp_path / "plan.json"
    rc = main(["plan", str(ROOT / "scenarios/scenario-2.json"), "--optimizer", "sector", "--out", str(out),
               "--quiet"])
    assert rc == 0
    d = read_plan(out)
    assert d["optimizer"] == "sector" and d["stop_reason"] == "target detected"
    assert json.loads(out.read_text())["detection"]["t_s"] == pytest.approx(220.0, abs=30.0)
    assert math.isfinite(d["duration_s"])


def test_the_datum_of_a_uniform_prior_is_the_area_centre_not_a_corner() -> None:
    d = ring_scenario(0.0, 5000.0).model_dump()
    uniform = Scenario.model_validate({**d, "prior": {"kind": "grid", "values": [[1.0] * 48] * 48}})
    assert datum_m(uniform) == pytest.approx((12000.0, 12000.0))
