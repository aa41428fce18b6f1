"""Dubins shortest paths one pair at a time in numba: the small-batch twin of :mod:`planner.dubins`.

:func:`planner.dubins.shortest_paths` is vectorised numpy and fastest for
large batches; for the optimiser's batches of 30-80 candidates its ~60 numpy
calls cost more than the geometry.  :func:`shortest_paths_numba` solves the
same six words with the same formulas, guards and tie-breaking
(see :mod:`planner.dubins`) in one compiled loop over the pairs and returns
the same :class:`~planner.dubins.DubinsPaths`; ``tests/test_dubins.py`` checks
that both agree.

Examples
--------
>>> import numpy as np
>>> p = shortest_paths_numba([0.0, 0.0, 0.0], [[0.0, 20.0, np.pi]], 10.0)
>>> int(p.word[0]), p.lengths_m[0].round(9).tolist()
(0, [31.415926536, 0.0, 0.0])
"""

from __future__ import annotations

import math
from typing import Any

import numba
import numpy as np
from numpy.typing import ArrayLike, NDArray

from planner.dubins import DubinsPaths, checked_pairs, frozen_paths

_TWO_PI = 2.0 * math.pi
_INV_TWO_PI = 1.0 / _TWO_PI
_ANGLE_TOL = 1e-9
_FEAS_TOL = 1e-9
_TIE_TOL = 1e-10


@numba.njit(cache=True)  # type: ignore[untyped-decorator,unused-ignore]
def _mod2pi(x: float) -> float:
    r = x - _TWO_PI * math.floor(x * _INV_TWO_PI)
    if r < _ANGLE_TOL or r > _TWO_PI - _ANGLE_TOL:
        return 0.0
    return r


@numba.njit(cache=True)  # type: ignore[untyped-decorator,unused-ignore]
def _solve_kernel(start: Any, goal: Any, radius: Any) -> Any:
    n = goal.shape[0]
    word = np.empty(n, dtype=np.int64)
    lengths = np.empty((n, 3))
    tt = np.empty(6)
    pp = np.empty(6)
    qq = np.empty(6)
    inf = np.inf
    for i in range(n):
        inv_r = 1.0 / radius[i]
        gx = (goal[i, 0] - start[i, 0]) * inv_r
        gy = (goal[i, 1] - start[i, 1]) * inv_r
        h0 = _mod2pi(start[i, 2])
        h1 = _mod2pi(goal[i, 2])
        s0, c0 = math.sin(h0), math.cos(h0)
        s1, c1 = math.sin(h1), math.cos(h1)
        # LSL
        vx = gx - s1 + s0
        vy = gy + c1 - c0
        d2_ll = vx * vx + vy * vy
        p = math.sqrt(d2_ll)
        phi_ll = math.atan2(vy, vx)
        if p < _ANGLE_TOL:
            tt[0], pp[0], qq[0] = _mod2pi(h1 - h0), 0.0, 0.0
        else:
            tt[0], pp[0], qq[0] = _mod2pi(phi_ll - h0), p, _mod2pi(h1 - phi_ll)
        # RSR
        vx = gx + s1 - s0
        vy = gy - c1 + c0
        d2_rr = vx * vx + vy * vy
        p = math.sqrt(d2_rr)
        phi_rr = math.atan2(vy, vx)
        if p < _ANGLE_TOL:
            tt[3], pp[3], qq[3] = _mod2pi(h0 - h1), 0.0, 0.0
        else:
            tt[3], pp[3], qq[3] = _mod2pi(h0 - phi_rr), p, _mod2pi(phi_rr - h1)
        # LSR
        vx = gx + s1 + s0
        vy = gy - c1 - c0
        p2 = vx * vx + vy * vy - 4.0
        p = math.sqrt(max(p2, 0.0))
        phi = math.atan2(2.0 * vx + p * vy, p * vx - 2.0 * vy)
        tt[1] = _mod2pi(phi - h0) if p2 >= -_FEAS_TOL else inf
        pp[1] = p
        qq[1] = _mod2pi(phi - h1)
        # RSL
        vx = gx - s1 - s0
        vy = gy + c1 + c0
        p2 = vx * vx + vy * vy - 4.0
        p = math.sqrt(max(p2, 0.0))
        phi = math.atan2(p * vy - 2.0 * vx, p * vx + 2.0 * vy)
        tt[2] = _mod2pi(h0 - phi) if p2 >= -_FEAS_TOL else inf
        pp[2] = p
        qq[2] = _mod2pi(h1 - phi)
        # RLR
        cos_g = 1.0 - d2_rr * 0.125
        p = _TWO_PI - math.acos(min(max(cos_g, -1.0), 1.0))
        t = _mod2pi(h0 - phi_rr + 0.5 * p)
        qq[4] = _mod2pi(h0 - h1 - t + p)
        tt[4] = t if cos_g >= -1.0 - _FEAS_TOL else inf
        pp[4] = p
        # LRL
        cos_g = 1.0 - d2_ll * 0.125
        p = _TWO_PI - math.acos(min(max(cos_g, -1.0), 1.0))
        t = _mod2pi(phi_ll - h0 + 0.5 * p)
        qq[5] = _mod2pi(h1 - h0 - t + p)
        tt[5] = t if cos_g >= -1.0 - _FEAS_TOL else inf
        pp[5] = p
        best = inf
        for w in range(6):
            if pp[w] < _ANGLE_TOL:
                pp[w] = 0.0
            total = tt[w] + pp[w] + qq[w]
            if total < best:
                best = total
        k = 0
        for w in range(6):
            if tt[w] + pp[w] + qq[w] <= best + _TIE_TOL:
                k = w
                break
        word[i] = k
        r = radius[i]
        lengths[i, 0] = tt[k] * r
        lengths[i, 1] = pp[k] * r
        lengths[i, 2] = qq[k] * r
    return word, lengths


def shortest_paths_numba(start: ArrayLike, goal: ArrayLike, radius_m: ArrayLike) -> DubinsPaths:
    """:func:`planner.dubins.shortest_paths` (same arguments, checks and result), compiled per pair."""
    s, g, r = checked_pairs(start, goal, radius_m)
    word, lengths = _solve_kernel(s, g, r)
    return frozen_paths(s, g, r, np.asarray(word, dtype=np.int64), np.asarray(lengths, dtype=np.float64))


def shortest_paths_unchecked(
    start: NDArray[np.float64], goal: NDArray[np.float64], radius_m: NDArray[np.float64]
) -> DubinsPaths:
    """:func:`shortest_paths_numba` without the input checks, for the planner's own arrays.

    ``start`` and ``goal`` must be finite C-contiguous float64 ``(n, 3)``
    arrays and ``radius_m`` a positive ``(n,)`` one (the optimiser's
    candidates are, after ``repair``); the arrays are made read-only.
    """
    word, lengths = _solve_kernel(start, goal, radius_m)
    return frozen_paths(start, goal, radius_m, np.asarray(word, dtype=np.int64), np.asarray(lengths, dtype=np.float64))
