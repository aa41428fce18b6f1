"""The long-horizon term that cannot stall: a discounted-mass potential (issue 10).

The paper's J (Eq. 9) has no term for mass beyond one segment; our cost-to-go
``tail`` adds the remaining mass times a distance to it.  Taken as the
belief-weighted *mean* distance, that distance is smallest at the mass's
centroid, which for a ring of probability (distance-ring priors around an IPP)
or two distant modes lies in empty, already searched space: the formation
circles there.  Here the distance is the soft minimum

    D_L(q) = -L ln( sum_c b_c exp(-d(q, c) / L) / sum_c b_c )

i.e. ``-L`` times the log of the discounted-mass potential
``sum_c b_c exp(-d / L)`` (normalised).  ``D_L <= mean distance`` (Jensen),
``D_L -> mean distance`` as ``L -> inf`` (the former tail, kept reachable with
``planning.cost_to_go_length_m = null``) and ``D_L -> distance to the nearest
mass`` as ``L -> 0``; at a ring's empty centre it is a local maximum, so every
descent leads out onto the ring.  ``d(q, c)`` is the straight distance; with
obstacles the planner adds the same mass-weighted detour as the mean tail
outside the soft-min (per-source detours inside it, ``extra_m``, lost scenario
II's corridor approach in the closed loop).

Examples
--------
>>> import numpy as np
>>> ring = np.array([[1000.0, 0.0], [-1000.0, 0.0], [0.0, 1000.0], [0.0, -1000.0]])
>>> b = np.ones(4)
>>> q = np.array([[0.0, 0.0], [900.0, 0.0]])
>>> d = softmin_distance_m(q, ring, b, np.zeros(4, np.int64), np.zeros((2, 1)), 300.0)
>>> bool(d[1] < d[0])  # on the ring beats the empty centre (the mean distance says the opposite)
True
"""

from __future__ import annotations

import math
from typing import Any

import numba
import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]


@numba.njit(cache=True)  # type: ignore[untyped-decorator,unused-ignore]
def _softmin_kernel(points: Any, cell_xy: Any, cell_b: Any, label: Any, extra: Any, length: float) -> Any:
    n, m = points.shape[0], cell_xy.shape[0]
    out = np.empty(n)
    total = 0.0
    for i in range(m):
        total += cell_b[i]
    d = np.empty(m)
    for k in range(n):
        dmin = math.inf
        for i in range(m):
            dx = points[k, 0] - cell_xy[i, 0]
            dy = points[k, 1] - cell_xy[i, 1]
            d[i] = math.sqrt(dx * dx + dy * dy) + extra[k, label[i]]
            if d[i] < dmin:
                dmin = d[i]
        acc = 0.0
        for i in range(m):
            acc += cell_b[i] * math.exp(-(d[i] - dmin) / length)
        out[k] = dmin - length * math.log(acc / total)
    return out


def softmin_distance_m(
    points_m: FloatArray, cell_xy_m: FloatArray, cell_b: FloatArray, cell_label: NDArray[np.int64],
    extra_m: FloatArray, length_m: float,
) -> FloatArray:
    """``D_L`` (module docstring) from each point ``(n, 2)`` to the weighted cells ``(m, 2)``.

    ``extra_m`` ``(n, k)`` is added to the distance of every cell with label
    ``j`` (the detour of geodesic source ``j``; zeros without obstacles).
    """
    if not length_m > 0:
        raise ValueError(f"length_m: expected a positive length, got {length_m}")
    return np.asarray(_softmin_kernel(
        np.ascontiguousarray(points_m, dtype=np.float64), np.ascontiguousarray(cell_xy_m, dtype=np.float64),
        np.ascontiguousarray(cell_b, dtype=np.float64), np.ascontiguousarray(cell_label, dtype=np.int64),
        np.ascontiguousarray(extra_m, dtype=np.float64), float(length_m),
    ), dtype=np.float64)

