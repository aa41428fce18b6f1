"""PlanProgress after a gap in a vehicle's reports, on a back-and-forth lane plan (issue 12 load fault)."""

from __future__ import annotations

import math

import numpy as np

from gcs.search.tracks import PlanProgress

SPEED_M_S = 22.0
LANE_M = 2000.0
SPACING_M = 200.0  # lanes 200 m apart, joined by half circles of radius 100 m


def _lane_plan(lanes: int = 4, dt_s: float = 1.0) -> np.ndarray:
    """Rows ``[t, x, y, heading, speed]`` of a plan running lanes back and forth along x."""
    r = SPACING_M / 2.0
    total = lanes * LANE_M + (lanes - 1) * math.pi * r
    s = np.arange(0.0, total, SPEED_M_S * dt_s)
    rows = []
    per = LANE_M + math.pi * r
    for sk in s:
        k, u = int(sk // per), sk % per
        east = k % 2 == 0
        if u <= LANE_M:
            x = u if east else LANE_M - u
            y, h = k * SPACING_M, (0.0 if east else math.pi)
        else:
            a = (u - LANE_M) / r  # angle turned
            cx, cy = (LANE_M if east else 0.0), k * SPACING_M + r
            if east:
                x, y, h = cx + r * math.sin(a), cy - r * math.cos(a), a
            else:
                x, y, h = cx - r * math.sin(a), cy - r * math.cos(a), math.pi - a
        rows.append([sk / SPEED_M_S, x, y, h, SPEED_M_S])
    return np.array(rows)


def _at(rows: np.ndarray, tau_s: float) -> tuple[float, float]:
    return float(np.interp(tau_s, rows[:, 0], rows[:, 1])), float(np.interp(tau_s, rows[:, 0], rows[:, 2]))


def _streamed(rows: np.ndarray, until_s: float, **kw: float) -> tuple[PlanProgress, float]:
    """A PlanProgress on ``rows`` fed a normal 5 Hz stream on the plan from 0 up to ``until_s``; the last report's time."""
    p = PlanProgress(**kw)
    p.extend(rows)
    t_s = 0.0
    for t_s in np.arange(0.0, until_s, 0.2):
        p.update(*_at(rows, t_s), t_s=t_s)
    return p, float(t_s)


def test_reacquires_its_own_lane_after_a_30_s_gap_near_a_parallel_lane() -> None:
    rows = _lane_plan()
    p, t_s = _streamed(rows, 60.1, max_ground_speed_m_s=30.0)  # a normal stream on the first lane
    assert abs(p.tau_s - t_s) < 0.05
    # 30 s with no report; the follower then reports 110 m off its lane, towards the next lane
    # back (nearer to that lane's point, 90 m, than to its own, 110 m): it is still on its lane
    after_s = t_s + 30.0
    x, y = _at(rows, after_s)
    assert y == 0.0 and x < LANE_M
    p.update(x, y + 110.0, t_s=after_s)
    assert p.reacquisitions == 1
    assert abs(p.tau_s - after_s) < 1.0, p.tau_s
    # a plain nearest-point search over the old gap window (2x the elapsed plan time) snaps
    # to the parallel lane: its point abeam, (2 * 20 + 314) m / 22 m/s = 16 s further along the plan
    q, _ = _streamed(rows, 60.1, max_ground_speed_m_s=30.0, gap_s=math.inf)
    q.update(x, y + 110.0, back=3, ahead=65, t_s=after_s)
    assert q.tau_s - after_s > 14.0


def test_reacquires_after_the_gap_when_the_vehicle_is_already_on_the_next_lane() -> None:
    rows = _lane_plan()
    p, last_s = _streamed(rows, 80.0, max_ground_speed_m_s=30.0)
    after_s = last_s + 30.0  # through the turn: on the lane back, 90 m off it towards the first one
    x, y = _at(rows, after_s)
    assert y == SPACING_M
    p.update(x, y - 90.0, t_s=after_s)
    assert abs(p.tau_s - after_s) < 1.0, p.tau_s


def test_follows_a_normal_stream_through_the_turns_exactly_as_before() -> None:
    rows = _lane_plan()
    rng = np.random.default_rng(3)
    new, old = PlanProgress(max_ground_speed_m_s=30.0), PlanProgress()  # old: no vehicle time, 40 rows
    new.extend(rows)
    old.extend(rows)
    for t_s in np.arange(0.0, float(rows[-1, 0]) - 1.0, 0.2):
        x, y = _at(rows, t_s)
        x, y = x + float(rng.normal(0.0, 5.0)), y + float(rng.normal(0.0, 5.0))
        new.update(x, y, t_s=t_s)
        old.update(x, y)
        assert new.tau_s == old.tau_s and new.index == old.index
        assert abs(new.tau_s - t_s) < 1.0
    assert new.reacquisitions == 0


def test_never_looks_further_than_the_vehicle_can_have_flown() -> None:
    rows = _lane_plan()
    p = PlanProgress(max_ground_speed_m_s=25.0, reach_margin_m=50.0)
    p.extend(rows)
    p.update(0.0, 0.0, t_s=0.0)
    far_x, far_y = _at(rows, 200.0)  # a report right on a point 200 plan-s (4400 m) along, 10 s later
    p.update(far_x, far_y, t_s=10.0)
    assert p.tau_s <= (25.0 * 10.0 + 50.0) / SPEED_M_S + 1.0


def test_after_a_gap_a_vehicle_behind_its_schedule_keeps_its_own_place_on_the_lane() -> None:
    rows = _lane_plan()
    p, _ = _streamed(rows, 20.1, max_ground_speed_m_s=30.0)
    # 8 s without a report, and the vehicle flew slowly (6 s of plan behind its schedule): the
    # schedule does not pull its place forward
    x, y = _at(rows, 22.3)
    p.update(x, y + 15.0, t_s=28.0)
    assert p.reacquisitions == 1
    assert abs(p.tau_s - 22.3) < 0.01


def test_a_normal_stream_drifting_towards_the_next_lane_does_not_jump_to_it() -> None:
    rows = _lane_plan()
    p, q = PlanProgress(max_ground_speed_m_s=38.0), PlanProgress()
    p.extend(rows)
    q.extend(rows)
    for t_s in np.arange(0.0, 88.0, 0.15):  # 0.15 s apart; drifts 110 m off towards the lane back
        x, y = _at(rows, t_s)
        off = float(np.clip((t_s - 60.0) / 20.0, 0.0, 1.0)) * 110.0
        p.update(x, y + off, t_s=t_s)
        q.update(x, y + off)  # without vehicle time: the 40-row window of before
        assert abs(p.tau_s - t_s) < 1.0, (t_s, p.tau_s)
    # the window of before reached the lane back, 90 m from the report against 110 m
    assert q.tau_s - 87.9 > 10.0


def test_first_report_after_the_plan_arrives_is_placed_on_the_plan_without_a_reach_cut() -> None:
    # reports that came before the vehicle had plan rows leave no previous report to measure a
    # reach from: the first one with rows searches the normal window, as without a vehicle time
    rows = _lane_plan()
    p = PlanProgress(max_ground_speed_m_s=30.0)
    p.update(*_at(rows, 0.0), t_s=100.0)  # no rows yet: nothing happens
    p.extend(rows)
    p.update(*_at(rows, 30.0), t_s=130.0)
    assert abs(p.tau_s - 30.0) < 0.05, p.tau_s
    # and from then on the reach cut holds: an impossible jump 1500 m ahead in 1 s is not taken
    p.update(*_at(rows, 30.0 + 1500.0 / SPEED_M_S), t_s=131.0)
    assert p.tau_s < 30.0 + (30.0 * 1.0 + 100.0) / SPEED_M_S + 1.0, p.tau_s
