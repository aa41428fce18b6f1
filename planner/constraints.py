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

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from planner.kernels import check_kernel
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
    bad, bw = check_kernel(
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
