"""The stall detector and the fixed patterns in the closed loop's planning (issue 10), without links.

The runner's ``_plan`` is driven with an in-process executor (the worker's
functions run in this process), so every assertion holds at any machine speed.
"""

from __future__ import annotations

import asyncio
import concurrent.futures
import json
import math
from collections.abc import Callable
from pathlib import Path
from typing import Any, cast

import numpy as np
import pytest
from test_search_long_horizon import ring_scenario  # tests/ is on sys.path (rootdir-relative import mode)

import gcs.search.runner as runner
from gcs.cli.main import main
from gcs.geo.local_frame import GeoOrigin, LocalFrame
from gcs.link.connection import MavLink
from gcs.search.runner import RunOptions, SearchRun, _worker_init, _worker_plan
from gcs.search.stall import PATTERNS, LoopStall, plan_pattern
from gcs.study.run_outputs import write_run_outputs
from planner.scenario import Scenario, minimal_scenario_dict
from planner.search import SegmentStep, initial_fleet_state


class _InlineExecutor(concurrent.futures.Executor):
    """Runs what is submitted at once, in this process (the worker's globals are this module's)."""

    def submit(self, fn: Callable[..., Any], /, *args: Any, **kwargs: Any) -> concurrent.futures.Future[Any]:
        fut: concurrent.futures.Future[Any] = concurrent.futures.Future()
        fut.set_result(fn(*args, **kwargs))
        return fut


def _search_run(sc: Scenario, optimizer: str = "acor") -> SearchRun:
    links = cast(list[MavLink], [object(), object(), object()])  # planning never touches a link
    return SearchRun(sc, links, LocalFrame(GeoOrigin(47.0, 8.0, 400.0)), RunOptions(optimizer=optimizer, seed=1))


def _plan_chain(run: SearchRun, max_segments: int, until: Callable[[SearchRun], bool]) -> list[SegmentStep]:
    """Plan segment after segment as the loop does, each from the previous one's end, until ``until``."""
    _worker_init(run.scenario.model_dump_json())
    pool = _InlineExecutor()

    async def go() -> list[SegmentStep]:
        loop = asyncio.get_running_loop()
        state, belief = initial_fleet_state(run.ctx, run.scenario), run.belief0
        steps: list[SegmentStep] = []
        for k in range(max_segments):
            step = await run._plan(loop, pool, state, belief, k)
            assert step is not None, f"segment {k}: no feasible segment"
            steps.append(step)
            state, belief = step.next_state, step.belief
            if until(run):
                break
        return steps

    try:
        return asyncio.run(go())
    finally:
        runner._WORKER.clear()


def _ring_with_mean_tail(stall_window: int) -> Scenario:
    """The constructed stall of tests/test_search_stall.py: the mean-distance tail circles over the ring's centre."""
    s = ring_scenario(120.0, None, time_cap_s=3300.0)
    return s.model_copy(update={"planning": s.planning.model_copy(update={"stall_window_segments": stall_window})})


def _stall_events(run: SearchRun) -> list[Any]:
    return [e for e in run.record.events if e.kind == "stall"]


def test_closed_loop_detects_a_constructed_stall_emits_a_stall_event_and_records_the_goal_per_segment(
    tmp_path: Path,
) -> None:
    run = _search_run(_ring_with_mean_tail(3))
    steps = _plan_chain(run, 60, lambda r: bool(_stall_events(r)) and len(r.record.segments) > _stall_events(r)[0]
                        .data["segment"] + 1)
    events = _stall_events(run)
    assert events, f"no stall event in {len(steps)} segments"
    ev = events[0]
    k = ev.data["segment"]
    goal = tuple(ev.data["goal_m"])
    segs = run.record.segments
    assert [s.index for s in segs] == list(range(len(segs)))
    # it fired because the predicted mass had not dropped by more than 2 % over the 3 segments before
    masses = [run.belief0.mass] + [s.remaining_mass_end for s in segs]
    assert masses[k - 3] - masses[k] <= 0.02 * masses[k - 3]
    assert all(s.stall_recovery_goal_m is None for s in segs[:k])
    assert segs[k].stall_recovery_goal_m == pytest.approx(goal)
    # the goal lies on the unsearched ring, not in the searched middle (the IPP is at 12 km, 12 km)
    assert math.hypot(goal[0] - 12000.0, goal[1] - 12000.0) > 5000.0
    lead = segs[k].trajectories["leader"]
    assert math.hypot(lead[-1, 1] - goal[0], lead[-1, 2] - goal[1]) < math.hypot(lead[0, 1] - goal[0],
                                                                                 lead[0, 2] - goal[1]) - 1000.0
    assert "stall detected" in ev.message and "planned" in [e.kind for e in run.record.events]
    # the run directory's segments/segment_K.json say why each segment is what it is
    write_run_outputs(run.record, tmp_path, figures=False)
    on_disk = json.loads((tmp_path / "segments" / f"segment_{k}.json").read_text())
    assert on_disk["stall_recovery_goal_m"] == pytest.approx(list(goal))
    assert on_disk["origin"] in ("optimizer", "relaxed", "fan")
    before = json.loads((tmp_path / "segments" / f"segment_{k - 1}.json").read_text())
    assert before["stall_recovery_goal_m"] is None and set(before["tolerances"]) >= {"azimuth_deg"}


