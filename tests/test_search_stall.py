"""Stall detector, stall recovery, and what plan.json records about each segment's origin (issue 10)."""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from test_search_long_horizon import ring_scenario  # tests/ is on sys.path (rootdir-relative import mode)

import planner.search as search
from gcs.files.plan import read_plan, write_plan
from planner.optim.base import NoFeasibleSolution
from planner.scenario import Scenario, minimal_scenario_dict
from planner.search import plan_mission
from planner.stall import StallDetector


def test_stall_detector_fires_on_a_plateau_and_not_while_the_mass_drops() -> None:
    det = StallDetector(window_segments=3, min_drop_fraction=0.02)
    falling = [1.0, 0.9, 0.8, 0.7, 0.6, 0.5]
    assert not any(det.update(m) for m in falling)
    plateau = [0.499, 0.498, 0.497]  # 0.6 % of 0.5 over three segments
    assert [det.update(m) for m in plateau] == [False, False, True]
    assert det.update(0.40) is False  # a real drop ends the stall


@pytest.mark.parametrize(("window", "frac"), [(0, 0.02), (3, 1.0), (3, -0.1)])
def test_stall_detector_refuses_bad_settings(window: int, frac: float) -> None:
    with pytest.raises(ValueError, match="window_segments|min_drop_fraction"):
        StallDetector(window_segments=window, min_drop_fraction=frac)


def _ring_with_mean_tail(stall_window: int) -> Scenario:
    """The constructed stall: the former mean-distance tail circles over the ring's searched centre.

    The sweep hand-over is off: it would take over from the stalled planner before the detector fires.
    """
    s = ring_scenario(120.0, None, time_cap_s=3300.0, sweep_handover=False)
    pl = s.planning.model_copy(update={"stall_window_segments": stall_window})
    return s.model_copy(update={"planning": pl})


def test_a_stall_is_detected_and_the_next_segments_head_for_the_heaviest_unsearched_cluster() -> None:
    off = plan_mission(_ring_with_mean_tail(0), "acor", np.random.default_rng(1), seed=1)
    on = plan_mission(_ring_with_mean_tail(3), "acor", np.random.default_rng(1), seed=1)
    assert all(s.stall_recovery_goal_m is None for s in off.segments)
    rec = [s for s in on.segments if s.stall_recovery_goal_m is not None]
    assert rec, "the detector never fired on the constructed stall"
    first = rec[0]
    # it fired because the mass had not dropped by more than 2 % over the 3 segments before
    m_before = [s.remaining_mass_end for s in on.segments[first.index - 4:first.index]]
    assert m_before[0] - m_before[-1] <= 0.02 * m_before[0]
    # the goal lies on the unsearched ring, not in the searched middle (the IPP is at 12 km, 12 km)
    gx, gy = first.stall_recovery_goal_m
    assert math.hypot(gx - 12000.0, gy - 12000.0) > 5000.0
    # and the recovery segment ends nearer to it than it started
    lead = first.trajectories["leader"]
    d0 = math.hypot(lead[0, 1] - gx, lead[0, 2] - gy)
    d1 = math.hypot(lead[-1, 1] - gx, lead[-1, 2] - gy)
    assert d1 < d0 - 1000.0


def _small_scenario() -> Scenario:
    d: dict[str, Any] = minimal_scenario_dict()
    d["stop"] = {"mode": "segments", "segments": 2}
    d["acor"] = {"archive_size": 10, "new_solutions": 5, "iterations": 3}
    return Scenario.model_validate(d)


def _failing_minimize(fail_first: int, monkeypatch: pytest.MonkeyPatch) -> None:
    real = search.minimize
    calls = {"n": 0}

    def fake(problem: Any, algo: Any, stop: Any) -> Any:
        calls["n"] += 1
        if calls["n"] <= fail_first:
            raise NoFeasibleSolution("forced by the test")
        return real(problem, algo, stop)

    monkeypatch.setattr(search, "minimize", fake)


@pytest.mark.parametrize(("fail_first", "origin", "azimuth_tol_deg"),
                         [(0, "optimizer", 2.0), (1, "relaxed", 5.0), (2, "fan", 5.0)])
def test_the_relaxed_flag_appears_exactly_when_a_relaxation_was_used(
    fail_first: int, origin: str, azimuth_tol_deg: float, monkeypatch: pytest.MonkeyPatch
) -> None:
    _failing_minimize(fail_first, monkeypatch)
    plan = plan_mission(_small_scenario(), "acor", np.random.default_rng(1), seed=1)
    first, second = plan.segments
    assert first.origin == origin and first.tolerances is not None
    assert first.tolerances["azimuth_deg"] == pytest.approx(azimuth_tol_deg)
    assert second.origin == "optimizer" and second.tolerances is not None
    assert second.tolerances["azimuth_deg"] == pytest.approx(2.0)
    assert (first.tolerances["waypoint_min_m"] < second.tolerances["waypoint_min_m"]) == (fail_first > 0)


def test_plan_json_records_the_stop_reason_and_each_segments_origin(tmp_path: Path) -> None:
    plan = plan_mission(_small_scenario(), "acor", np.random.default_rng(1), seed=1)
    out = tmp_path / "plan.json"
    write_plan(plan, out)
    d = read_plan(out)
    assert d["stop_reason"] == "2 segments planned" == plan.stop_reason
    for seg in d["segments"]:
        assert seg["origin"] == "optimizer" and seg["backtrack"] is False
        assert seg["stall_recovery_goal_m"] is None
        assert set(seg["tolerances"]) == {"azimuth_deg", "distance_m", "waypoint_min_m"}
    assert json.loads(out.read_text())["segments"][0]["tolerances"]["azimuth_deg"] == pytest.approx(2.0)


def test_stall_detector_is_not_armed_during_a_transit_to_distant_mass() -> None:
    det = StallDetector(window_segments=3, min_drop_fraction=0.02)
    assert not any(det.update(m) for m in [1.0] * 8)  # nothing searched yet: flying to the mass
    assert not det.update(0.9)
    assert [det.update(m) for m in (0.9, 0.9, 0.9)] == [False, False, True]  # 3 segments without a drop
