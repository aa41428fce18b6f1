"""Every optimiser the planner has is selectable wherever an optimiser is chosen (issue 18).

One list, :data:`planner.optim.NAMES` (from the ``OptimizerName`` Literal), feeds ``mts-gcs plan``,
``montecarlo``, ``demo``, ``fly``, the closed-loop worker and the web panel's ``/plans`` and ``/run``:
a new optimiser (``acor+``) is then accepted everywhere at once, and a name no optimiser has is
refused everywhere.
"""

from __future__ import annotations

from typing import Any, get_args

import numpy as np
import pytest
from pydantic import ValidationError

import gcs.search.runner as runner
import web.planning
import web.records
from gcs.cli.main import RUN_OPTIMIZERS, build_parser
from gcs.search.runner import _worker_init, _worker_plan
from gcs.search.stall import PATTERNS
from gcs.study.montecarlo import OPTIMIZERS, run_montecarlo
from planner.optim import NAMES, OptimizerName
from planner.scenario import Scenario, minimal_scenario_dict
from planner.search import initial_fleet_state
from web.schemas import PlanCreate, RunCreate


def _tiny() -> Scenario:
    d: dict[str, Any] = minimal_scenario_dict()
    d["stop"] = {"mode": "segments", "segments": 1}
    d["acor"] = {"archive_size": 6, "new_solutions": 3, "iterations": 4}
    d["pso"] = {"swarm_size": 6, "iterations": 2}
    return Scenario.model_validate(d)


def test_every_surface_takes_its_optimiser_names_from_the_one_list() -> None:
    assert NAMES == get_args(OptimizerName) and "acor+" in NAMES
    assert RUN_OPTIMIZERS == (*NAMES, *PATTERNS)  # plan, demo and fly
    assert OPTIMIZERS == NAMES  # montecarlo
    assert web.records.RUN_OPTIMIZERS == (*NAMES, *PATTERNS)  # web /run: the optimisers and the baselines
    assert web.planning.OPTIMIZERS == (*NAMES, "lawnmower", "expanding-square", "sector")  # web /plans
    assert get_args(RunCreate.model_fields["optimizer"].annotation) == (*NAMES, *PATTERNS)
    assert get_args(PlanCreate.model_fields["optimizer"].annotation) == (*NAMES, *PATTERNS)


@pytest.mark.parametrize("command", ["plan x.json", "demo", "fly x.json --vehicles udp:1:1,udp:1:2,udp:1:3"])
def test_cli_commands_accept_acor_plus_and_refuse_an_unknown_optimiser(command: str) -> None:
    parser = build_parser()
    args = parser.parse_args([*command.split(), "--optimizer", "acor+"])
    assert args.optimizer == "acor+"
    with pytest.raises(SystemExit) as e:
        parser.parse_args([*command.split(), "--optimizer", "acor++"])
    assert e.value.code == 2


def test_web_run_and_plan_requests_accept_acor_plus_and_refuse_an_unknown_optimiser() -> None:
    assert RunCreate.model_validate({"scenario_id": "s", "optimizer": "acor+"}).optimizer == "acor+"
    assert PlanCreate.model_validate({"scenario_id": "s", "optimizer": "acor+"}).optimizer == "acor+"
    assert RunCreate.model_validate({"scenario_id": "s", "optimizer": "sector"}).optimizer == "sector"
    with pytest.raises(ValidationError):
        RunCreate.model_validate({"scenario_id": "s", "optimizer": "acor++"})
    with pytest.raises(ValidationError):
        PlanCreate.model_validate({"scenario_id": "s", "optimizer": "acor++"})


def test_montecarlo_plans_acor_plus_within_its_budget() -> None:
    sc = _tiny()
    res = run_montecarlo(sc, 1, ["acor", "acor+"], progress=False)
    plus = [r for r in res.runs if r.optimizer == "acor+"]
    assert len(plus) == 1 and plus[0].error is None
    budget = sc.acor.archive_size + sc.acor.new_solutions * sc.acor.iterations
    assert 0 < plus[0].n_evaluations <= budget * sc.stop.segments
    with pytest.raises(ValueError, match="optimizers"):
        run_montecarlo(sc, 1, ["acor++"], progress=False)


def test_closed_loop_worker_plans_an_acor_plus_segment_within_its_budget() -> None:
    sc = _tiny()
    _worker_init(sc.model_dump_json())
    try:
        state = initial_fleet_state(runner._WORKER["ctx"], sc)
        step, _ = _worker_plan(state, runner._WORKER["belief0"].values, "acor+", 1, 0, sc.stop.time_cap_s)
    finally:
        runner._WORKER.clear()
    assert step is not None
    budget = sc.acor.archive_size + sc.acor.new_solutions * sc.acor.iterations
    assert 0 < step.segment.n_evaluations <= budget
    assert np.isfinite(step.segment.J)
