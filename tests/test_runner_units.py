"""Runner pieces without links: mission appending, progress after gaps, look-ahead sizing."""

from __future__ import annotations

from pathlib import Path
from typing import Any, cast

import numpy as np

from gcs.files.scenario import load_scenario
from gcs.geo.local_frame import GeoOrigin, LocalFrame
from gcs.link.connection import MavLink
from gcs.mission.mav_codes import MAV_CMD_NAV_LOITER_UNLIM, MAV_CMD_NAV_WAYPOINT
from gcs.search.runner import PlanProgress, RunOptions, SearchRun
from planner.search import plan_mission

ROOT = Path(__file__).resolve().parents[1]


def _run(options: RunOptions | None = None) -> SearchRun:
    sc = load_scenario(ROOT / "scenarios" / "scenario-2.json")
    links = cast(list[MavLink], [object(), object(), object()])  # appending never touches a link
    return SearchRun(sc, links, LocalFrame(GeoOrigin(47.0, 8.0, 400.0)), options)


def test_appended_segment_puts_its_first_waypoint_at_the_old_final_loiters_seq_for_every_vehicle() -> None:
    run = _run()
    plan = plan_mission(run.scenario, "acor", np.random.default_rng(1), seed=1)
    run._append_segment(plan.segments[0])
    first = {v.name: list(v.mission) for v in run.vehicles}
    run._append_segment(plan.segments[1])
    for v in run.vehicles:
        old = first[v.name]
        loiter_seq = len(old) - 1
        assert old[-1].command == MAV_CMD_NAV_LOITER_UNLIM
        item = v.mission[loiter_seq]
        # a vehicle holding at the old loiter keeps its index and finds a NAV item there: the new segment's
        # first waypoint (never a duplicate of the previous one: a zero-length leg cannot be passed)
        assert item.command == MAV_CMD_NAV_WAYPOINT
        prev_nav = [it for it in old[:loiter_seq] if it.command == MAV_CMD_NAV_WAYPOINT][-1]
        assert (prev_nav.x, prev_nav.y) != (item.x, item.y)
        navs = [it for it in v.mission[1:] if it.command == MAV_CMD_NAV_WAYPOINT]  # home (seq 0) is not flown
        assert all((a.x, a.y) != (b.x, b.y) for a, b in zip(navs, navs[1:], strict=False))
        assert v.mission[:loiter_seq] == old[:loiter_seq]
        assert [it.seq for it in v.mission] == list(range(len(v.mission)))
        assert v.mission[-1].command == MAV_CMD_NAV_LOITER_UNLIM
        assert v.segment_first_seq[1] == loiter_seq


def test_a_one_step_segment_cut_at_the_time_cap_appends_no_waypoint_and_keeps_the_loiter_last() -> None:
    from dataclasses import replace

    run = _run()
    plan = plan_mission(run.scenario, "acor", np.random.default_rng(1), seed=1)
    run._append_segment(plan.segments[0])
    before = {v.name: list(v.mission) for v in run.vehicles}
    seg = plan.segments[1]
    short = replace(seg, trajectories={k: t[:2] for k, t in seg.trajectories.items()})  # one time step
    run._append_segment(short)  # crashed with "samples: expected at least 2 rows, got 1"
    for v in run.vehicles:
        old = before[v.name]
        assert len(v.mission) == len(old)
        assert v.mission[:-1] == old[:-1]
        assert v.mission[-1].command == MAV_CMD_NAV_LOITER_UNLIM
        assert v.segment_first_seq[1] == len(old) - 1


def test_final_loiter_circles_at_the_aircrafts_minimum_turn_radius_unless_set() -> None:
    run = _run()
    plan = plan_mission(run.scenario, "acor", np.random.default_rng(1), seed=1)
    run._append_segment(plan.segments[0])
    rmin = run.scenario.uav.min_turn_radius_m
    assert all(v.mission[-1].param3 == rmin for v in run.vehicles)
    opts = RunOptions()
    custom = _run(RunOptions(mission=type(opts.mission)(speed_tolerance_m_s=2.0, loiter_radius_m=-700.0)))
    custom._append_segment(plan.segments[0])
    assert all(v.mission[-1].param3 == -700.0 for v in custom.vehicles)


def test_final_loiter_moves_ahead_out_of_the_corridor_to_a_clear_circle() -> None:
    run = _run()
    ctx = run.ctx
    end = np.array([0.0, 10000.0, 10000.0, 0.0, 57.0])  # in the corridor, heading east
    hx, hy = run._hold_point(run.vehicles[0], end, 3)
    assert hx > 11000 and hy == 10000.0
    r = run.scenario.uav.min_turn_radius_m
    circle = np.array([[hx + r * np.cos(a), hy + r * np.sin(a)] for a in np.linspace(0, 2 * np.pi, 72)])
    assert not ctx.obstacles.in_grown_exact(circle).any()
    open_ground = np.array([0.0, 5000.0, 10000.0, 0.0, 57.0])
    assert run._hold_point(run.vehicles[0], open_ground, 0) == (5000.0, 10000.0)


def test_plan_progress_finds_its_place_again_after_a_long_report_gap() -> None:
    t = np.arange(0.0, 1001.0)
    rows = np.column_stack([t, 57.0 * t, np.zeros_like(t), np.zeros_like(t), np.full_like(t, 57.0)])
    p = PlanProgress()
    p.extend(rows)
    p.update(0.0, 5.0, t_s=0.0)
    p.update(57.0 * 10, 5.0, t_s=10.0)
    assert abs(p.tau_s - 10.0) < 0.1
    p.update(57.0 * 210, 5.0, t_s=210.0)  # 200 s without a report (a lost link)
    assert abs(p.tau_s - 210.0) < 0.1
    q = PlanProgress()
    q.extend(rows)
    q.update(0.0, 5.0)
    q.update(57.0 * 210, 5.0)  # without times the window stays 40 rows: it cannot catch up at once
    assert q.tau_s < 45.0


def test_lookahead_grows_with_the_plan_and_upload_time_in_vehicle_seconds() -> None:
    run = _run(RunOptions(lookahead_s=300.0, lookahead_cycles=3.0))
    assert run.lookahead_s() == 300.0
    clock = cast(Any, run._clock)
    for k in range(20):  # vehicles report 60 vehicle-seconds per wall second
        clock.append((100.0 + 0.1 * k, 6.0 * k))
    assert abs(run.vehicle_time_rate() - 60.0) < 1e-9
    run._cycle_wall_s.extend([0.4, 2.5, 1.0])
    assert abs(run.lookahead_s() - 3.0 * 2.5 * 60.0) < 1e-6
