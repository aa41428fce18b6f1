"""What the closed loop knows about where each vehicle is: its accepted reports and its place along the plan.

Pure data and arithmetic (no link, no clock): :class:`VehicleTrack` keeps the accepted position
reports (rules in :mod:`gcs.link.telemetry`), :class:`PlanProgress` finds the plan time of a report
on the vehicle's planned trajectory (what formation keeping and segment switching run on), and
:func:`densify` fills a reported track in for the belief and the figures.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from gcs.link.telemetry import PositionReport

FloatArray = NDArray[np.float64]

__all__ = ["PlanProgress", "VehicleTrack", "densify", "reach_ground_speed_m_s"]

@dataclass
class VehicleTrack:
    """Accepted position reports of one vehicle (rules and time base: :mod:`gcs.link.telemetry`).

    ``t_s`` is the vehicle's own time (boot clock, continued across a reboot), ``rx_s`` the GCS's
    monotonic receive time (pair vehicles on it), ``rx_unix_s`` the ``.tlog``'s wall stamp of the
    same packet, ``gps_unix_s`` the vehicle's GPS time (from ``SYSTEM_TIME``), ``joined[i]`` whether
    report ``i`` continues report ``i - 1`` (no jump, no long gap).
    """

    t_s: list[float] = field(default_factory=list)
    x_m: list[float] = field(default_factory=list)
    y_m: list[float] = field(default_factory=list)
    heading_rad: list[float] = field(default_factory=list)
    speed_m_s: list[float] = field(default_factory=list)
    rx_s: list[float] = field(default_factory=list)
    rx_unix_s: list[float] = field(default_factory=list)
    boot_s: list[float] = field(default_factory=list)
    joined: list[bool] = field(default_factory=list)
    gps_unix_s: list[float] = field(default_factory=list)  # NaN until the vehicle sent SYSTEM_TIME

    def array(self) -> FloatArray:
        return np.array([self.t_s, self.x_m, self.y_m, self.heading_rad, self.speed_m_s]).T.reshape(-1, 5)

    def append(self, rep: PositionReport, heading_rad: float, speed_m_s: float) -> None:
        self.t_s.append(rep.vehicle_s)
        self.x_m.append(rep.x_m)
        self.y_m.append(rep.y_m)
        self.heading_rad.append(heading_rad)
        self.speed_m_s.append(speed_m_s)
        self.rx_s.append(rep.rx_s)
        self.rx_unix_s.append(rep.rx_unix_s)
        self.boot_s.append(rep.boot_s)
        self.joined.append(rep.joined and len(self.t_s) > 1)
        self.gps_unix_s.append(math.nan if rep.gps_unix_s is None else rep.gps_unix_s)

    def vehicle_s_at(self, rx_s: float) -> float | None:
        """This vehicle's own time when the GCS clock read ``rx_s`` (interpolated; ``None`` without reports)."""
        if not self.rx_s:
            return None
        return float(np.interp(rx_s, self.rx_s, self.t_s))


