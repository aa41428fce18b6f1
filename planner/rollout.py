"""Fused rollout of candidate segments: the evaluation hot path, one numba pass per candidate.

For each candidate the kernel walks the segment's time steps once and, at
every step, samples the leader's Dubins path (continued straight for the
escape check after its end), ramps the azimuth, places the Eq. 5 slots,
advances both followers (:func:`planner.formation.follower_output_step`),
tests Eqs. 17-18 and the area bound (:func:`planner.constraints.check_step`)
and marks what the three sensor disks see for ET (Eq. 6,
:func:`planner.cost.observe_disk`).  Nothing of size ``(n, T)`` is built.

With ``early_exit`` a candidate stops at its first violated step: its cost is
never needed (infeasible candidates get ``F = +inf``), and most random ants of
a segment are infeasible within their first turn.  With ``store`` the kernel
writes the leader's and followers' states and the azimuth of every step
instead, which is what :meth:`planner.problem.SegmentProblem.simulate` returns;
both modes share the same per-step functions, so the plan that is flown is the
one that was evaluated.

The per-step functions are the ones the separate reference kernels
(``simulate_followers``, ``check_candidates``, ``expected_detection_time``)
call, and ``tests/test_rollout.py`` checks the fused result against them.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numba
import numpy as np
from numpy.typing import NDArray

from planner.constraints import ConstraintLimits, check_step
from planner.cost import observe_disk
from planner.dubins import DubinsPaths
from planner.formation import FollowerModel, follower_output_step
from planner.obstacles import ObstacleField

FloatArray = NDArray[np.float64]
_DEG = math.pi / 180.0


@dataclass(frozen=True)
class Rollout:
    """What the fused kernel returns for ``n`` candidates (arrays ``(n,)`` unless noted).

    ``bw_m`` (the swath sum of Eq. 8), ``gain`` (``sum_p b_p (T - t_p)``) and
    ``observed`` are only complete for candidates that were not stopped early
    (``feasible`` or ``early_exit=False``).
    """

    infeasible: NDArray[np.bool_]
    bw_m: FloatArray
    gain: FloatArray
    observed: FloatArray
    end_pose: FloatArray  # (n, 3) leader x_m, y_m, heading_rad at the segment's last step
    leader: FloatArray | None = None  # (n, T, 3) with store
    followers: FloatArray | None = None  # (n, 2, T, 4) with store
    azimuth_rad: FloatArray | None = None  # (n, T) with store


@numba.njit(cache=True)  # type: ignore[untyped-decorator,unused-ignore]
def _advance(x: float, y: float, h: float, k: float, ds: float) -> tuple[float, float, float]:
    """Constant curvature ``k`` for arclength ``ds`` (chord form, as ``planner.dubins``)."""
    half = 0.5 * k * ds
    ratio = math.sin(half) / half if half != 0.0 else 1.0
    chord = ds * ratio
    mid = h + half
    return x + chord * math.cos(mid), y + chord * math.sin(mid), mid + half


@numba.njit(cache=True)  # type: ignore[untyped-decorator,unused-ignore]
def _wrap(a: float) -> float:
    """``(-pi, pi]``, the formula of ``planner.dubins.wrap_angle_rad``."""
    two_pi = 2.0 * math.pi
    m = (math.pi - a) % two_pi
    w = math.pi - m
    return w + two_pi if w <= -math.pi else w


@numba.njit(cache=True)  # type: ignore[untyped-decorator,unused-ignore]
def _fill(
    lead: Any, trig: Any, slot: Any, az: Any, lo: int, hi: int, px: Any, py: Any, ph: Any, ps: Any, pk: Any,
    last: int, total_len: float, cnt: int, step: float, psi_from: float, psi_to: float, rate: float,
    dt: float, d: float,
) -> None:
    """Leader pose (and the cosine and sine of its heading), azimuth and both slots of steps ``lo .. hi - 1``."""
    a_prev = math.nan
    lx = 0.0
    ly = 0.0
    for k in range(lo, hi):
        s = min(k, cnt - 1) * step
        s = min(max(s, 0.0), total_len)
        piece = (1 if s >= ps[1] else 0) + (1 if s >= ps[2] else 0)
        piece = min(piece, last)
        x, y, h = _advance(px[piece], py[piece], ph[piece], pk[piece], s - ps[piece])
        h = _wrap(h)
        beyond = max(k - (cnt - 1), 0) * step
        x += beyond * math.cos(h)
        y += beyond * math.sin(h)
        lead[k, 0] = x
        lead[k, 1] = y
        lead[k, 2] = h
        lim = rate * (k * dt)
        a = (psi_from + min(max(psi_to - psi_from, -lim), lim)) * _DEG
        az[k] = a
        c = math.cos(h)
        sn = math.sin(h)
        trig[k, 0] = c
        trig[k, 1] = sn
        if a != a_prev:  # constant once the ramp is done
            lx = -d * math.cos(a)
            ly = d * math.sin(a)
            a_prev = a
        slot[k, 0, 0] = x + c * lx - sn * 1.0 * ly
        slot[k, 0, 1] = y + sn * lx + c * 1.0 * ly
        slot[k, 1, 0] = x + c * lx - sn * -1.0 * ly
        slot[k, 1, 1] = y + sn * lx + c * -1.0 * ly


@numba.njit(cache=True)  # type: ignore[untyped-decorator,unused-ignore]
def _rollout_kernel(
    start: Any, kap: Any, lengths: Any, count: Any, n_total: int, n_esc: int, step: float,
    psi_from: float, psi_to: Any, rate: float, dt: float,
    init: Any, fp: Any, substeps: int, preview: int,
    raster: Any, cp: Any,
    values: Any, dx: float, dy: float, horizon: int, radius: float,
    do_et: bool, early_exit: bool, store: bool,
    out_leader: Any, out_followers: Any, out_az: Any,
) -> Any:
    n = count.shape[0]
    vmin, vmax, amax, rmin, kp, kr, kchi, tau_v, dist = fp[0], fp[1], fp[2], fp[3], fp[4], fp[5], fp[6], fp[7], fp[8]
    res, width, height, d, dtol, azlo, azhi, minsep, rs = cp[0], cp[1], cp[2], cp[3], cp[4], cp[5], cp[6], cp[7], cp[8]
    rows, cols = values.shape
    seen = np.zeros(rows * cols, dtype=np.bool_)
    touched = np.empty(rows * cols, dtype=np.int64)  # each point is marked once per candidate
    lead = np.empty((n_total, 3))
    trig = np.empty((n_total, 2))
    slot = np.empty((n_total, 2, 2))
    az = np.empty(n_total)
    px = np.empty(3)
    py = np.empty(3)
    ph = np.empty(3)
    ps = np.empty(3)
    fs = np.empty((2, 4))
    bad = np.zeros(n, dtype=np.bool_)
    bw = np.zeros(n)
    gain = np.zeros(n)
    observed = np.zeros(n)
    end = np.empty((n, 3))
    for c in range(n):
        # piece starts of the Dubins path (as planner.dubins._piece_starts)
        px[0] = start[0]
        py[0] = start[1]
        ph[0] = start[2]
        ps[0] = 0.0
        for j in range(1, 3):
            px[j], py[j], ph[j] = _advance(px[j - 1], py[j - 1], ph[j - 1], kap[c, j - 1], lengths[c, j - 1])
            ps[j] = ps[j - 1] + lengths[c, j - 1]
        last = 2 if lengths[c, 2] > 0.0 else (1 if lengths[c, 1] > 0.0 else 0)
        total_len = lengths[c, 0] + lengths[c, 1] + lengths[c, 2]
        pk = kap[c]
        cnt = count[c]
        sim_count = min(cnt + n_esc, n_total)
        cost_count = min(cnt, horizon)
        filled = n_total if store else min(preview + 2, n_total)
        _fill(lead, trig, slot, az, 0, filled, px, py, ph, ps, pk, last, total_len, cnt, step, psi_from, psi_to[c],
              rate, dt, d)
        for f in range(2):
            for q in range(4):
                fs[f, q] = init[f, q]
        nt = 0
        g = 0.0
        obs = 0.0
        b = 0.0
        for t in range(sim_count):
            step_bad, step_bw = check_step(
                lead[t, 0], lead[t, 1], trig[t, 0], trig[t, 1], fs[0, 0], fs[0, 1], fs[1, 0], fs[1, 1], not bad[c],
                raster, res, width, height, d, dtol, azlo, azhi, minsep, rs,
            )
            if step_bad:
                bad[c] = True
                if early_exit:
                    break
            if t < cost_count:
                b += step_bw
                if do_et:
                    w = float(horizon - t)
                    nt, m = observe_disk(values, seen, touched, nt, lead[t, 0], lead[t, 1], radius, dx, dy)
                    g += w * m
                    obs += m
                    for f in range(2):
                        nt, m = observe_disk(values, seen, touched, nt, fs[f, 0], fs[f, 1], radius, dx, dy)
                        g += w * m
                        obs += m
            if store:
                for f in range(2):
                    for q in range(4):
                        out_followers[c, f, t, q] = fs[f, q]
            if t + 1 < sim_count:
                tp = min(t + preview, n_total - 1)
                need = max(tp, t + 1) + 1  # steps that must be filled
                if need > filled:
                    hi = min(need + 16, n_total)
                    _fill(lead, trig, slot, az, filled, hi, px, py, ph, ps, pk, last, total_len, cnt, step, psi_from,
                          psi_to[c], rate, dt, d)
                    filled = hi
                for f in range(2):
                    fs[f, 0], fs[f, 1], fs[f, 2], fs[f, 3] = follower_output_step(
                        fs[f, 0], fs[f, 1], fs[f, 2], fs[f, 3],
                        slot[t, f, 0], slot[t, f, 1], slot[t + 1, f, 0], slot[t + 1, f, 1],
                        slot[tp, f, 0], slot[tp, f, 1], tp - t,
                        lead[t, 0], lead[t, 1], lead[t + 1, 0], lead[t + 1, 1],
                        dt, substeps, vmin, vmax, amax, rmin, kp, kr, kchi, tau_v, dist,
                    )
        for i in range(nt):
            seen[touched[i]] = False
        bw[c] = b
        gain[c] = g
        observed[c] = obs
        e = max(cnt - 1, 0)
        for q in range(3):
            end[c, q] = math.nan if (early_exit and bad[c]) else lead[e, q]
        if store:
            for t in range(n_total):
                for q in range(3):
                    out_leader[c, t, q] = lead[t, q]
                out_az[c, t] = az[t]
            for t in range(sim_count, n_total):  # followers hold their last state
                for f in range(2):
                    for q in range(4):
                        out_followers[c, f, t, q] = fs[f, q]
    return bad, bw, gain, observed, end


def rollout(
    paths: DubinsPaths,
    count: NDArray[np.int64],
    n_total: int,
    escape_steps: int,
    step_m: float,
    azimuth_from_deg: float,
    azimuth_to_deg: FloatArray,
    azimuth_rate_deg_s: float,
    dt_s: float,
    followers0: FloatArray,
    model: FollowerModel,
    obstacles: ObstacleField,
    limits: ConstraintLimits,
    belief_values: FloatArray | None = None,
    spacing_m: tuple[float, float] = (1.0, 1.0),
    horizon_steps: int = 0,
    early_exit: bool = False,
    store: bool = False,
) -> Rollout:
    """Roll out ``n`` candidates from one fleet state (see the module docstring).

    Parameters
    ----------
    paths : the leader's Dubins paths (one start pose for all).
    count : (n,) steps of each segment (its last step is the segment's end), ``<= n_total - escape_steps``.
    n_total : steps of the output arrays (segment steps plus ``escape_steps``).
    escape_steps : steps of the straight continuation that are simulated and checked after each end.
    step_m : leader's arclength per step (``V dt``).
    azimuth_from_deg, azimuth_to_deg, azimuth_rate_deg_s : azimuth ramp (``azimuth_schedule_rad``).
    followers0 : (2, 4) followers' ``x_m, y_m, heading_rad, speed_m_s`` at the first step.
    belief_values : belief sample points for ET (``None``: no ET; ``gain``/``observed`` are 0).
    horizon_steps : ET horizon; costed steps are ``min(count, horizon_steps)``.
    early_exit : stop each candidate at its first violated step.
    store : also return every step's states (for plans; ``T = n_total``).
    """
    n = len(paths)
    count = np.ascontiguousarray(count, dtype=np.int64)
    if count.shape != (n,):
        raise ValueError(f"count must have shape ({n},), got {count.shape}")
    if n and (count.min() < 1 or count.max() + escape_steps > n_total):
        raise ValueError(f"count must lie in [1, n_total - escape_steps = {n_total - escape_steps}]")
    fp = np.array([model.speed_min_m_s, model.speed_max_m_s, model.accel_max_m_s2, model.rmin_m,
                   model.k_pos_1_s, model.k_radial_1_s, model.k_heading_1_s, model.speed_time_constant_s,
                   model.distance_m])
    cp = np.array([obstacles.resolution_m, obstacles.width_m, obstacles.height_m, limits.distance_m,
                   limits.distance_tolerance_m, limits.azimuth_min_deg, limits.azimuth_max_deg,
                   limits.min_separation_m, limits.sensor_radius_m])
    do_et = belief_values is not None
    values = np.ascontiguousarray(belief_values if belief_values is not None else np.zeros((1, 1)), np.float64)
    shape_l, shape_f, shape_a = ((n, n_total, 3), (n, 2, n_total, 4), (n, n_total)) if store else \
        ((0, 0, 3), (0, 2, 0, 4), (0, 0))
    out_l, out_f, out_a = np.empty(shape_l), np.empty(shape_f), np.empty(shape_a)
    bad, bw, gain, observed, end = _rollout_kernel(
        np.ascontiguousarray(paths.start[0] if n else np.zeros(3), dtype=np.float64),
        np.ascontiguousarray(paths.curvature_per_m), np.ascontiguousarray(paths.lengths_m), count,
        int(n_total), int(escape_steps), float(step_m),
        float(azimuth_from_deg), np.ascontiguousarray(azimuth_to_deg, dtype=np.float64),
        float(azimuth_rate_deg_s), float(dt_s),
        np.ascontiguousarray(followers0, dtype=np.float64), fp, int(model.substeps), int(model.preview_steps),
        obstacles.raster, cp,
        values, float(spacing_m[0]), float(spacing_m[1]), int(horizon_steps), float(limits.sensor_radius_m),
        do_et, bool(early_exit), bool(store),
        out_l, out_f, out_a,
    )
    return Rollout(
        infeasible=np.asarray(bad, dtype=bool), bw_m=np.asarray(bw), gain=np.asarray(gain),
        observed=np.asarray(observed), end_pose=np.asarray(end),
        leader=out_l if store else None, followers=out_f if store else None, azimuth_rad=out_a if store else None,
    )
