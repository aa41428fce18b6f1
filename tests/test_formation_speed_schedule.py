"""The airspeed schedule shares out the distance a lagged airframe must lose at a planned speed step (issue 12)."""

from __future__ import annotations

import numpy as np
import pytest

from gcs.search.formation_keeping import KeepingParams, SlotKeeper
from gcs.search.speed_schedule import SpeedSchedule, airspeed_schedule, planned_airspeed_m_s

TAU_S, LO, HI = 6.0, 28.5, 91.2


def _fly(u: np.ndarray, t: np.ndarray, v0: float, h: float = 0.01) -> np.ndarray:
    """Distance flown at each row by a first-order lag fed ``u`` (held per row)."""
    y, s, out = v0, 0.0, [0.0]
    for k in range(len(t) - 1):
        for _ in range(round((t[k + 1] - t[k]) / h)):
            y += (u[k] - y) * (1.0 - np.exp(-h / TAU_S))
            s += y * h
        out.append(s)
    return np.array(out)


def _plan_distance(t: np.ndarray, v: np.ndarray) -> np.ndarray:
    return np.concatenate([[0.0], np.cumsum(0.5 * (v[1:] + v[:-1]) * np.diff(t))])


def test_schedule_starts_before_a_step_stays_in_the_limits_and_halves_the_peak_error() -> None:
    t = np.arange(120.0)
    v = np.clip(57.0 + 8.0 * (t - 60.0), 57.0, 85.0)  # the planner's 8 m/s2 ramp at a turn entry
    u, e, _ = airspeed_schedule(t, v, TAU_S, LO, HI)
    assert u.min() >= LO and u.max() <= HI
    assert u[55] > 60.0  # speeds up before the plan does
    flown = _plan_distance(t, v) - _fly(u, t, 57.0)
    assert np.abs(flown - e).max() < 3.0  # the expected error is what the model flies
    ahead = np.interp(t + TAU_S, t, v)  # the former feed-forward: the plan 6 s ahead
    naive = _plan_distance(t, v) - _fly(ahead, t, 57.0)
    assert np.abs(flown).max() < 0.6 * np.abs(naive).max(), (np.abs(flown).max(), np.abs(naive).max())


def test_schedule_grown_segment_by_segment_matches_one_solve_away_from_the_plan_end() -> None:
    t = np.arange(360.0)
    v = np.where((t // 60) % 2 == 1, 85.0, 57.0)
    whole = airspeed_schedule(t, v, TAU_S, LO, HI)[0]
    s = SpeedSchedule(TAU_S, LO, HI)
    for n in (120, 240, 360):
        s.extend(t[:n], v[:n])
    got = np.array([s.command_m_s(x) for x in t[:300]])
    assert np.abs(got - whole[:300]).max() < 1.0


def test_feedback_acts_only_on_the_error_beyond_the_expected_one() -> None:
    p = KeepingParams(LO, HI, ki_1_s2=0.0, feed_forward_rate_limit_m_s2=50.0)
    k = SlotKeeper(p)
    for i in range(50):
        out = k.update(0.1 * i, error_m=30.0, planned_speed_m_s=60.0, reference_error_m=30.0)
    assert out.command_m_s == pytest.approx(60.0)
    k2 = SlotKeeper(p)
    for i in range(50):
        out2 = k2.update(0.1 * i, error_m=30.0, planned_speed_m_s=60.0)
    assert out2.command_m_s > 62.0  # behind by 30 m with nothing expected: speeds up


def test_planned_airspeed_is_the_ground_velocity_minus_the_wind() -> None:
    v = planned_airspeed_m_s(np.array([57.0, 57.0]), np.array([0.0, np.pi]), 5.0, 0.0)
    assert v.tolist() == pytest.approx([52.0, 62.0])