def test_stall_detector_is_off_for_patterns_and_when_the_scenario_switches_it_off() -> None:
    assert _search_run(_ring_with_mean_tail(0))._stall is None
    for name in PATTERNS:
        assert _search_run(_ring_with_mean_tail(3), name)._stall is None
    on = _search_run(_ring_with_mean_tail(3))._stall
    assert isinstance(on, LoopStall) and on.window_segments == 3
    assert on.recovery.detector.history == [pytest.approx(on.recovery.detector.history[0])]  # the prior's mass


def test_loop_stall_fires_once_per_recovery_and_keeps_the_goal_until_reached() -> None:
    sc = _ring_with_mean_tail(1)
    stall = LoopStall.for_run(sc, "pso", arrive_m=500.0)
    assert stall is not None
    belief = _search_run(sc).belief0
    stall.start(1.0)
    stall.segment_done(0.5)  # a real drop: armed
    assert stall.next_goal(belief, (12000.0, 12000.0)) == (None, False)
    stall.segment_done(0.499)  # plateau over one segment
    goal, fired = stall.next_goal(belief, (12000.0, 12000.0))
    assert goal is not None and fired
    stall.segment_done(0.498)
    again, fired = stall.next_goal(belief, (12000.0, 12000.0))  # still far: same goal, not a new stall
    assert again == goal and not fired


def _small() -> Scenario:
    d: dict[str, Any] = minimal_scenario_dict()
    return Scenario.model_validate(d)


@pytest.mark.parametrize("name", PATTERNS)
def test_worker_flies_a_pattern_segment_by_segment_blind_and_chained(name: str) -> None:
    sc = _small()
    plan = plan_pattern(sc, name, 1)
    assert plan.detection is None  # blind: the hidden target never shapes the pattern
    _worker_init(sc.model_dump_json())
    try:
        state = initial_fleet_state(runner._WORKER["ctx"], sc)
        b = runner._WORKER["belief0"].values
        steps = []
        for k in range(len(plan.segments) + 1):
            step, _ = _worker_plan(state, b, name, 1, k, sc.stop.time_cap_s, goal_m=(1.0, 1.0))
            if step is None:
                break
            steps.append(step)
            state = step.next_state
    finally:
        runner._WORKER.clear()
    assert len(steps) == len(plan.segments) >= 2
    for a, s in zip(steps, plan.segments, strict=True):
        assert a.segment.origin == name and a.segment.stall_recovery_goal_m is None
        np.testing.assert_array_equal(a.segment.trajectories["leader"], s.trajectories["leader"])
    for a, b_ in zip(steps, steps[1:], strict=False):
        assert a.next_state.t_s == pytest.approx(b_.segment.t_start_s)
        np.testing.assert_allclose(a.next_state.leader[:2], b_.segment.trajectories["leader"][0, 1:3], atol=1e-6)


def test_plan_pattern_refuses_an_optimiser_that_is_no_pattern() -> None:
    with pytest.raises(ValueError, match="optimizer: expected one of lawnmower, expanding-square, sector"):
        plan_pattern(_small(), "acor")


def test_montecarlo_refuses_patterns_with_one_line(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    sc = tmp_path / "s.json"
    sc.write_text(json.dumps(minimal_scenario_dict()))
    rc = main(["montecarlo", str(sc), "--optimizers", "acor,sector", "--out", str(tmp_path / "mc")])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and len(err) == 1 and "--optimizers" in err[0] and "sector" in err[0]
    assert not (tmp_path / "mc").exists()


def test_fly_refuses_a_pattern_that_cannot_start_with_one_line_before_touching_a_vehicle(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch,
) -> None:
    import gcs.search.stall

    def cannot(scenario: Scenario, optimizer: str, seed: int | None = None) -> Any:
        raise ValueError(f"start: the {optimizer} pattern cannot even fly to its datum (1, 2) m")

    monkeypatch.setattr(gcs.search.stall, "plan_pattern", cannot)
    sc = tmp_path / "s.json"
    sc.write_text(json.dumps(minimal_scenario_dict()))
    run_dir = tmp_path / "run"
    rc = main(["fly", str(sc), "--vehicles", "udp:127.0.0.1:9,udp:127.0.0.1:19,udp:127.0.0.1:29",
               "--origin", "-35.36,149.16,584", "--optimizer", "sector", "--run-dir", str(run_dir)])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and len(err) == 1 and err[0].startswith("mts-gcs: error: --optimizer sector: start:")
    assert not run_dir.exists()
