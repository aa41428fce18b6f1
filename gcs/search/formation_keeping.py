"""Formation keeping: a follower's commanded airspeed from its along-track error to its slot.

Why a controller of its own
---------------------------
The planner places each follower on a slot that moves with the leader; its
lateral path is flown by the autopilot (L1), so what the GCS must close is the
*timing*: how far ahead of or behind its slot the follower is along its own
planned track.  On a real airframe the speed answers a ``DO_CHANGE_SPEED``
through TECS over several seconds, the airspeed is bounded by
``AIRSPEED_MIN/MAX`` and what the plan gives is a *ground* speed, so a
proportional speed-up on the plan lag alone overshoots, winds up against the
limits and ignores the wind.

The law (one :class:`SlotKeeper` per follower, sans-IO: fed ``now`` and the
measured error, returns what to send)::

    e      = along-track distance from the follower to its slot (m, > 0: behind)
    e_dot  = low-passed rate of e (m/s)
    v_air  = v_plan_ground - w_along            # feed-forward, airspeed
           + kp e + kd e_dot + ki integral(e)   # PID on the slot error
    v_air  clipped to [airspeed_min, airspeed_max]; the PID part rate-limited to
           rate_limit_m_s2, the feed-forward to feed_forward_rate_limit_m_s2

Why the feed-forward has its own, faster rate limit: the planned speed profile
steps by 20-30 m/s at turn entries (57 m/s cruise, scenario II) and the
airframe's own lag (TECS, 6 s) already smooths a step.  Limiting the whole
command to 2 m/s2 on top of that lag (the first tuning) made the follower miss
every step: on the ArduPlane-dynamics stub, scenario II, 20 segments in
simulated time, distance error p95 38 % of d_LF and slot error p95 384/487 m.
Feedback at 2 m/s2 (its derivative sees the report noise) and feed-forward at
5 m/s2: 7.3 %, 96/65 m (README).  On ArduPlane SITL (scenarios/arduplane.json,
calm, one run each, same hour) the change is neutral: distance p95 7.2/10.9 %,
slot 50/61 m, against 7.6/10.9 %, 51/57 m for the first tuning.

With :class:`gcs.search.speed_schedule.SpeedSchedule` (the ``slot`` law's default) the
feed-forward is the solved airspeed schedule instead of the planned speed ahead, and
``reference_error_m`` (the error the schedule itself leaves, on purpose) is taken out of the
error the PID sees: on the stub in simulated time the slot error p95 fell from 67/60 m to 29/28 m
calm (with the plan-progress fix), figures in README.

The integral only integrates while the command is not saturated in the
direction of the error (conditional integration: no wind-up against the
limits) and is itself bounded to what the limits can use.  A command is sent
(``MAV_CMD_DO_CHANGE_SPEED``, speed type 0 = airspeed) only when it differs
from the last one sent by ``send_threshold_m_s`` (or when it reaches a limit),
so the link carries a few commands a minute, not one per report.

If the command sits at a limit in the error-reducing direction, the error is
larger than ``unrecoverable_error_m`` and is not shrinking for
``unrecoverable_hold_s``, speed alone cannot bring the follower back: the
keeper raises :attr:`KeeperOutput.unrecoverable_started` once (the runner turns
it into an event and a summary field) and clears it when the error is back
under half that bound.

Tuning (the error dynamics with a first-order speed lag ``tau``)::

    tau e'' + (1 + kd) e' + kp e = 0

with ``tau`` = 6 s (ArduPlane SITL's TECS, see :mod:`sitl_stub.dynamics`),
``kp`` = 0.1 1/s and ``kd`` = 1.0 the poles are about -0.07 and -0.26 1/s
(damping ~1); ``ki`` is small and only removes a steady offset (an unmodelled
wind, a biased airspeed sensor): a 5 m/s head-wind step the keeper was not
told about costs ~41 m of slot error (tests), hence the wind feed-forward in
:mod:`gcs.search.formation_loop`.  Tuned on the stub with ArduPlane-like dynamics in
closed loop (``benchmarks/formation_keeping.py``): higher gains (0.2, 1.5)
chase the plan-progress noise in turns and flew a little worse (slot error
p95 45-48 m against 41-42 m, no wind).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

__all__ = ["KeeperOutput", "KeepingParams", "SlotKeeper", "along_track_error_m"]


@dataclass(frozen=True, slots=True)
class KeepingParams:
    """Gains and limits of :class:`SlotKeeper`.

    Parameters
    ----------
    airspeed_min_m_s, airspeed_max_m_s : float
        The airframe's airspeed limits (ArduPlane ``AIRSPEED_MIN/MAX``); commands stay inside.
    kp_1_s : float
        Airspeed per metre of slot error (m/s per m).
    kd : float
        Airspeed per m/s of slot-error rate (dimensionless).
    ki_1_s2 : float
        Airspeed per metre-second of integrated slot error.
    rate_limit_m_s2 : float
        Largest change per second of the *feedback* part of the command (its
        derivative term sees metre-level report noise).  The feed-forward is
        limited separately, by ``feed_forward_rate_limit_m_s2``: see the module docstring.
    feed_forward_rate_limit_m_s2 : float
        Largest change per second of the feed-forward (the planned speed
        profile, which steps at turn entries).
    send_threshold_m_s : float
        A new command is sent when it differs this much from the last one sent.
    rate_time_constant_s : float
        Low-pass time constant of the error rate (reports come at 5-10 Hz with
        metre-level noise).
    unrecoverable_error_m, unrecoverable_hold_s : float
        See the module docstring.
    """

    airspeed_min_m_s: float
    airspeed_max_m_s: float
    kp_1_s: float = 0.1
    kd: float = 1.0
    ki_1_s2: float = 0.001
    rate_limit_m_s2: float = 2.0
    feed_forward_rate_limit_m_s2: float = 5.0
    send_threshold_m_s: float = 0.5
    rate_time_constant_s: float = 1.0
    unrecoverable_error_m: float = 150.0
    unrecoverable_hold_s: float = 10.0

    def __post_init__(self) -> None:
        for name in ("airspeed_min_m_s", "airspeed_max_m_s", "rate_limit_m_s2", "feed_forward_rate_limit_m_s2",
                     "send_threshold_m_s",
                     "rate_time_constant_s", "unrecoverable_error_m", "unrecoverable_hold_s"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0.0):
                raise ValueError(f"{name}: expected a finite number > 0, got {value!r}")
        for name in ("kp_1_s", "kd", "ki_1_s2"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0.0):
                raise ValueError(f"{name}: expected a finite number >= 0, got {value!r}")
        if not self.airspeed_min_m_s < self.airspeed_max_m_s:
            raise ValueError(f"airspeed_min_m_s: expected < airspeed_max_m_s, got "
                             f"{self.airspeed_min_m_s!r} >= {self.airspeed_max_m_s!r}")


@dataclass(frozen=True, slots=True)
class KeeperOutput:
    """What one :meth:`SlotKeeper.update` decided.

    ``send_airspeed_m_s`` is the airspeed to send now (``None``: nothing to
    send), ``command_m_s`` the controller's current command (sent or not),
    ``unrecoverable_started``/``unrecoverable_cleared`` fire once per episode.
    """

    send_airspeed_m_s: float | None
    command_m_s: float
    error_m: float
    error_rate_m_s: float
    saturated: bool
    unrecoverable: bool
    unrecoverable_started: bool
    unrecoverable_cleared: bool


def along_track_error_m(tau_slot_s: float, tau_follower_s: float, planned_speed_m_s: float) -> float:
    """Along-track distance (m) from the follower to its slot, > 0 when it lags.

    ``tau_slot_s`` is the plan time where the follower should be now (the
    leader's progress), ``tau_follower_s`` the plan time of the follower's
    nearest planned point and ``planned_speed_m_s`` the follower's planned
    ground speed there (the plan samples are dense, so the speed is nearly
    constant over the lag).
    """
    return planned_speed_m_s * (tau_slot_s - tau_follower_s)


class SlotKeeper:
    """Per-follower airspeed controller (sans-IO; see the module docstring).

    Examples
    --------
    >>> k = SlotKeeper(KeepingParams(13.0, 28.0))
    >>> out = k.update(0.0, error_m=0.0, planned_speed_m_s=22.0)
    >>> out.send_airspeed_m_s
    22.0
    >>> k.update(0.1, error_m=0.0, planned_speed_m_s=22.1).send_airspeed_m_s is None
    True
    """

    def __init__(self, params: KeepingParams) -> None:
        self.p = params
        self._t_s: float | None = None
        self._e_m = 0.0
        self._rate_m_s = 0.0
        self._integral_m_s = 0.0  # ki * integral(e): in m/s, so its bound is in the command's units
        self._cmd_m_s: float | None = None
        self._fb_m_s: float | None = None  # the feedback part of the command (rate-limited)
        self._ff_m_s: float | None = None  # the feed-forward (rate-limited separately)
        self._sent_m_s: float | None = None
        self._bad_since_s: float | None = None
        self.unrecoverable = False
        self.commands_sent = 0
        self.unrecoverable_episodes = 0

    def force_resend(self) -> None:
        """Send the next command whatever it is (the vehicle's speed was changed behind our back)."""
        self._sent_m_s = None

    @property
    def last_sent_m_s(self) -> float | None:
        """The last airspeed handed out to send (``None`` before the first)."""
        return self._sent_m_s

    def update(self, now_s: float, error_m: float, planned_speed_m_s: float,
               wind_along_m_s: float = 0.0, reference_error_m: float = 0.0) -> KeeperOutput:
        """Feed one measurement; returns the command and whether to send it.

        Parameters
        ----------
        now_s : float
            Time of the measurement (vehicle time; must not go back).
        error_m : float
            :func:`along_track_error_m` (> 0: the follower is behind its slot).
        planned_speed_m_s : float
            The plan's ground speed at the slot (feed-forward).
        wind_along_m_s : float
            Wind component along the follower's track (tail wind > 0), if
            known: the airspeed feed-forward is the ground speed minus it.
        reference_error_m : float
            The error the feed-forward itself is expected to leave now
            (:class:`gcs.search.speed_schedule.SpeedSchedule` runs ahead of the
            slot before a speed step and behind it after, on purpose): the
            feedback acts on ``error_m - reference_error_m``.  The reported
            error, the recovery watch and the summary stay ``error_m``.
        """
        p = self.p
        if not (math.isfinite(error_m) and math.isfinite(planned_speed_m_s) and math.isfinite(now_s)
                and math.isfinite(reference_error_m)):
            raise ValueError(f"update: expected finite now_s, error_m, planned_speed_m_s, got "
                             f"{now_s!r}, {error_m!r}, {planned_speed_m_s!r}")
        dt = 0.0 if self._t_s is None else now_s - self._t_s
        if dt < 0.0:
            raise ValueError(f"now_s: expected >= the previous update's {self._t_s!r}, got {now_s!r}")
        e_fb = error_m - reference_error_m
        if self._t_s is not None and dt > 0.0:
            raw_rate = (e_fb - self._e_m) / dt
            a = 1.0 - math.exp(-dt / p.rate_time_constant_s)
            self._rate_m_s += a * (raw_rate - self._rate_m_s)
        if self._t_s is None or dt > 0.0:
            self._t_s = now_s
            self._e_m = e_fb
        ff = planned_speed_m_s - (wind_along_m_s if math.isfinite(wind_along_m_s) else 0.0)
        if self._ff_m_s is not None:
            ff_step = p.feed_forward_rate_limit_m_s2 * dt
            ff = min(max(ff, self._ff_m_s - ff_step), self._ff_m_s + ff_step)
        self._ff_m_s = ff
        lo, hi = p.airspeed_min_m_s, p.airspeed_max_m_s
        raw = ff + p.kp_1_s * e_fb + p.kd * self._rate_m_s + self._integral_m_s
        # conditional integration: not while the command is pinned at the limit the error pushes towards
        pushing_up, pushing_down = raw >= hi and e_fb > 0.0, raw <= lo and e_fb < 0.0
        if dt > 0.0 and not (pushing_up or pushing_down):
            span = hi - lo
            self._integral_m_s = min(max(self._integral_m_s + p.ki_1_s2 * e_fb * dt, -span), span)
        # the feedback's rate limit leaves the feed-forward alone: its steps (the planned speed
        # profile at turn entries) must reach the airframe soon, its own speed lag smooths them
        fb_target = min(max(ff + p.kp_1_s * e_fb + p.kd * self._rate_m_s + self._integral_m_s, lo), hi) - ff
        if self._fb_m_s is None:
            fb = fb_target
        else:
            step = p.rate_limit_m_s2 * dt
            fb = min(max(fb_target, self._fb_m_s - step), self._fb_m_s + step)
        self._fb_m_s = fb
        cmd = min(max(ff + fb, lo), hi)
        self._cmd_m_s = cmd
        saturated = pushing_up or pushing_down
        send: float | None = None
        at_limit = cmd in (lo, hi)
        if (self._sent_m_s is None or abs(cmd - self._sent_m_s) >= p.send_threshold_m_s
                or (at_limit and cmd != self._sent_m_s)):
            send = round(cmd, 2)
            self._sent_m_s = send
            self.commands_sent += 1
        started, cleared = self._watch_recovery(now_s, error_m, saturated)
        return KeeperOutput(send, cmd, error_m, self._rate_m_s, saturated, self.unrecoverable, started, cleared)

    def _watch_recovery(self, now_s: float, error_m: float, saturated: bool) -> tuple[bool, bool]:
        p = self.p
        if self.unrecoverable:
            if abs(error_m) < 0.5 * p.unrecoverable_error_m:
                self.unrecoverable = False
                self._bad_since_s = None
                return False, True
            return False, False
        growing = self._rate_m_s * error_m >= 0.0
        if saturated and abs(error_m) > p.unrecoverable_error_m and growing:
            if self._bad_since_s is None:
                self._bad_since_s = now_s
            elif now_s - self._bad_since_s >= p.unrecoverable_hold_s:
                self.unrecoverable = True
                self.unrecoverable_episodes += 1
                return True, False
        else:
            self._bad_since_s = None
        return False, False
