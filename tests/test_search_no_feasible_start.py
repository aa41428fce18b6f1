"""A start with no feasible first segment ends with one line and exit 2, no plan file (issue 10)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from gcs.cli.main import main
from planner.scenario import Scenario, minimal_scenario_dict
from planner.search import NoFeasibleStart, plan_mission


def _edge_start_dict() -> dict[str, object]:
    """The formation 100 m from the east edge, heading east: every candidate leaves the area."""
    d = minimal_scenario_dict()
    d["start"] = {"x_m": 19900, "y_m": 10000, "heading_deg": 0}
    d["acor"] = {"archive_size": 10, "new_solutions": 5, "iterations": 2}
    d["stop"] = {"mode": "segments", "segments": 2}
    return d


def test_plan_mission_raises_no_feasible_start_naming_the_start() -> None:
    with pytest.raises(NoFeasibleStart, match=r"^start: no feasible first segment from \(19900, 10000\)"):
        plan_mission(Scenario.model_validate(_edge_start_dict()), "acor", np.random.default_rng(1))


def test_cli_plan_with_no_feasible_first_segment_exits_2_with_one_line_and_no_file(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    scen = tmp_path / "edge.json"
    scen.write_text(json.dumps(_edge_start_dict()))
    out = tmp_path / "plan.json"
    rc = main(["plan", str(scen), "--out", str(out), "--quiet"])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2
    assert len(err) == 1 and err[0].startswith("mts-gcs: error: start: no feasible first segment")
    assert "Traceback" not in err[0]
    assert not out.exists()