class PlanProgress:
    """Where a vehicle is along its planned trajectory: the plan time of its nearest planned point.

    The search window moves forward only (a track crossing itself does not jump). After a gap in
    the vehicle's reports (its own clock, ``t_s``, never another vehicle's), the nearest point is
    looked for only where the vehicle can be: no further along the plan than its maximum ground
    speed carries it over the elapsed vehicle time (plus ``reach_margin_m``), and among the
    nearest points of each pass of the plan near the report (local minima of the distance) the one
    that best fits both the report and the plan's own schedule (``tau_s`` plus the elapsed time).
    Lanes run back and forth, so a plain nearest-point search over a wide window snapped to a
    parallel lane after a 25-30 s gap (slot error up to 1180 m on the stub at load ~7).

    Attributes
    ----------
    max_ground_speed_m_s : float or None
        The airframe's maximum ground speed (airspeed max plus wind); ``None``: twice the plan's
        fastest planned speed.
    reach_margin_m : float
        Slack on the reachable arc length (cross-track offsets, a nearest point running ahead on
        the inside of a turn).
    gap_s : float
        Vehicle seconds between two reports above which the re-acquisition rules apply; below it
        the window is the fixed ``ahead`` rows (a normal stream is tracked exactly as before).
    schedule_weight : float
        Metres of report distance one metre of arc length away from the scheduled place costs in
        the re-acquisition (``1/3``: 300 m off schedule weighs like 100 m off the plan).

    Examples
    --------
    >>> p = PlanProgress()
    >>> p.extend(np.array([[0, 0.0, 0, 0, 57], [1, 57.0, 0, 0, 57], [2, 114.0, 0, 0, 57]]))
    >>> p.update(80.0, 3.0); round(p.tau_s, 3)
    1.404
    """

    def __init__(self, max_ground_speed_m_s: float | None = None, reach_margin_m: float = 100.0,
                 gap_s: float = 2.0, schedule_weight: float = 1.0 / 3.0) -> None:
        self.rows = np.empty((0, 5))
        self.arc_m = np.empty(0)
        self.index = 0
        self.tau_s = 0.0
        self.last_report_s: float | None = None
        self.max_ground_speed_m_s = max_ground_speed_m_s
        self.reach_margin_m = reach_margin_m
        self.gap_s = gap_s
        self.schedule_weight = schedule_weight
        self.reacquisitions = 0  # updates that ran the after-a-gap rules

    def extend(self, rows: FloatArray) -> None:
        if self.rows.shape[0] and rows.shape[0] and abs(rows[0, 0] - self.rows[-1, 0]) < 1e-9:
            rows = rows[1:]
        if rows.shape[0] == 0:
            return
        start = self.rows[-1, 1:3] if self.rows.shape[0] else rows[0, 1:3]
        s0 = float(self.arc_m[-1]) if self.arc_m.shape[0] else 0.0
        steps = np.diff(np.vstack([start, rows[:, 1:3]]), axis=0)
        self.arc_m = np.concatenate([self.arc_m, s0 + np.cumsum(np.hypot(steps[:, 0], steps[:, 1]))])
        self.rows = np.concatenate([self.rows, rows])

    def update(self, x_m: float, y_m: float, back: int = 3, ahead: int = 40, t_s: float | None = None) -> None:
        """Move to the report at ``(x_m, y_m)``; ``t_s`` (this vehicle's own time) marks a gap.

        Within ``gap_s`` of the previous report (or without ``t_s``) the window is ``back`` rows
        behind and ``ahead`` rows ahead of the current row, cut at the reachable arc length (with
        ``t_s``), nearest point wins: on the stub a follower's progress jumped 23 plan-seconds
        (550 m, to another pass of its plan) between two reports 0.15 s apart. After a longer
        gap: the rows from ``back`` behind up to the reachable arc length, scored by report
        distance and distance from the scheduled arc length (see the class notes).
        """
        n = self.rows.shape[0]
        if n == 0:
            return
        dt_s = 0.0
        first = self.last_report_s is None  # nothing to measure a reach from: the old window
        if t_s is not None:
            if self.last_report_s is not None:
                dt_s = max(t_s - self.last_report_s, 0.0)
            self.last_report_s = t_s
        lo = max(self.index - back, 0)
        if dt_s > self.gap_s and n > 1:
            i = self._reacquire(x_m, y_m, lo, dt_s)
        else:
            hi = min(self.index + ahead, n)
            if t_s is not None and n > 1 and not first:  # never further than it can have flown since
                hi = min(hi, self._reach_row(lo, dt_s))
            seg = self.rows[lo:hi]
            d = np.hypot(seg[:, 1] - x_m, seg[:, 2] - y_m)
            i = lo + int(np.argmin(d))
        self.index = i
        # refine by projection on the nearer of the two planned steps around row i (only the step
        # after it left the plan time stuck at row i while the vehicle was still before it: up to
        # a row's time, 85 m at 85 m/s, of along-track error the formation keeper chased)
        best_d2, best_tau = math.inf, float(self.rows[i, 0])
        for k in (i - 1, i):
            if k < 0 or k + 1 >= n:
                continue
            a, b = self.rows[k, 1:3], self.rows[k + 1, 1:3]
            ab = b - a
            L2 = float(ab @ ab)
            u = 0.0 if L2 == 0 else float(np.clip(((x_m, y_m) - a) @ ab / L2, 0.0, 1.0))
            px, py = a + u * ab
            d2 = (px - x_m) ** 2 + (py - y_m) ** 2
            if d2 < best_d2:
                best_d2, best_tau = d2, float(self.rows[k, 0] + u * (self.rows[k + 1, 0] - self.rows[k, 0]))
        self.tau_s = best_tau

    def _reach_row(self, lo: int, dt_s: float) -> int:
        """One past the last row within reach ``dt_s`` vehicle seconds after the previous report."""
        v_max = self.max_ground_speed_m_s
        if v_max is None:
            v_max = 2.0 * max(float(np.max(self.rows[:, 4])), 1.0)
        s_last = float(np.interp(self.tau_s, self.rows[:, 0], self.arc_m))
        s_reach = s_last + v_max * dt_s + self.reach_margin_m
        return max(int(np.searchsorted(self.arc_m, s_reach, side="right")), lo + 1)

    def _reacquire(self, x_m: float, y_m: float, lo: int, dt_s: float) -> int:
        """The row a report ``dt_s`` vehicle seconds after the previous one belongs to (rows ``lo:``)."""
        self.reacquisitions += 1
        hi = self._reach_row(lo, dt_s)
        seg = self.rows[lo:hi]
        d2 = (seg[:, 1] - x_m) ** 2 + (seg[:, 2] - y_m) ** 2
        if d2.size < 3:
            return lo + int(np.argmin(d2))
        # candidates: the local minima of the distance (the report's foot on each pass of the plan
        # near it, one per lane); the schedule only chooses between them, so it biases no place
        cand = np.flatnonzero(np.r_[True, d2[1:] <= d2[:-1]] & np.r_[d2[:-1] <= d2[1:], True])
        s_sched = float(np.interp(self.tau_s + dt_s, self.rows[:, 0], self.arc_m))
        cost = d2[cand] + (self.schedule_weight * (self.arc_m[lo + cand] - s_sched)) ** 2
        return lo + int(cand[int(np.argmin(cost))])

    def planned_speed(self, tau_s: float) -> float:
        if self.rows.shape[0] == 0:
            return 0.0
        return float(np.interp(tau_s, self.rows[:, 0], self.rows[:, 4]))


