"""SlotKeeper: the planned speed's steps reach the command at the feed-forward's own rate (issue 12)."""

from __future__ import annotations

import pytest

from gcs.search.formation_keeping import KeepingParams, SlotKeeper

P = KeepingParams(airspeed_min_m_s=28.5, airspeed_max_m_s=91.2)


def test_a_step_of_the_planned_speed_reaches_the_command_at_the_feed_forward_rate() -> None:
    k = SlotKeeper(P)
    k.update(0.0, 0.0, 30.0)
    cmds = [k.update(0.1 * i, 0.0, 60.0).command_m_s for i in range(1, 101)]
    steps = [b - a for a, b in zip([30.0, *cmds], cmds, strict=False)]
    assert max(steps) == pytest.approx(P.feed_forward_rate_limit_m_s2 * 0.1)  # 5 m/s2: 6 s for 30 m/s ...
    assert cmds[59] == pytest.approx(60.0)  # ... not the 15 s the feedback's 2 m/s2 would take
    assert P.feed_forward_rate_limit_m_s2 > P.rate_limit_m_s2


def test_the_feedback_stays_rate_limited_under_a_steady_feed_forward() -> None:
    k = SlotKeeper(P)
    k.update(0.0, 0.0, 57.0)
    cmds = [k.update(0.1 * i, 200.0, 57.0).command_m_s for i in range(1, 31)]  # a 200 m error appears at once
    steps = [b - a for a, b in zip([57.0, *cmds], cmds, strict=False)]
    assert max(steps) <= P.rate_limit_m_s2 * 0.1 + 1e-9
    assert cmds[-1] > 57.0 + 0.5 * P.rate_limit_m_s2 * 3.0
