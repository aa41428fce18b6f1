"""The airspeed schedule that makes a lagged airframe fly a planned speed profile (issue 12). No I/O.

Why
---
The planner's follower speed profile steps at every turn entry: 57 -> 85 m/s (outer follower) or
57 -> 32 m/s (inner) in 3-4 s (its follower model accelerates at 8 m/s2).  An ArduPlane answers a
``DO_CHANGE_SPEED`` like a first-order lag of ~6 s (TECS, :mod:`sitl_stub.dynamics`): from 57 m/s
with the command at ``AIRSPEED_MAX`` = 91 m/s it needs ~10 s to reach 85 m/s.  The distance it
loses against the plan (~100 m against ~50 m the plan's own ramp gives up) cannot be avoided, only
shared out: start earlier, be ahead of the slot, end behind it.  Feeding the planned speed a fixed
time ahead (the first keeper, ``anticipate_s`` = 6 s) is one such share, not the best one: the
slot error peaked at 60-70 m at every turn entry.

What
----
:func:`airspeed_schedule` solves, once per planned segment, for the piecewise-constant airspeed
command ``u_k`` (one per plan row, 1 s) that minimises

    sum_k (s_k - s*_k)^2 + smooth_m2_s2 * sum_k (u_{k+1} - u_k)^2,   lo <= u_k <= hi

where ``s*`` is the planned distance along track and ``s`` the distance flown by the first-order
model (exact zero-order-hold discretisation) started at the planned speed.  It is a bounded linear
least-squares problem (:func:`scipy.optimize.lsq_linear`), a few milliseconds for a 120-row
segment.  The keeper (:class:`gcs.search.formation_keeping.SlotKeeper`) feeds this schedule forward
at the slot's plan time; its PID takes out what the model does not know (path geometry, the real
lag, wind not told).

The profile given is an *airspeed* profile: in a known wind the caller subtracts the wind's
component along the planned course from the planned ground speed
(:func:`planned_airspeed_m_s`).
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]

__all__ = ["SpeedSchedule", "airspeed_schedule", "planned_airspeed_m_s"]

#: Rows solved at once (bounded CPU and memory: an (n, n) matrix, a few ms at 200) and the rows of
#: one window solved again at the start of the next (they must see what comes after them).
MAX_ROWS = 200
WINDOW_OVERLAP = 40


def planned_airspeed_m_s(speed_m_s: FloatArray, course_rad: FloatArray, wind_east_m_s: float,
                         wind_north_m_s: float) -> FloatArray:
    """Airspeed that gives the planned ground speed along the planned course in a constant wind.

    ``|v_air| = |v_ground - w|`` (the aircraft crabs; the ground track is the plan's).

    Examples
    --------
    >>> planned_airspeed_m_s(np.array([57.0]), np.array([0.0]), 5.0, 0.0).tolist()  # tail wind
    [52.0]
    """
    gx = speed_m_s * np.cos(course_rad) - wind_east_m_s
    gy = speed_m_s * np.sin(course_rad) - wind_north_m_s
    return np.asarray(np.hypot(gx, gy), dtype=np.float64)


def airspeed_schedule(t_s: FloatArray, airspeed_m_s: FloatArray, time_constant_s: float, lo_m_s: float,
                      hi_m_s: float, smooth_m2_s2: float = 4.0, start_m_s: float | None = None,
                      start_error_m: float = 0.0) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Commanded airspeed per row of ``t_s`` (held until the next row) for the planned ``airspeed_m_s``.

    Parameters
    ----------
    t_s, airspeed_m_s : arrays (n,)
        Planned times (increasing) and airspeeds; at most :data:`MAX_ROWS` rows are solved together
        (longer profiles in windows overlapping by :data:`WINDOW_OVERLAP` rows, each started from
        the state the previous one left at its first re-solved row).
    time_constant_s : float
        The airframe's first-order speed lag.
    lo_m_s, hi_m_s : float
        Airspeed limits of the command.
    smooth_m2_s2 : float
        Weight of the command's step-to-step change against the distance error.
    start_m_s, start_error_m : float, optional
        The airspeed at ``t_s[0]`` (default: the planned one) and the distance behind the plan then.

    Returns
    -------
    command_m_s, error_m, airspeed_model_m_s : arrays (n,)
        The command per row, the distance the model is behind the plan at each row (what the keeper's
        feedback must *not* correct: the schedule takes it on purpose) and the model's airspeed.

    Examples
    --------
    >>> t = np.arange(40.0); v = np.where(t < 20, 57.0, 80.0)
    >>> u, e, y = airspeed_schedule(t, v, 6.0, 28.0, 91.0)
    >>> bool(u[14] > 60.0 and u[30] < 85.0 and abs(e).max() < 25.0)  # speeds up before the step
    True
    """
    t = np.asarray(t_s, dtype=np.float64)
    v = np.asarray(airspeed_m_s, dtype=np.float64)
    n = t.size
    if not (time_constant_s > 0.0 and lo_m_s < hi_m_s):
        raise ValueError(f"time_constant_s, lo_m_s < hi_m_s: expected > 0 and ordered, got "
                         f"{time_constant_s!r}, {lo_m_s!r}, {hi_m_s!r}")
    u, e, y = np.empty(n), np.empty(n), np.empty(n)
    y0 = float(v[0] if start_m_s is None else start_m_s) if n else 0.0
    e0 = float(start_error_m)
    i = 0
    while i < n:
        j = min(i + MAX_ROWS, n)
        uw, ew, yw, y_end, e_end = _solve(t[i:j], v[i:j], y0, e0, time_constant_s, lo_m_s, hi_m_s, smooth_m2_s2)
        keep = j - i if j == n else j - i - WINDOW_OVERLAP
        u[i:i + keep], e[i:i + keep], y[i:i + keep] = uw[:keep], ew[:keep], yw[:keep]
        y0, e0 = (y_end, e_end) if j == n else (float(yw[keep]), float(ew[keep]))
        i += keep
    return u, e, y


def _solve(t: FloatArray, v: FloatArray, y0: float, e0: float, tau: float, lo: float, hi: float,
           smooth: float) -> tuple[FloatArray, FloatArray, FloatArray, float, float]:
    """One window: rows ``0..n-1``; the distance error is counted from row 0 (``e0`` there)."""
    n = t.size
    dt = np.maximum(np.append(np.diff(t), t[-1] - t[-2] if n > 1 else 1.0), 1e-6)
    a = np.exp(-dt / tau)
    b = 1.0 - a                       # y_{k+1} = a_k y_k + b_k u_k
    c = dt - tau * b                  # distance over step k: tau b_k y_k + c_k u_k
    Y = np.zeros((n, n))              # y_k = y_free_k + Y[k] @ u
    y_free = np.empty(n)
    yf, row = y0, np.zeros(n)
    for k in range(n):
        Y[k] = row
        y_free[k] = yf
        row = a[k] * row
        row[k] += b[k]
        yf = a[k] * yf
    # distance flown before row k (k = 0: none), model and plan
    steps = tau * b[:, None] * Y + np.diag(c)
    S = np.vstack([np.zeros((1, n)), np.cumsum(steps, axis=0)[:-1]])
    s_free = np.concatenate([[0.0], np.cumsum(tau * b * y_free)[:-1]])
    s_plan = np.concatenate([[0.0], np.cumsum(0.5 * (v[:-1] + v[1:]) * dt[:-1])])
    w = math.sqrt(smooth)
    D = np.zeros((n - 1, n))
    D[np.arange(n - 1), np.arange(n - 1)] = -w
    D[np.arange(n - 1), np.arange(1, n)] = w
    A = np.vstack([S[1:], D]) if n > 1 else np.ones((1, 1))
    rhs = np.concatenate([e0 + s_plan[1:] - s_free[1:], np.zeros(n - 1)]) if n > 1 else np.array([v[0]])
    u = _bounded_lstsq(A, rhs, lo, hi)
    y = y_free + Y @ u
    err = e0 + s_plan - (s_free + S @ u)
    y_end = float(a[-1] * y[-1] + b[-1] * u[-1])
    e_end = float(err[-1] + 0.5 * (v[-1] + v[-1]) * dt[-1] - (tau * b[-1] * y[-1] + c[-1] * u[-1]))
    return u, err, y, y_end, e_end


class SpeedSchedule:
    """:func:`airspeed_schedule` of a plan that grows segment by segment (one per follower).

    Rows more than ``overlap_rows`` before the plan's end are final; the last ``overlap_rows`` are
    solved again, with the new rows, when the plan grows (they anticipate what comes next).  Each
    solve covers at most ``overlap_rows`` + the new rows, and :data:`MAX_ROWS` at once.

    Examples
    --------
    >>> s = SpeedSchedule(6.0, 28.0, 91.0)
    >>> t = np.arange(100.0); s.extend(t, np.where(t < 50, 57.0, 80.0))
    >>> bool(s.command_m_s(45.5) > 57.0), round(s.command_m_s(5.0), 1)
    (True, 57.0)
    """

    def __init__(self, time_constant_s: float, lo_m_s: float, hi_m_s: float, smooth_m2_s2: float = 4.0,
                 overlap_rows: int = 40) -> None:
        self.tau, self.lo, self.hi, self.smooth = time_constant_s, lo_m_s, hi_m_s, smooth_m2_s2
        self.overlap = overlap_rows
        self.t = np.empty(0)
        self.u = np.empty(0)
        self.e = np.empty(0)
        self.y = np.empty(0)
        self.final = 0

    def extend(self, t_s: FloatArray, airspeed_m_s: FloatArray) -> None:
        """The plan is now ``t_s, airspeed_m_s`` (a prefix of it was given before)."""
        n = int(np.asarray(t_s).size)
        if n <= self.final or n <= self.t.size and self.t.size == n:
            return
        i = self.final
        y0 = None if i == 0 else float(self.y[i])
        e0 = 0.0 if i == 0 else float(self.e[i])
        u, e, y = airspeed_schedule(t_s[i:], airspeed_m_s[i:], self.tau, self.lo, self.hi, self.smooth, y0, e0)
        self.t = np.asarray(t_s, dtype=np.float64).copy()
        self.u = np.concatenate([self.u[:i], u])
        self.e = np.concatenate([self.e[:i], e])
        self.y = np.concatenate([self.y[:i], y])
        self.final = max(self.final, n - self.overlap)

    def _row(self, tau_s: float) -> int:
        return min(max(int(np.searchsorted(self.t, tau_s, side="right")) - 1, 0), self.t.size - 1)

    def command_m_s(self, tau_s: float) -> float:
        """The scheduled airspeed at plan time ``tau_s`` (held over each row)."""
        return float(self.u[self._row(tau_s)]) if self.t.size else math.nan

    def error_m(self, tau_s: float) -> float:
        """The distance behind the plan the schedule expects at ``tau_s`` (interpolated)."""
        return float(np.interp(tau_s, self.t, self.e)) if self.t.size else 0.0


def _bounded_lstsq(A: FloatArray, rhs: FloatArray, lo: float, hi: float, max_iter: int = 30) -> FloatArray:
    """``min |A u - rhs|`` with ``lo <= u <= hi`` by an active set (fix the violators, free the
    bounded ones whose gradient points inside), via the normal equations: ``A`` is tall and well
    conditioned by the smoothing rows, and the active set settles in a few passes
    (:func:`scipy.optimize.lsq_linear` took ~1 s for 160 rows)."""
    H = A.T @ A
    g = A.T @ rhs
    n = H.shape[0]
    fixed = np.zeros(n, dtype=bool)
    u = np.zeros(n)
    for _ in range(max_iter):
        free = ~fixed
        rhs_f = g[free] - H[np.ix_(free, fixed)] @ u[fixed]
        u[free] = np.linalg.solve(H[np.ix_(free, free)], rhs_f) if free.any() else u[free]
        low, high = free & (u < lo), free & (u > hi)
        grad = H @ u - g  # d/du of 0.5 |A u - rhs|^2
        release = fixed & (((u <= lo) & (grad < 0.0)) | ((u >= hi) & (grad > 0.0)))
        if not (low.any() or high.any() or release.any()):
            break
        u[low], u[high] = lo, hi
        fixed |= low | high
        fixed &= ~release
    return np.clip(u, lo, hi)
