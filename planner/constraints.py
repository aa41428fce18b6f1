"""Fused numba check of Eqs. 17-18 and the area bound, plus the CB swath sum (hot path).

For every candidate and every checked step the leader and both followers must
be inside the area and outside the grown obstacles (conservative raster of
:class:`planner.obstacles.ObstacleField`), each follower must hold
``|d - d_LF| <= distance_tolerance``, stay on its side (follower 1 left),
keep its measured azimuth within the bounds (tolerance included) and the
followers must stay ``>= min_separation`` apart.  The same pass sums
``Bandwidth'_u = min(|y_u|, 2 Rs)`` over the costed steps (Eq. 8).

:func:`check_candidates` gives the same answer as the plain numpy version in
``tests/test_constraints.py``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numba
import numpy as np
from numpy.typing import NDArray

from planner.obstacles import ObstacleField

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class ConstraintLimits:
    distance_m: float
    distance_tolerance_m: float
    azimuth_min_deg: float
    azimuth_max_deg: float
    min_separation_m: float
    sensor_radius_m: float


@numba.njit(cache=True)  # type: ignore[untyped-decorator,unused-ignore]
def _blocked(x: float, y: float, raster: Any, res: float, width: float, height: float) -> bool:
    if not (x >= 0.0 and x <= width and y >= 0.0 and y <= height):
        return True
    ny, nx = raster.shape
    col = min(int(x / res), nx - 1)
    row = min(int(y / res), ny - 1)
    return bool(raster[row, col])


@numba.njit(cache=True)  # type: ignore[untyped-decorator,unused-ignore]
def check_step(
    lx: float, ly: float, ch: float, sh: float, f0x: float, f0y: float, f1x: float, f1y: float, checked: bool,
    raster: Any, res: float, width: float, height: float, d: float, dtol: float, azlo: float, azhi: float,
    minsep: float, rs: float,
) -> tuple[bool, float]:
    """One time step of the formation (numba): ``(violated, Bandwidth'_1 + Bandwidth'_2)``.

    ``ch, sh``: cosine and sine of the leader's heading.  The constraints are
    only tested when ``checked``; the swath is always measured.  Shared by
    :func:`check_candidates` and the fused evaluation (:mod:`planner.rollout`).
    """
    bad = checked and _blocked(lx, ly, raster, res, width, height)
    bw = 0.0
    for f in range(2):
        fx = f0x if f == 0 else f1x
        fy = f0y if f == 0 else f1y
        rx = fx - lx
        ry = fy - ly
        yl = -rx * sh + ry * ch
        bw += min(abs(yl), 2.0 * rs)
        if checked and not bad:
            xl = rx * ch + ry * sh
            dist = math.sqrt(rx * rx + ry * ry)
            az = math.degrees(math.atan2(abs(yl), -xl))
            if (
                abs(dist - d) > dtol
                or az < azlo
                or az > azhi
                or (f == 0 and yl <= 0.0)
                or (f == 1 and yl >= 0.0)
                or _blocked(fx, fy, raster, res, width, height)
            ):
                bad = True
    if checked and not bad:
        sx = f0x - f1x
        sy = f0y - f1y
        if sx * sx + sy * sy < minsep * minsep:
            bad = True
    return bad, bw


@numba.njit(cache=True)  # type: ignore[untyped-decorator,unused-ignore]
def _check_kernel(
    leader: Any, followers: Any, check_count: Any, cost_count: Any, raster: Any, res: float,
    width: float, height: float, d: float, dtol: float, azlo: float, azhi: float, minsep: float,
    rs: float,
) -> Any:
    n, nt = leader.shape[0], leader.shape[1]
    bad = np.zeros(n, dtype=np.bool_)
    bw = np.zeros(n)
    for c in range(n):
        steps = max(min(check_count[c], nt), min(cost_count[c], nt))
        for t in range(steps):
            step_bad, step_bw = check_step(
                leader[c, t, 0], leader[c, t, 1], math.cos(leader[c, t, 2]), math.sin(leader[c, t, 2]),
                followers[c, 0, t, 0], followers[c, 0, t, 1],
                followers[c, 1, t, 0], followers[c, 1, t, 1], t < check_count[c] and not bad[c],
                raster, res, width, height, d, dtol, azlo, azhi, minsep, rs,
            )
            if step_bad:
                bad[c] = True
            if t < cost_count[c]:
                bw[c] += step_bw
    return bad, bw


def check_candidates(
    leader: FloatArray,
    followers: FloatArray,
    check_count: NDArray[np.int64],
    cost_count: NDArray[np.int64],
    obstacles: ObstacleField,
    limits: ConstraintLimits,
) -> tuple[NDArray[np.bool_], FloatArray]:
    """Infeasible flags ``(n,)`` and the swath sum ``sum_u sum_t Bandwidth'_u`` ``(n,)``.

    Parameters
    ----------
    leader : (n, T, >=3) leader states; followers : (n, 2, T, >=2).
    check_count : steps whose constraints are checked; cost_count : steps summed for CB.
    """
    bad, bw = _check_kernel(
        np.ascontiguousarray(leader[..., :3], dtype=np.float64),
        np.ascontiguousarray(followers[..., :2], dtype=np.float64),
        np.ascontiguousarray(check_count, dtype=np.int64),
        np.ascontiguousarray(cost_count, dtype=np.int64),
        obstacles.raster,
        obstacles.resolution_m,
        obstacles.width_m,
        obstacles.height_m,
        limits.distance_m,
        limits.distance_tolerance_m,
        limits.azimuth_min_deg,
        limits.azimuth_max_deg,
        limits.min_separation_m,
        limits.sensor_radius_m,
    )
    return np.asarray(bad, dtype=bool), np.asarray(bw, dtype=np.float64)
