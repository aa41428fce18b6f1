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

import math
from dataclasses import dataclass
from typing import Any

import numba
import numpy as np
from numpy.typing import NDArray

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


@numba.njit(cache=True, fastmath=False)  # type: ignore[untyped-decorator,unused-ignore]
def follower_output_step(
    x: float, y: float, chi: float, v: float,
    sx0: float, sy0: float, sx1: float, sy1: float, sxp: float, syp: float, ahead: int,
    lx0: float, ly0: float, lx1: float, ly1: float,
    dt: float, substeps: int, vmin: float, vmax: float, amax: float, rmin: float,
    kp: float, kr: float, kchi: float, tau_v: float, dist: float,
) -> tuple[float, float, float, float]:
    """One output step ``dt`` of one follower (``substeps`` Euler steps), numba.

    ``(sx0, sy0)``/``(sx1, sy1)``: its slot now and one step later; ``(sxp,
    syp)`` the slot ``ahead`` steps later (preview feed-forward, used when
    ``ahead > 1``); ``(lx0, ly0)``/``(lx1, ly1)``: the leader now and one step
    later.  Returns the new ``x, y, chi, V`` (``chi`` wrapped to ``(-pi, pi]``).
    Shared by :func:`simulate_followers` and the fused evaluation
    (:mod:`planner.rollout`), so both give the same numbers.
    """
    h = dt / substeps
    vsx = (sx1 - sx0) / dt
    vsy = (sy1 - sy0) / dt
    # preview feed-forward: mean slot velocity over the next `ahead` steps
    if ahead > 1:
        fvx = (sxp - sx0) / (dt * ahead)
        fvy = (syp - sy0) / (dt * ahead)
    else:
        fvx = vsx
        fvy = vsy
    vlx = (lx1 - lx0) / dt
    vly = (ly1 - ly0) / dt
    for k in range(substeps):
        tau = k * h
        ex = sx0 + vsx * tau - x
        ey = sy0 + vsy * tau - y
        # radial error w.r.t. the leader: distance d_LF has priority over azimuth
        rx = x - (lx0 + vlx * tau)
        ry = y - (ly0 + vly * tau)
        rn = math.sqrt(rx * rx + ry * ry) + 1e-9
        er = dist - rn
        vdx = 0.5 * (vsx + fvx) + kp * ex + kr * er * rx / rn
        vdy = 0.5 * (vsy + fvy) + kp * ey + kr * er * ry / rn
        vcmd = math.sqrt(vdx * vdx + vdy * vdy)
        if vcmd < vmin:
            vcmd = vmin
        elif vcmd > vmax:
            vcmd = vmax
        chicmd = math.atan2(vdy, vdx)
        err = chicmd - chi
        while err > math.pi:
            err -= 2.0 * math.pi
        while err < -math.pi:
            err += 2.0 * math.pi
        rate = kchi * err
        rlim = v / rmin  # Eq. 3 with the follower's own speed
        if rate > rlim:
            rate = rlim
        elif rate < -rlim:
            rate = -rlim
        acc = (vcmd - v) / tau_v
        if acc > amax:
            acc = amax
        elif acc < -amax:
            acc = -amax
        x += v * math.cos(chi) * h
        y += v * math.sin(chi) * h
        chi += rate * h
        v += acc * h
        if v < vmin:
            v = vmin
        elif v > vmax:
            v = vmax
    while chi > math.pi:
        chi -= 2.0 * math.pi
    while chi <= -math.pi:
        chi += 2.0 * math.pi
    return x, y, chi, v


@numba.njit(cache=True, fastmath=False)  # type: ignore[untyped-decorator,unused-ignore]
def _simulate_kernel(
    slot: Any,  # (n, T, 2, 2) slot positions at output steps
    leader: Any,  # (n, T, 2) leader positions at output steps
    init: Any,  # (n, 2, 4) follower state at t=0: x, y, chi, V
    count: Any,  # (n,) steps to simulate; later steps repeat the last state
    dt: float,
    substeps: int,
    vmin: float,
    vmax: float,
    amax: float,
    rmin: float,
    kp: float,
    kr: float,
    kchi: float,
    tau_v: float,
    preview: int,
    dist: float,
) -> Any:
    n, nt = slot.shape[0], slot.shape[1]
    out = np.empty((n, 2, nt, 4))
    for c in range(n):
        for f in range(2):
            x = init[c, f, 0]
            y = init[c, f, 1]
            chi = init[c, f, 2]
            v = init[c, f, 3]
            out[c, f, 0, 0] = x
            out[c, f, 0, 1] = y
            out[c, f, 0, 2] = chi
            out[c, f, 0, 3] = v
            for t in range(nt - 1):
                if t + 1 < count[c]:
                    tp = min(t + preview, nt - 1)
                    x, y, chi, v = follower_output_step(
                        x, y, chi, v,
                        slot[c, t, f, 0], slot[c, t, f, 1], slot[c, t + 1, f, 0], slot[c, t + 1, f, 1],
                        slot[c, tp, f, 0], slot[c, tp, f, 1], tp - t,
                        leader[c, t, 0], leader[c, t, 1], leader[c, t + 1, 0], leader[c, t + 1, 1],
                        dt, substeps, vmin, vmax, amax, rmin, kp, kr, kchi, tau_v, dist,
                    )
                out[c, f, t + 1, 0] = x
                out[c, f, t + 1, 1] = y
                out[c, f, t + 1, 2] = chi
                out[c, f, t + 1, 3] = v
    return out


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
    result: FloatArray = _simulate_kernel(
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
