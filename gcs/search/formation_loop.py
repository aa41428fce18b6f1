"""Formation keeping of the followers: reports in, airspeed commands (``DO_CHANGE_SPEED``) out. No I/O.

Two laws, called by :class:`gcs.search.controller.SearchController` on the vehicles' state
(plan progress, reports, ``VFR_HUD`` and ``WIND``); they return ``(follower, airspeed)`` pairs
the driver sends:

* ``slot`` (:class:`FormationLoop`, the default; on every follower report): the
  :class:`gcs.search.speed_schedule.SpeedSchedule` of the follower's planned speed fed forward
  and the PID of :class:`gcs.search.formation_keeping.SlotKeeper` on the along-track slot error
  beyond the one the schedule expects (issue 12's bounds met on the ArduPlane-dynamics stub and on
  ArduPlane SITL, calm and in wind: README).  The schedule is solved for the airframe's own speed
  lag (``RunOptions.speed_time_constant_s``: ArduPlane 6 s, the plain stub 1 s): solved for 6 s on
  the 1 s stub it led every speed step by seconds (formation error p95 5.1 % of d_LF against 1.7 %);
* ``lag`` (:class:`LagLaw`, the old law; every ``formation_period_s``):
  ``v_plan(tau_F) * (1 + K (tau_L - tau_F))`` clipped to the follower speed range, sent when it
  moved by 0.2 m/s.

Per follower, on each new position report (vehicle time of that follower):

* the slot's plan time is the leader's progress ``tau_L``, carried forward by
  the receive-time difference between the two latest reports (the leader's
  and the follower's reports are not simultaneous; at 22 m/s 0.1 s is 2 m);
* the along-track error is :func:`gcs.search.formation_keeping.along_track_error_m`;
* the wind along the track: with ArduPilot's ``WIND`` estimate, its component
  along the follower's *planned* heading ``speed_time_constant_s`` ahead (the
  speed needs that long to change, so the feed-forward anticipates the turn),
  plus a slow estimate of ``groundspeed - airspeed - wind_along_now`` from
  ``VFR_HUD`` (airspeed calibration: ArduPlane's airspeeds are equivalent,
  not true); with ``VFR_HUD`` only, ``groundspeed - airspeed``; else 0 (the
  integral then takes the wind out, more slowly).

Bounded: one keeper per follower, O(1) work per report, messages read only
through the link's listener (no queue that could grow).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from gcs.search.formation_keeping import KeepingParams, SlotKeeper, along_track_error_m
from gcs.search.records import VehicleState
from gcs.search.speed_schedule import SpeedSchedule, planned_airspeed_m_s

__all__ = ["FormationLoop", "LagLaw", "SlotInputs", "WindEstimate", "slot_inputs"]

SpeedCommands = list[tuple[str, float]]
Emit = Callable[..., None]

#: Older than this (vehicle seconds), a WIND or VFR_HUD value is not used.
STALE_S = 5.0
#: History kept per follower for the summary: one sample per this many vehicle seconds, at most MAX_HISTORY.
HISTORY_EVERY_S = 2.0
MAX_HISTORY = 4000


@dataclass
class WindEstimate:
    """What a follower last told about the air: ``WIND`` vector and ``VFR_HUD`` speeds (NaN: never)."""

    wind_east_m_s: float = math.nan
    wind_north_m_s: float = math.nan
    wind_at_s: float = -math.inf
    airspeed_m_s: float = math.nan
    groundspeed_m_s: float = math.nan
    hud_at_s: float = -math.inf
    bias_m_s: float = 0.0  # low-passed groundspeed - airspeed - wind_along(now)

    def on_message(self, msg: Any, now_s: float) -> None:
        t = msg.get_type()
        if t == "WIND":
            speed, direction = float(msg.speed), math.radians(float(msg.direction))
            if math.isfinite(speed) and math.isfinite(direction) and 0.0 <= speed < 100.0:
                self.wind_east_m_s = -speed * math.sin(direction)
                self.wind_north_m_s = -speed * math.cos(direction)
                self.wind_at_s = now_s
        elif t == "VFR_HUD":
            air, ground = float(msg.airspeed), float(msg.groundspeed)
            if math.isfinite(air) and math.isfinite(ground) and 0.0 <= air < 200.0 and 0.0 <= ground < 200.0:
                self.airspeed_m_s, self.groundspeed_m_s, self.hud_at_s = air, ground, now_s

    def along_m_s(self, now_s: float, course_now_rad: float, course_ahead_rad: float, dt_s: float) -> float:
        """Wind (tail > 0) to feed forward for the planned course ``course_ahead_rad``."""
        hud = now_s - self.hud_at_s <= STALE_S
        if now_s - self.wind_at_s <= STALE_S:
            w_now = self.wind_east_m_s * math.cos(course_now_rad) + self.wind_north_m_s * math.sin(course_now_rad)
            if hud and dt_s > 0.0:
                raw = self.groundspeed_m_s - self.airspeed_m_s - w_now
                self.bias_m_s += (raw - self.bias_m_s) * (1.0 - math.exp(-dt_s / 20.0))
            w_ahead = self.wind_east_m_s * math.cos(course_ahead_rad) + self.wind_north_m_s * math.sin(course_ahead_rad)
            return w_ahead + self.bias_m_s
        if hud:
            return self.groundspeed_m_s - self.airspeed_m_s
        return 0.0


@dataclass(frozen=True)
class SlotInputs:
    """What the keeper needs from the plan: slot error, speed feed-forward, planned course ahead."""

    error_m: float
    planned_speed_m_s: float
    course_ahead_rad: float


def slot_inputs(tau_slot_s: float, tau_follower_s: float, rows: Any, anticipate_s: float) -> SlotInputs:
    """From a follower's planned rows ``[t, x, y, heading, speed]`` (:class:`gcs.search.tracks.PlanProgress`).

    The planned speed profile steps at turn entries; the airframe needs about
    ``anticipate_s`` to follow, so the feed-forward (speed and wind course) is
    taken that far ahead: a first-order lag fed an advanced input tracks it.
    """
    t = rows[:, 0]
    speed_f = float(np.interp(tau_follower_s, t, rows[:, 4]))
    ahead = tau_slot_s + anticipate_s
    i = min(int(np.searchsorted(t, ahead)), rows.shape[0] - 1)  # nearest row: headings wrap, no interpolation
    return SlotInputs(along_track_error_m(tau_slot_s, tau_follower_s, speed_f), float(np.interp(ahead, t, rows[:, 4])),
                      float(rows[i, 3]))


class LagLaw:
    """The ``lag`` law: the follower's planned speed scaled by its plan lag behind the leader.

    With ``tau_L`` the leader's and ``tau_F`` the follower's progress (plan time of the nearest
    planned point), the follower is commanded ``v_plan(tau_F) + K * v_plan * (tau_L - tau_F)``,
    clipped to the follower speed range: a follower that lags speeds up.  Once per new report.
    """

    def __init__(self, speed_range_m_s: tuple[float, float], gain_1_s: float, resend_m_s: float = 0.2) -> None:
        self.lo, self.hi = float(speed_range_m_s[0]), float(speed_range_m_s[1])
        self.gain_1_s = gain_1_s
        self.resend_m_s = resend_m_s
        self._seen: dict[str, int] = {}

    def step(self, leader: VehicleState, followers: Sequence[VehicleState]) -> SpeedCommands:
        out: SpeedCommands = []
        tau_l = leader.progress.tau_s
        for v in followers:
            n = len(v.track.t_s)
            if n == self._seen.get(v.name, 0) or not v.link_up:
                continue
            self._seen[v.name] = n
            tau_f = v.progress.tau_s
            v_plan = v.progress.planned_speed(tau_f)
            cmd = float(np.clip(v_plan * (1.0 + self.gain_1_s * (tau_l - tau_f)), self.lo, self.hi))
            if abs(cmd - v.last_speed_cmd) < self.resend_m_s:
                continue
            v.last_speed_cmd = cmd
            v.speed_commands += 1
            out.append((v.name, cmd))
        return out

    def summary(self) -> dict[str, Any]:
        return {"law": "lag"}


class FormationLoop:
    """The ``slot`` law for the followers ``vehicles[1:]`` (see the module docstring).

    Parameters
    ----------
    vehicles : sequence of VehicleState
        Leader first.
    speed_range_m_s : (float, float)
        The followers' airspeed limits, unless ``params`` is given.
    vehicle_time_rate : callable
        Vehicle seconds per GCS second (the leader's and the follower's reports are not simultaneous).
    emit : callable
        ``emit(kind, message, vehicle, **data)`` for the ``formation`` events.
    params : KeepingParams, optional
    use_wind : bool
        Feed the along-track wind forward (``WIND``/``VFR_HUD``).  Off by
        default: measured on the stub in 5 m/s wind it made the distance error
        worse (virtual-time test: 16.5 % against 11.0 % p95; runner: 46 %
        against 18 % for the old law), a cause not found yet; the PID with its
        integral then takes the wind out alone.
    anticipate_s : float
        How far ahead along the plan the wind's component is taken (the
        airframe's speed lag: ArduPlane SITL ~6 s); without ``schedule``, also
        the feed-forward's speed.
    schedule : bool
        Feed forward the :class:`gcs.search.speed_schedule.SpeedSchedule` of
        the follower's planned airspeed (default) and let the PID act on the
        error beyond the one the schedule expects; ``False``: the planned
        speed ``anticipate_s`` ahead, rate-limited (the keeper before it).
    speed_time_constant_s : float
        The airframe's speed lag the schedule is solved for (ArduPlane SITL ~6 s).
    wind_m_s : (float, float)
        A wind (east, north) to take out of the schedule: its airspeed is then
        the planned ground velocity minus it.  The controller leaves it calm:
        on the stub, scenario II in 5 m/s from 250 deg, planned for that wind,
        feeding the scenario's wind forward made the slot error p95 65/71 m
        against 24/22 m without it (and 75/66 m with its sign flipped, so not
        a sign error); the integral takes the wind out.  Cause not found.
    """

    def __init__(self, vehicles: Sequence[VehicleState], speed_range_m_s: tuple[float, float],
                 vehicle_time_rate: Callable[[], float], emit: Emit, params: KeepingParams | None = None,
                 use_wind: bool = False, anticipate_s: float = 6.0, schedule: bool = True,
                 speed_time_constant_s: float = 6.0, wind_m_s: tuple[float, float] = (0.0, 0.0)) -> None:
        lo, hi = speed_range_m_s
        self.vehicles = list(vehicles)
        self.vehicle_time_rate = vehicle_time_rate
        self.emit = emit
        if params is None:
            params = KeepingParams(airspeed_min_m_s=lo, airspeed_max_m_s=hi,
                                   feed_forward_rate_limit_m_s2=50.0 if schedule else 5.0)
        self.params = params
        self.use_wind = use_wind
        self.anticipate_s = anticipate_s
        self.schedule = schedule
        self.wind_m_s = (float(wind_m_s[0]), float(wind_m_s[1]))
        followers = self.vehicles[1:]
        self.schedules = {v.name: SpeedSchedule(speed_time_constant_s, params.airspeed_min_m_s,
                                                params.airspeed_max_m_s) for v in followers}
        self.keepers = {v.name: SlotKeeper(self.params) for v in followers}
        self.air = {v.name: WindEstimate() for v in followers}
        self._seen = {v.name: 0 for v in followers}
        self._last_s = {v.name: math.nan for v in followers}
        self.max_abs_error_m = {v.name: 0.0 for v in followers}
        self.history: dict[str, list[tuple[float, float, float, float]]] = {v.name: [] for v in followers}

    def on_air(self, v: VehicleState, msg: Any) -> None:
        """A follower's ``WIND`` or ``VFR_HUD`` (stamped with its latest report's vehicle time)."""
        air = self.air.get(v.name)
        if air is not None and msg.get_type() in ("WIND", "VFR_HUD"):
            air.on_message(msg, v.track.t_s[-1] if v.track.t_s else 0.0)

    def summary(self) -> dict[str, Any]:
        """Per follower: commands sent, unrecoverable episodes, largest |slot error| (m)."""
        out: dict[str, dict[str, Any]] = {}
        for n, k in self.keepers.items():
            h = np.array(self.history[n]).reshape(-1, 4)
            out[n] = {"speed_commands": k.commands_sent, "unrecoverable_episodes": k.unrecoverable_episodes,
                      "max_abs_along_track_error_m": round(self.max_abs_error_m[n], 1),
                      "along_track_error_p95_m": (round(float(np.percentile(np.abs(h[:, 1]), 95)), 1)
                                                  if len(h) else None),
                      "history_t_s_error_m_airspeed_m_s_wind_m_s": [[round(x, 2) for x in r] for r in self.history[n]]}
        return {"law": "slot", "feed_forward": "schedule" if self.schedule else "anticipate", "followers": out}

    def step(self, leader: VehicleState, followers: Sequence[VehicleState]) -> SpeedCommands:
        """The followers' reports that came since the last step -> airspeed commands to send."""
        out: SpeedCommands = []
        if not leader.track.t_s or leader.progress.rows.shape[0] == 0:
            return out
        for v in followers:
            n = len(v.track.t_s)
            if n == self._seen[v.name] or not v.link_up:
                continue
            self._seen[v.name] = n
            if v.progress.rows.shape[0] == 0:
                continue
            cmd = self._follower(v, leader)
            if cmd is not None:
                out.append((v.name, cmd))
        return out

    def _follower(self, v: VehicleState, lead: VehicleState) -> float | None:
        tr, keeper = v.track, self.keepers[v.name]
        if v.last_speed_cmd == 0.0:  # a mission DO_CHANGE_SPEED replaced our command
            keeper.force_resend()
        now_s = tr.t_s[-1]
        last = self._last_s[v.name]
        if math.isfinite(last) and now_s < last:  # the follower rebooted: its clock restarted
            self.keepers[v.name] = keeper = SlotKeeper(self.params)
        dt = now_s - last if math.isfinite(last) and now_s >= last else 0.0
        self._last_s[v.name] = now_s
        ahead_s = min(max((tr.rx_s[-1] - lead.track.rx_s[-1]) * self.vehicle_time_rate(), 0.0), 1.0)
        tau_slot = lead.progress.tau_s + ahead_s
        inp = slot_inputs(tau_slot, v.progress.tau_s, v.progress.rows, self.anticipate_s)
        error = inp.error_m
        if self.schedule:
            rows, sched = v.progress.rows, self.schedules[v.name]
            if rows.shape[0] != sched.t.size:  # the plan grew: schedule its new rows (once per segment)
                sched.extend(rows[:, 0], planned_airspeed_m_s(rows[:, 4], rows[:, 3], *self.wind_m_s))
            wind = 0.0  # the schedule is an airspeed already
            out = keeper.update(now_s, error, sched.command_m_s(tau_slot), 0.0, sched.error_m(tau_slot))
        else:
            wind = (self.air[v.name].along_m_s(now_s, tr.heading_rad[-1], inp.course_ahead_rad, dt)
                    if self.use_wind else 0.0)
            out = keeper.update(now_s, error, inp.planned_speed_m_s, wind)
        self.max_abs_error_m[v.name] = max(self.max_abs_error_m[v.name], abs(error))
        hist = self.history[v.name]
        if len(hist) < MAX_HISTORY and (not hist or now_s - hist[-1][0] >= HISTORY_EVERY_S):
            hist.append((now_s, error, out.command_m_s, wind))
        if out.unrecoverable_started:
            self.emit("formation", f"{v.name}: {error:+.0f} m from its slot at the airspeed limit; speed "
                      "alone cannot bring it back", v.name, error_m=round(error, 1), unrecoverable=True)
        elif out.unrecoverable_cleared:
            self.emit("formation", f"{v.name}: back within {0.5 * self.params.unrecoverable_error_m:.0f} m "
                      "of its slot", v.name, error_m=round(error, 1), unrecoverable=False)
        if out.send_airspeed_m_s is None:
            return None
        v.last_speed_cmd = out.send_airspeed_m_s
        v.speed_commands += 1
        return out.send_airspeed_m_s
