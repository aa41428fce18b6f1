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

import numpy as np
from numpy.typing import NDArray

from gcs.link.telemetry import PositionReport

FloatArray = NDArray[np.float64]

__all__ = ["PlanProgress", "VehicleTrack", "densify"]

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

    The search window moves forward only (a track crossing itself does not jump).

    Examples
    --------
    >>> p = PlanProgress()
    >>> p.extend(np.array([[0, 0.0, 0, 0, 57], [1, 57.0, 0, 0, 57], [2, 114.0, 0, 0, 57]]))
    >>> p.update(80.0, 3.0); round(p.tau_s, 3)
    1.404
    """

    def __init__(self) -> None:
        self.rows = np.empty((0, 5))
        self.index = 0
        self.tau_s = 0.0
        self.last_report_s: float | None = None

    def extend(self, rows: FloatArray) -> None:
        if self.rows.shape[0] and rows.shape[0] and abs(rows[0, 0] - self.rows[-1, 0]) < 1e-9:
            rows = rows[1:]
        self.rows = np.concatenate([self.rows, rows])

    def update(self, x_m: float, y_m: float, back: int = 3, ahead: int = 40, t_s: float | None = None) -> None:
        """Move to the report at ``(x_m, y_m)``; ``t_s`` (vehicle time) widens the window after a gap.

        The window looks ``ahead`` planned rows forward, or twice the rows the
        vehicle can have flown since the previous report (after a telemetry gap
        or a lost link), whichever is more.
        """
        n = self.rows.shape[0]
        if n == 0:
            return
        if t_s is not None:
            if self.last_report_s is not None and n > 1:
                row_dt = max(float(self.rows[-1, 0] - self.rows[0, 0]) / (n - 1), 1e-6)
                ahead = max(ahead, int(math.ceil(2.0 * max(t_s - self.last_report_s, 0.0) / row_dt)) + 5)
            self.last_report_s = t_s
        lo, hi = max(self.index - back, 0), min(self.index + ahead, n)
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

    def planned_speed(self, tau_s: float) -> float:
        if self.rows.shape[0] == 0:
            return 0.0
        return float(np.interp(tau_s, self.rows[:, 0], self.rows[:, 4]))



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

