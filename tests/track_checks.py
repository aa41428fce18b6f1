"""Checks on planned tracks shared by the planner tests (rows ``[t_s, x_m, y_m, heading_rad, speed_m_s]``)."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
from numpy.typing import NDArray


def max_curvature_1_m(track: NDArray[np.float64]) -> float:
    """Largest heading change per metre flown between successive rows (1/m; headings unwrapped)."""
    dh = np.abs(np.diff(np.unwrap(track[:, 3])))
    ds = np.hypot(np.diff(track[:, 1]), np.diff(track[:, 2]))
    return float(np.max(dh / ds))


def assert_inside_and_flyable(segments: Sequence[Any], size_m: float, min_turn_radius_m: float) -> None:
    """Every vehicle's track of every segment stays in ``[0, size_m]^2`` with curvature <= 1/Rmin (1 % slack)."""
    for seg in segments:
        for name in ("leader", "follower_1", "follower_2"):
            tr = seg.trajectories[name]
            assert (tr[:, 1] >= 0).all() and (tr[:, 1] <= size_m).all()
            assert (tr[:, 2] >= 0).all() and (tr[:, 2] <= size_m).all()
            if tr.shape[0] < 3:
                continue
            assert max_curvature_1_m(tr) <= 1.0 / min_turn_radius_m * 1.01, name
