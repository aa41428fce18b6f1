"""SlotKeeper (gcs.search.formation_keeping): behaviour on a simulated first-order airframe, fake clock."""

from __future__ import annotations

import math

import pytest

from gcs.search.formation_keeping import KeepingParams, SlotKeeper, along_track_error_m

P = KeepingParams(airspeed_min_m_s=13.0, airspeed_max_m_s=28.0)


def fly(keeper: SlotKeeper, e0_m: float, t_end_s: float, *, tau_s: float = 6.0, slot_speed_m_s: float = 22.0,
        wind_along_m_s: float = 0.0, dt_s: float = 0.1, known_wind: bool = False,
        speed_limits: tuple[float, float] = (13.0, 28.0), t0_s: float = 0.0) -> tuple[list[float], list, float]:
    """Follower on a first-order airspeed lag chasing a slot at constant ground speed; returns errors, outputs."""
    e = e0_m
    air = slot_speed_m_s - wind_along_m_s
    cmd = air
    errors, outs = [], []
    t = t0_s
    while t < t0_s + t_end_s:
        out = keeper.update(t, e, slot_speed_m_s, wind_along_m_s if known_wind else 0.0)
        outs.append(out)
        if out.send_airspeed_m_s is not None:
            cmd = out.send_airspeed_m_s
        air += (min(max(cmd, speed_limits[0]), speed_limits[1]) - air) * (1.0 - math.exp(-dt_s / tau_s))
        e += (slot_speed_m_s - (air + wind_along_m_s)) * dt_s
        errors.append(e)
        t += dt_s
    return errors, outs, cmd


def test_keeper_brings_a_lagging_follower_to_its_slot_with_little_overshoot() -> None:
    errors, _, _ = fly(SlotKeeper(P), 100.0, 300.0)  # ArduPlane's 6 s speed lag
    assert abs(errors[-1]) < 2.5
    assert min(errors) > -12.0  # nearly overdamped: at most 12 % of the initial error on the other side


def test_keeper_removes_a_steady_headwind_it_was_not_told_about() -> None:
    errors, _, cmd = fly(SlotKeeper(P), 0.0, 400.0, wind_along_m_s=-5.0)
    assert max(errors) < 45.0  # the step costs some metres (5 m/s for ~6 s of speed lag, and more) ...
    assert abs(errors[-1]) < 3.0  # ... and the integral takes them back
    assert cmd == pytest.approx(27.0, abs=0.6)  # 22 m/s over ground needs 27 m/s of airspeed


def test_keeper_with_known_wind_commands_airspeed_not_ground_speed() -> None:
    out = SlotKeeper(P).update(0.0, 0.0, 22.0, wind_along_m_s=4.0)
    assert out.send_airspeed_m_s == pytest.approx(18.0)


def test_keeper_commands_stay_inside_the_airspeed_limits_and_the_rate_limit() -> None:
    _, outs, _ = fly(SlotKeeper(P), 400.0, 60.0)
    cmds = [o.command_m_s for o in outs]
    assert max(cmds) <= P.airspeed_max_m_s and min(cmds) >= P.airspeed_min_m_s
    assert max(cmds) == P.airspeed_max_m_s
    steps = [abs(b - a) for a, b in zip(cmds, cmds[1:], strict=False)]
    assert max(steps) <= P.rate_limit_m_s2 * 0.1 + 1e-9


def test_keeper_does_not_wind_up_while_saturated() -> None:
    """Held at the limit for minutes (a slot out of reach), then released: no long overshoot."""
    k = SlotKeeper(P)
    for i in range(3000):  # 300 s with a large, constant error: pinned at airspeed_max
        k.update(i * 0.1, 500.0, 22.0)
    errors, _, _ = fly(k, 30.0, 120.0, t0_s=300.0)
    assert min(errors) > -15.0
    assert abs(errors[-1]) < 5.0


def test_keeper_sends_only_meaningful_changes() -> None:
    k = SlotKeeper(P)
    sent = [o.send_airspeed_m_s for o in (k.update(i * 0.1, 1.0 * math.sin(i), 22.0) for i in range(600))]
    n = sum(s is not None for s in sent)
    assert n <= 3  # metre-level noise around the slot: the first command, not one per report
    errors, outs, _ = fly(SlotKeeper(P), 80.0, 60.0)
    values = [o.send_airspeed_m_s for o in outs if o.send_airspeed_m_s is not None]
    assert all(abs(b - a) >= P.send_threshold_m_s - 1e-9 or b in (13.0, 28.0)
               for a, b in zip(values, values[1:], strict=False))
    assert len(values) < 60  # 600 reports in a minute of correction


def test_keeper_reports_unrecoverable_once_when_speed_cannot_close_the_gap() -> None:
    k = SlotKeeper(P)
    # a slot running away at 35 m/s ground: more than airspeed_max can follow
    errors, outs, _ = fly(k, 200.0, 60.0, slot_speed_m_s=35.0, speed_limits=(13.0, 28.0))
    started = [i for i, o in enumerate(outs) if o.unrecoverable_started]
    assert len(started) == 1
    assert outs[started[0]].error_m > P.unrecoverable_error_m
    assert 0.1 * started[0] >= P.unrecoverable_hold_s  # not before the hold time
    assert k.unrecoverable and k.unrecoverable_episodes == 1


def test_keeper_clears_unrecoverable_when_the_error_is_back_under_half_the_bound() -> None:
    k = SlotKeeper(P)
    fly(k, 200.0, 60.0, slot_speed_m_s=35.0)
    assert k.unrecoverable
    _, outs, _ = fly(k, 60.0, 5.0, t0_s=60.0)
    assert outs[0].unrecoverable_cleared and not k.unrecoverable


def test_keeper_does_not_call_a_recovering_error_unrecoverable() -> None:
    k = SlotKeeper(P)
    _, outs, _ = fly(k, 400.0, 200.0)  # large, but shrinking at the limit
    assert not any(o.unrecoverable_started for o in outs)


def test_keeper_refuses_time_going_back_and_non_finite_input() -> None:
    k = SlotKeeper(P)
    k.update(5.0, 0.0, 22.0)
    with pytest.raises(ValueError, match="now_s"):
        k.update(4.0, 0.0, 22.0)
    with pytest.raises(ValueError, match="error_m"):
        k.update(6.0, math.nan, 22.0)


def test_keeping_params_refuse_limits_in_the_wrong_order() -> None:
    with pytest.raises(ValueError, match="airspeed_min_m_s"):
        KeepingParams(airspeed_min_m_s=30.0, airspeed_max_m_s=20.0)


def test_along_track_error_is_positive_when_the_follower_lags() -> None:
    assert along_track_error_m(100.0, 98.0, 22.0) == pytest.approx(44.0)
    assert along_track_error_m(100.0, 101.0, 22.0) == pytest.approx(-22.0)
