"""Checks on planned tracks shared by the planner tests (rows ``[t_s, x_m, y_m, heading_rad, speed_m_s]``)."""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray


def max_curvature_1_m(track: NDArray[np.float64]) -> float:
    """Largest heading change per metre flown between successive rows (1/m; headings unwrapped)."""
    dh = np.abs(np.diff(np.unwrap(track[:, 3])))
    ds = np.hypot(np.diff(track[:, 1]), np.diff(track[:, 2]))
    return float(np.max(dh / ds))
