"""Fused rollout of candidate segments: the evaluation hot path, one numba pass per candidate.

For each candidate the kernel walks the segment's time steps once and, at
every step, samples the leader's Dubins path (continued straight for the
escape check after its end), ramps the azimuth, places the Eq. 5 slots,
advances both followers (:func:`planner.kernels.follower_output_step`),
tests Eqs. 17-18 and the area bound (:func:`planner.kernels.check_step`)
and marks what the three sensor disks see for ET (Eq. 6,
:func:`planner.kernels.observe_disk`).  Nothing of size ``(n, T)`` is built.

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

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from planner.constraints import ConstraintLimits
from planner.dubins import DubinsPaths
from planner.formation import FollowerModel
from planner.kernels import rollout_kernel
from planner.obstacles import ObstacleField

FloatArray = NDArray[np.float64]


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
    bad, bw, gain, observed, end = rollout_kernel(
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
