"""Leader-follower formation: Eq. 5 geometry, Eq. 16 leader radius, follower simulation.

Followers fly a nonlinear 3-DOF point-mass model in the horizontal plane
(state ``x, y, heading chi, speed V``; ``gamma = 0``) with a behaviour-based
leader-follower law after Eq. 5: each follower steers towards its slot

    p_slot = p_L + R(chi_L) [-d cos(psi), +-d sin(psi)]

(follower 1 on the leader's left, ``+``; follower 2 on the right) by commanding

    v_des = v_slot + k_p (p_slot - p_F),   V_cmd = |v_des|,   chi_cmd = atan2(v_des),

with a first-order speed response limited to ``accel_max`` and the documented
speed range ``[v_min, v_max]``, and a heading rate ``k_chi wrap(chi_cmd - chi)``
limited by Eq. 3 at its own speed, ``|chi'| <= V / Rmin``, so its curvature
never exceeds ``1 / Rmin``.  (The bank angle is not limited separately: an
outer follower flying faster than ``V`` banks more than ``phi`` in a turn; the
planner reports the resulting peak bank angle.)

The simulation is sequential in time and runs in numba over all candidates at
once; each output step of ``dt`` is integrated with ``substeps`` Euler steps.

Examples
--------
>>> round(float(leader_turn_radius_m(510.0, 500.0, 90.0)), 1)
1010.0
>>> round(float(leader_turn_radius_m(510.0, 500.0, 30.0)), 1)
760.0
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from planner.kernels import simulate_kernel

FloatArray = NDArray[np.float64]
GRAVITY_M_S2 = 9.80665


def leader_turn_radius_m(
    rmin_m: float | FloatArray, distance_m: float, azimuth_deg: float | FloatArray
) -> FloatArray:
    """Eq. 16: ``Rmin_leader = Rmin + d_LF sin(psi)`` so the inner follower keeps ``>= Rmin``."""
    return np.asarray(rmin_m + distance_m * np.sin(np.radians(azimuth_deg)), dtype=np.float64)


def slot_positions_m(
    leader_xy_m: FloatArray, leader_heading_rad: FloatArray, distance_m: float, azimuth_rad: FloatArray
) -> FloatArray:
    """Eq. 5 slots in the inertial frame, ``(..., 2 followers, 2)``.

    Examples
    --------
    >>> s = slot_positions_m(np.zeros(2), np.array(0.0), 500.0, np.array(np.pi / 2))
    >>> (np.round(s, 6) + 0.0).tolist()
    [[0.0, 500.0], [0.0, -500.0]]
    """
    c, s = np.cos(leader_heading_rad), np.sin(leader_heading_rad)
    lx = -distance_m * np.cos(azimuth_rad)
    ly = distance_m * np.sin(azimuth_rad)
    out = np.empty((*np.shape(c), 2, 2))
    for k, sign in enumerate((1.0, -1.0)):
        out[..., k, 0] = leader_xy_m[..., 0] + c * lx - s * sign * ly
        out[..., k, 1] = leader_xy_m[..., 1] + s * lx + c * sign * ly
    return out


@dataclass(frozen=True)
class FollowerModel:
    """Follower dynamics limits and control gains (all vehicles share them)."""

    distance_m: float
    rmin_m: float
    speed_min_m_s: float
    speed_max_m_s: float
    accel_max_m_s2: float = 8.0
    k_pos_1_s: float = 0.15
    k_radial_1_s: float = 0.5
    k_heading_1_s: float = 1.5
    speed_time_constant_s: float = 1.0
    preview_steps: int = 4
    substeps: int = 2


def simulate_followers(
    model: FollowerModel,
    leader_pose: FloatArray,
    azimuth_rad: FloatArray,
    init_state: FloatArray,
    dt_s: float,
    count: NDArray[np.int64] | None = None,
) -> FloatArray:
    """Simulate both followers for ``n`` candidate leader paths.

    Parameters
    ----------
    leader_pose : (n, T, 3) array
        Leader ``x_m, y_m, heading_rad`` at every output step.
    azimuth_rad : (n, T) array
        Commanded azimuth ``psi`` at every output step (ramped by the caller).
    init_state : (2, 4) or (n, 2, 4) array
        Followers' ``x_m, y_m, heading_rad, speed_m_s`` at ``t = 0``.
    count : (n,) int array, optional
        Steps to simulate per candidate (default all ``T``); later steps hold the last state.

    Returns
    -------
    (n, 2, T, 4) array of follower states ``x_m, y_m, heading_rad, speed_m_s``.
    """
    leader_pose = np.ascontiguousarray(leader_pose, dtype=np.float64)
    n = leader_pose.shape[0]
    slots = np.ascontiguousarray(
        slot_positions_m(leader_pose[..., :2], leader_pose[..., 2], model.distance_m, azimuth_rad)
    )
    init = np.ascontiguousarray(np.broadcast_to(init_state, (n, 2, 4)), dtype=np.float64)
    steps = np.full(n, leader_pose.shape[1], dtype=np.int64) if count is None else np.asarray(count, np.int64)
    result: FloatArray = simulate_kernel(
        slots,
        np.ascontiguousarray(leader_pose[..., :2]),
        init,
        np.ascontiguousarray(steps),
        float(dt_s),
        int(model.substeps),
        model.speed_min_m_s,
        model.speed_max_m_s,
        model.accel_max_m_s2,
        model.rmin_m,
        model.k_pos_1_s,
        model.k_radial_1_s,
        model.k_heading_1_s,
        model.speed_time_constant_s,
        int(model.preview_steps),
        model.distance_m,
    )
    return result


def initial_follower_state(
    leader_pose: FloatArray, model: FollowerModel, azimuth_rad: float, speed_m_s: float
) -> FloatArray:
    """Followers exactly in their slots, same heading and speed as the leader, ``(2, 4)``."""
    slots = slot_positions_m(np.asarray(leader_pose[:2]), np.asarray(leader_pose[2]), model.distance_m,
                             np.asarray(azimuth_rad))
    st = np.empty((2, 4))
    st[:, :2] = slots
    st[:, 2] = leader_pose[2]
    st[:, 3] = speed_m_s
    return st


@dataclass(frozen=True)
class FormationMetrics:
    """Per-step formation metrics for one trajectory set (``T`` steps, 2 followers)."""

    distance_error_m: FloatArray  # (2, T): |p_F - p_L| - d_LF
    azimuth_deg: FloatArray  # (2, T): psi measured in the leader's velocity frame
    elevation_deg: FloatArray  # (2, T): 0 in this 2-D model
    follower_separation_m: FloatArray  # (T,)


def formation_metrics(leader: FloatArray, followers: FloatArray, distance_m: float) -> FormationMetrics:
    """Metrics from leader ``(T, >=3)`` and followers ``(2, T, >=3)`` states.

    Examples
    --------
    >>> L = np.array([[0.0, 0.0, 0.0]])
    >>> F = np.array([[[0.0, 500.0, 0.0]], [[0.0, -500.0, 0.0]]])
    >>> m = formation_metrics(L, F, 500.0)
    >>> float(m.distance_error_m.max()), np.round(m.azimuth_deg, 6).ravel().tolist()
    (0.0, [90.0, 90.0])
    """
    rel = followers[..., :2] - leader[None, :, :2]
    dist = np.hypot(rel[..., 0], rel[..., 1])
    c, s = np.cos(leader[:, 2]), np.sin(leader[:, 2])
    xl = rel[..., 0] * c + rel[..., 1] * s
    yl = -rel[..., 0] * s + rel[..., 1] * c
    az = np.degrees(np.arctan2(np.abs(yl), -xl))
    sep = np.hypot(*(followers[0, :, :2] - followers[1, :, :2]).T)
    return FormationMetrics(dist - distance_m, az, np.zeros_like(az), sep)


def azimuth_schedule_rad(
    psi_from_deg: float, psi_to_deg: FloatArray, n_steps: int, dt_s: float, rate_deg_s: float
) -> FloatArray:
    """Azimuth ramp from the previous to each candidate's azimuth, ``(n, n_steps)`` radians."""
    t = np.arange(n_steps) * dt_s
    delta = np.asarray(psi_to_deg, dtype=np.float64)[:, None] - psi_from_deg
    step = np.clip(delta, -rate_deg_s * t[None, :], rate_deg_s * t[None, :])
    return np.radians(psi_from_deg + step)