def reach_ground_speed_m_s(scenario: Any, unknown_wind_m_s: float = 10.0) -> float:
    """The fastest ground speed :class:`PlanProgress` assumes after a report gap, m/s.

    The airframe's top airspeed plus the scenario's wind and three gust RMS, plus
    ``unknown_wind_m_s`` for the wind a real vehicle meets and the scenario does not know.
    """
    wind = getattr(scenario, "wind", None)
    w = 0.0 if wind is None else float(wind.speed_m_s) + 3.0 * float(wind.gust_m_s)
    return float(scenario.uav.speed_range_m_s[1]) + w + unknown_wind_m_s


def densify(track: FloatArray, spacing_m: float, joined: Sequence[bool] | None = None) -> FloatArray:
    """Positions along a reported track with at most ``spacing_m`` between points, ``(m, 2)``.

    With ``joined`` (:attr:`VehicleTrack.joined`), a step into a report that does not continue
    the previous one (a jump, a long gap) is not filled in: its two ends only.

    Examples
    --------
    >>> np.round(densify(np.array([[0, 0.0, 0.0, 0, 0], [1, 100.0, 0.0, 0, 0]]), 40.0)[:, 0], 3).tolist()
    [0.0, 33.333, 66.667, 100.0]
    >>> densify(np.array([[0, 0.0, 0.0, 0, 0], [1, 1e7, 0.0, 0, 0]]), 40.0, [False, False])[:, 0].tolist()
    [0.0, 10000000.0]
    """
    if track.shape[0] < 2:
        return np.asarray(track[:, 1:3], dtype=np.float64)
    xy = track[:, 1:3]
    seg = np.diff(xy, axis=0)
    n = np.maximum(np.ceil(np.hypot(seg[:, 0], seg[:, 1]) / spacing_m).astype(int), 1)
    if joined is not None:
        n = np.where(np.asarray(joined[1:], dtype=bool), n, 1)
    idx = np.repeat(np.arange(len(n)), n)
    frac = np.concatenate([np.arange(k) / k for k in n])
    pts = xy[idx] + seg[idx] * frac[:, None]
    return np.asarray(np.vstack([pts, xy[-1:]]), dtype=np.float64)

