"""Bad scenario input is refused with one message naming the field; the CLI exits 2 and writes nothing."""

from __future__ import annotations

import copy
import json
from pathlib import Path

import numpy as np
import pytest

from gcs.cli.main import main
from gcs.files.scenario import ScenarioError, load_scenario, parse_scenario
from planner.scenario import Scenario, minimal_scenario_dict

ROOT = Path(__file__).resolve().parents[1]


def _bad(mutate) -> dict:
    d = copy.deepcopy(minimal_scenario_dict())
    mutate(d)
    return d


CASES = [
    ("missing field", lambda d: d["uav"].pop("speed_m_s"), "uav.speed_m_s"),
    ("negative speed", lambda d: d["uav"].__setitem__("speed_m_s", -5), "uav.speed_m_s"),
    ("K < 2", lambda d: d.__setitem__("acor", {"archive_size": 1}), "acor.archive_size"),
    ("prior sums to 0", lambda d: d.__setitem__("prior", {"kind": "grid", "values": [[0.0] * 40] * 40}),
     "prior"),
    ("prior NaN", lambda d: d.__setitem__("prior", {"kind": "grid", "values": [[float("nan")] * 40] * 40}),
     "prior"),
    ("grid shape mismatch", lambda d: d.__setitem__("prior", {"kind": "grid", "values": [[1.0] * 39] * 40}),
     "prior.values"),
    ("start inside obstacle", lambda d: d.__setitem__(
        "obstacles", [{"name": "hill", "polygon_m": [[1500, 1500], [2500, 1500], [2500, 2500], [1500, 2500]]}]),
     "start"),
    ("azimuth breaks Eq. 17", lambda d: d.__setitem__("formation", {"azimuth_min_deg": 20}),
     "formation.azimuth_min_deg"),
]


@pytest.mark.parametrize("name,mutate,field", CASES, ids=[c[0] for c in CASES])
def test_bad_scenario_is_refused_with_message_naming_the_field(name, mutate, field) -> None:
    with pytest.raises(ScenarioError) as info:
        parse_scenario(_bad(mutate))
    assert field in str(info.value)


@pytest.mark.parametrize("name,mutate,field", CASES[:3] + CASES[-1:], ids=[c[0] for c in CASES[:3] + CASES[-1:]])
def test_cli_plan_exits_2_without_traceback_and_writes_no_file(tmp_path, capsys, name, mutate, field) -> None:
    sc = tmp_path / "bad.json"
    sc.write_text(json.dumps(_bad(mutate)))
    out = tmp_path / "plan.json"
    rc = main(["plan", str(sc), "--out", str(out), "--quiet"])
    err = capsys.readouterr().err
    assert rc == 2
    assert field in err and "Traceback" not in err
    assert not out.exists()


def test_invalid_json_is_reported_with_line(tmp_path) -> None:
    p = tmp_path / "x.json"
    p.write_text('{"name": "x",\n  "area": }')
    with pytest.raises(ScenarioError, match="line 2"):
        load_scenario(p)


def test_grid_prior_from_npy_file_is_loaded_relative_to_the_scenario(tmp_path) -> None:
    grid = np.ones((40, 40))
    np.save(tmp_path / "prior.npy", grid)
    d = minimal_scenario_dict()
    d["prior"] = {"kind": "grid", "path": "prior.npy"}
    (tmp_path / "s.json").write_text(json.dumps(d))
    s = load_scenario(tmp_path / "s.json")
    assert s.prior.values is not None and len(s.prior.values) == 40


def test_missing_npy_prior_names_prior_path(tmp_path) -> None:
    d = minimal_scenario_dict()
    d["prior"] = {"kind": "grid", "path": "nope.npy"}
    (tmp_path / "s.json").write_text(json.dumps(d))
    with pytest.raises(ScenarioError, match="prior.path"):
        load_scenario(tmp_path / "s.json")


@pytest.mark.parametrize("name", ["scenario-1", "scenario-2"])
def test_shipped_scenarios_match_the_paper_tables(name) -> None:
    s = load_scenario(ROOT / "scenarios" / f"{name}.json")
    assert (s.area.width_m, s.area.nx, s.uav.speed_m_s, s.uav.max_bank_deg) == (20000, 40, 57, 33)
    assert abs(s.uav.min_turn_radius_m - 500) < 15  # Eq. 21
    assert s.formation_distance_m == 2 * s.uav.sensor_radius_m
    if name == "scenario-1":
        assert (s.acor.archive_size, s.acor.new_solutions, s.acor.xi, s.acor.heuristic_percent,
                s.acor.iterations, s.stop.segments) == (50, 20, 0.1, 10, 30, 5)
        assert not s.obstacles
    else:
        assert (s.acor.archive_size, s.acor.new_solutions, s.acor.xi, s.acor.heuristic_percent,
                s.acor.iterations) == (80, 30, 0.2, 20, 40)
        assert s.stop.mode == "detection" and s.target is not None


def test_scenario_json_schema_in_repo_is_current() -> None:
    from gcs.files.plan import plan_json_schema
    from gcs.files.scenario import scenario_json_schema

    assert json.loads((ROOT / "schemas" / "scenario.schema.json").read_text()) == scenario_json_schema()
    assert json.loads((ROOT / "schemas" / "plan.schema.json").read_text()) == plan_json_schema()


def test_minimal_scenario_is_valid() -> None:
    assert Scenario.model_validate(minimal_scenario_dict()).name == "minimal"
