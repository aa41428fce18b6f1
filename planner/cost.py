"""Search cost: expected detection time ET (Eq. 6), coverage bandwidth CB (Eq. 8), J (Eq. 9).

ET over a fixed horizon of ``T`` steps of ``dt`` seconds::

    ET = dt * sum_{t=0}^{T-1} sum_v b~(v^t)            (Eq. 6, Eq. 7)

where ``b~`` is the unnormalised belief after the non-detections of all UAVs
up to step ``t`` (binary disk sensor, Eq. 4, on the belief sample points).
With ``t_p`` the first step at which sample point ``p`` is inside a sensor
disk this is ``dt * (T * M0 - sum_p b_p (T - t_p))``, which the numba kernel
evaluates in one pass per candidate.  A candidate whose path is shorter than
the horizon stops observing at its end (its remaining mass is held), so all
candidates of a segment are compared over the same horizon.

``Bandwidth'_u`` (Eq. 8) is measured per time step for each follower as the
width of its sensor swath that does not overlap the leader's, perpendicular to
the leader's velocity: with ``y_u`` the follower's lateral offset in the
leader's velocity frame, ``Bandwidth'_u = clip(|y_u|, 0, 2 Rs)``.  The
leader's own swath overlaps itself and contributes 0.  Hence ``CB = 1`` for
Form A (psi = 90 deg, total swath 6 Rs) and ``CB = 2`` for Form B
(psi = 30 deg, total swath 4 Rs), and ``CB = 4 T Rs / sum_u sum_t Bandwidth'_u``.

Examples
--------
>>> import numpy as np
>>> lead = np.zeros((1, 5, 3)); lead[0, :, 0] = np.arange(5.0)
>>> fol = np.zeros((1, 2, 5, 4)); fol[0, 0, :, 1] = 500.0; fol[0, 1, :, 1] = -500.0
>>> coverage_bandwidth(lead, fol, np.full((1, 5), True), 250.0).tolist()
[1.0]
"""

from __future__ import annotations

import math
from typing import Any

import numba
import numpy as np
from numpy.typing import NDArray

from planner.kernels import et_kernel

FloatArray = NDArray[np.float64]


def expected_detection_time(
    values: FloatArray,
    spacing_m: tuple[float, float],
    positions_m: FloatArray,
    count: NDArray[np.int64],
    horizon_steps: int,
    sensor_radius_m: float,
    dt_s: float,
) -> tuple[FloatArray, FloatArray]:
    """ET in seconds and the mass each candidate observes.

    Parameters
    ----------
    values : (rows, cols) belief sample points (``BeliefGrid.values``).
    positions_m : (n, U, T, 2) UAV positions at every step.
    count : (n,) number of valid steps of each candidate (steps past it are ignored).

    Returns
    -------
    et_s : (n,) Eq. 6 over ``horizon_steps`` steps, in seconds.
    observed : (n,) probability mass inside the sensor disks along the candidate.

    Examples
    --------
    >>> v = np.full((4, 4), 1 / 16)
    >>> pos = np.array([[[[50.0, 50.0]]]])
    >>> et, obs = expected_detection_time(v, (100.0, 100.0), pos, np.array([1]), 3, 60.0, 1.0)
    >>> round(float(obs[0]), 4), round(float(et[0]), 4)   # 1/16 seen at t=0: 3 - 3/16
    (0.0625, 2.8125)
    """
    m0 = float(values.sum())
    xy = np.ascontiguousarray(positions_m[..., :2], dtype=np.float64)
    res = et_kernel(
        np.ascontiguousarray(values, dtype=np.float64),
        xy,
        np.ascontiguousarray(count, dtype=np.int64),
        int(horizon_steps),
        float(sensor_radius_m),
        float(spacing_m[0]),
        float(spacing_m[1]),
    )
    et = dt_s * (horizon_steps * m0 - res[:, 0])
    return np.asarray(et, dtype=np.float64), np.asarray(res[:, 1], dtype=np.float64)


def lateral_offsets_m(leader: FloatArray, followers: FloatArray) -> FloatArray:
    """Followers' lateral offsets in the leader's velocity frame, ``(n, 2, T)``.

    ``leader`` is ``(n, T, >=3)`` (x, y, heading), ``followers`` ``(n, 2, T, >=2)``.
    """
    rel = followers[..., :2] - leader[:, None, :, :2]
    c = np.cos(leader[:, None, :, 2])
    s = np.sin(leader[:, None, :, 2])
    return np.asarray(-rel[..., 0] * s + rel[..., 1] * c, dtype=np.float64)


def coverage_bandwidth(
    leader: FloatArray, followers: FloatArray, valid: NDArray[np.bool_], sensor_radius_m: float
) -> FloatArray:
    """Eq. 8 with ``Bandwidth'_u = clip(|y_u|, 0, 2 Rs)`` per follower and valid step."""
    y = np.abs(lateral_offsets_m(leader, followers))
    bw = np.minimum(y, 2.0 * sensor_radius_m) * valid[:, None, :]
    steps = valid.sum(axis=1)
    total = bw.sum(axis=(1, 2))
    with np.errstate(divide="ignore", invalid="ignore"):
        cb = np.where(total > 0, 4.0 * steps * sensor_radius_m / np.maximum(total, 1e-12), np.inf)
    return np.asarray(cb, dtype=np.float64)


@numba.njit(cache=True)  # type: ignore[untyped-decorator,unused-ignore]
def _mass_curve_kernel(values: Any, xy: Any, radius: float, dx: float, dy: float) -> Any:
    nu, nt = xy.shape[0], xy.shape[1]
    rows, cols = values.shape
    seen = np.zeros((rows, cols), dtype=np.bool_)
    rx = int(math.ceil(radius / dx))
    ry = int(math.ceil(radius / dy))
    r2 = radius * radius
    m = values.sum()
    out = np.empty(nt)
    for t in range(nt):
        for u in range(nu):
            px = xy[u, t, 0]
            py = xy[u, t, 1]
            c0 = int(math.floor(px / dx))
            r0 = int(math.floor(py / dy))
            for rr in range(max(r0 - ry, 0), min(r0 + ry, rows - 1) + 1):
                oy = (rr + 0.5) * dy - py
                for cc in range(max(c0 - rx, 0), min(c0 + rx, cols - 1) + 1):
                    ox = (cc + 0.5) * dx - px
                    if ox * ox + oy * oy <= r2 and not seen[rr, cc]:
                        seen[rr, cc] = True
                        m -= values[rr, cc]
        out[t] = m
    return out


def remaining_mass_curve(
    values: FloatArray, spacing_m: tuple[float, float], positions_m: FloatArray, sensor_radius_m: float
) -> FloatArray:
    """Remaining mass after the observations of step ``t`` for ``positions_m`` ``(U, T, 2)``.

    Examples
    --------
    >>> v = np.full((4, 4), 1 / 16)
    >>> remaining_mass_curve(v, (100.0, 100.0), np.array([[[50.0, 50.0], [150.0, 50.0]]]), 60.0).tolist()
    [0.9375, 0.875]
    """
    res = _mass_curve_kernel(
        np.ascontiguousarray(values, dtype=np.float64),
        np.ascontiguousarray(positions_m[..., :2], dtype=np.float64),
        float(sensor_radius_m), float(spacing_m[0]), float(spacing_m[1]),
    )
    return np.asarray(res, dtype=np.float64)
