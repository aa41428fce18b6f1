"""Planning in a known constant wind: the ground-frame limits a plan must respect (issue 12). Pure.

Why
---
The planner works in the ground frame: Dubins curves for the leader, ground positions and ground
speeds for the followers, segment times from ground distances.  An aircraft flies in the air mass:
its turn rate comes from its bank and *airspeed*, its speed limits (``AIRSPEED_MIN/MAX``) are
airspeeds.  In a wind ``w`` a ground path is flyable only if

* its curvature can be held where the ground speed is highest (flying downwind): a ground circle
  of radius ``Rg`` needs the lateral acceleration ``(V + w)^2 / Rg`` there, the bank limit gives
  ``V^2 / Rmin``, so ``Rg >= Rmin (1 + w / V)^2`` (:func:`ground_turn_radius_m`; 57 m/s, 5 m/s:
  x 1.18, 510 -> 603 m).  Conversely, a turn flown at constant bank in wind is a trochoid on the
  ground whose curvature varies between ``V^2 / (Rmin (V + w)^2)`` and ``V^2 / (Rmin (V - w)^2)``;
  the planner does not plan trochoids: it plans ground circles the aircraft *can* hold (L1 steers
  the ground track, the bank varies along the turn);
* a follower's planned ground speed leaves it an airspeed inside the limits: the followers'
  slots move with the leader's progress and the leader flies its cruise airspeed, so a follower
  planned at ``k V`` needs ``k V + (k - 1) w_along`` of airspeed; the range shrinks by
  ``(k - 1) w`` at both ends (:func:`ground_speed_range_m_s`).

What the planner does with a scenario ``wind`` block (:meth:`planner.problem.MissionContext.from_scenario`):
``Rmin`` -> :func:`ground_turn_radius_m` and the follower speed range -> :func:`ground_speed_range_m_s`,
with ``w`` the mean speed plus the gust RMS.  The leader keeps its planned ground speed ``V``
only if it is commanded ``|V u - w|`` of airspeed; it is not (it flies its cruise airspeed), so its
ground speed is ``V + w_along``: its timing error against the plan is bounded by ``w / V`` of the
flown time (8.8 % at 5 m/s and 57 m/s), which the followers do not see (their slot is defined by
the leader's progress along its plan, not by the clock).  A scenario without wind (or a zero one)
plans exactly as before (bit-identical segments, tests/test_planner_wind.py).
"""

from __future__ import annotations

import math

__all__ = ["design_wind_m_s", "ground_speed_range_m_s", "ground_turn_radius_m", "trochoid_curvature_range_1_m"]


def design_wind_m_s(speed_m_s: float, gust_m_s: float = 0.0) -> float:
    """The wind speed the limits are made for: the mean plus the gust RMS (m/s)."""
    w = float(speed_m_s) + float(gust_m_s)
    if not (math.isfinite(w) and w >= 0.0):
        raise ValueError(f"wind: expected a finite speed >= 0, got {speed_m_s!r} + gust {gust_m_s!r}")
    return w


def ground_turn_radius_m(rmin_m: float, airspeed_m_s: float, wind_m_s: float) -> float:
    """Smallest ground-circle radius an aircraft with air turn radius ``rmin_m`` can hold in ``wind_m_s``.

    Examples
    --------
    >>> round(ground_turn_radius_m(510.0, 57.0, 5.0), 1)
    603.4
    >>> ground_turn_radius_m(510.0, 57.0, 0.0)
    510.0
    """
    if not (airspeed_m_s > 0.0 and 0.0 <= wind_m_s < airspeed_m_s):
        raise ValueError(f"wind_m_s: expected 0 <= wind < airspeed {airspeed_m_s!r}, got {wind_m_s!r}")
    if wind_m_s == 0.0:
        return rmin_m
    return rmin_m * (1.0 + wind_m_s / airspeed_m_s) ** 2


def ground_speed_range_m_s(lo_m_s: float, hi_m_s: float, wind_m_s: float, speed_m_s: float) -> tuple[float, float]:
    """Planned follower ground speeds whose airspeed stays inside ``[lo_m_s, hi_m_s]`` in ``wind_m_s``.

    The follower's slot moves with the leader's *progress* along its plan, not with the clock, and
    the leader flies its cruise airspeed ``speed_m_s``: its ground speed is ``V + w_a`` (``w_a`` the
    wind along its course), so a follower planned at ``k V`` must fly ``k (V + w_a)`` over the
    ground, an airspeed of about ``k V + (k - 1) w_a``.  Its airspeed leaves the plan by
    ``(k - 1) w`` at most, not by ``w``: the range shrinks by ``(hi / V - 1) w`` at the top and
    ``(1 - lo / V) w`` at the bottom.  (Narrowing by the whole ``w`` left a 22 m/s airframe with a
    28 m/s limit no ground speed above its leader's in 5 m/s: no feasible segment after 13.)

    Examples
    --------
    >>> [round(x, 2) for x in ground_speed_range_m_s(28.5, 91.2, 5.0, 57.0)]
    [31.0, 88.2]
    """
    v = speed_m_s
    if not lo_m_s < v < hi_m_s:
        raise ValueError(f"speed_m_s: expected inside ({lo_m_s!r}, {hi_m_s!r}), got {v!r}")
    lo, hi = lo_m_s + (1.0 - lo_m_s / v) * wind_m_s, hi_m_s - (hi_m_s / v - 1.0) * wind_m_s
    if not lo < v < hi:
        raise ValueError(f"wind: {wind_m_s!r} m/s leaves no follower ground speed around {v!r} inside the airspeed "
                         f"range [{lo_m_s!r}, {hi_m_s!r}]")
    return lo, hi


def trochoid_curvature_range_1_m(rmin_m: float, airspeed_m_s: float, wind_m_s: float) -> tuple[float, float]:
    """Ground-track curvature (1/m) of a constant-bank turn at air radius ``rmin_m``: (least, most).

    ``kappa = V^2 (V + w cos phi) / (Rmin |V + w|^3)``: least flying downwind, most upwind.

    Examples
    --------
    >>> [round(k * 510.0, 3) for k in trochoid_curvature_range_1_m(510.0, 57.0, 5.0)]
    [0.845, 1.202]
    """
    v, w = airspeed_m_s, wind_m_s
    if not (v > 0.0 and 0.0 <= w < v):
        raise ValueError(f"wind_m_s: expected 0 <= wind < airspeed {v!r}, got {w!r}")
    return v * v / (rmin_m * (v + w) ** 2), v * v / (rmin_m * (v - w) ** 2)
