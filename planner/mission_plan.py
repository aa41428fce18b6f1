"""The plan types :func:`planner.search.plan_mission` returns, and how a mission's segments are put together.

Kept apart from the receding-horizon loop (:mod:`planner.search`) because every
planner returns them - the lawnmower, the IAMSAR baselines, the sweep hand-over -
and the GCS reads them (``plan.json``, the closed loop's segments): a module
they can all import without importing the loop.  Pure: no I/O.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from planner.belief import BeliefGrid
from planner.cost import expected_detection_time, remaining_mass_curve
from planner.problem import FleetState, MissionContext
from planner.scenario import Scenario

FloatArray = NDArray[np.float64]
VEHICLES = ("leader", "follower_1", "follower_2")


@dataclass(frozen=True)
class Detection:
    t_s: float
    vehicle: str
    position_m: tuple[float, float]


@dataclass(frozen=True)
class SegmentPlan:
    """One planned segment; trajectories are rows ``[t_s, x_m, y_m, heading_rad, speed_m_s]``."""

    index: int
    t_start_s: float
    t_end_s: float
    waypoint_m: tuple[float, float]
    final_heading_rad: float
    azimuth_deg: float
    J: float
    ET: float
    CB: float
    tail: float
    best_J_per_iteration: tuple[float, ...]
    J_per_iteration: tuple[FloatArray, ...]
    iterations_used: int
    converged_iteration: int
    n_evaluations: int
    trajectories: dict[str, FloatArray]
    remaining_mass_end: float
    # "optimizer", "relaxed" (re-plan, wider tolerances), "fan" (last resort), "grid" (the start grid won)
    origin: str = "optimizer"
    backtrack: bool = False  # re-chosen among its optimiser's other candidates after a dead end
    stall_recovery_goal_m: tuple[float, float] | None = None  # planned toward this point (planner.stall)
    tolerances: dict[str, float] | None = None  # azimuth_deg, distance_m, waypoint_min_m used


@dataclass(frozen=True)
class MissionPlan:
    """A whole planned mission (what ``plan.json`` serialises)."""

    scenario: Scenario
    optimizer: str
    seed: int | None
    dt_s: float
    segments: tuple[SegmentPlan, ...]
    trajectories: dict[str, FloatArray]  # name -> (T, 5)
    initial_belief: BeliefGrid
    final_belief: BeliefGrid
    detection: Detection | None
    mission_et_s: float
    remaining_mass: FloatArray  # (T,) remaining mass after each step, predicted
    grown_obstacles_m: list[list[list[float]]]
    stop_reason: str = ""

    @property
    def duration_s(self) -> float:
        return float(self.trajectories["leader"][-1, 0])


@dataclass(frozen=True)
class SegmentStep:
    """One planned segment and what follows from it."""

    segment: SegmentPlan
    belief: BeliefGrid  # after this segment's coverage (line 24)
    detection: Detection | None
    next_state: FleetState  # where the formation is at the segment's end



def first_detection(
    trajectories: dict[str, FloatArray], target_xy_m: tuple[float, float], sensor_radius_m: float
) -> tuple[int, str] | None:
    """Index of the first row where any vehicle has the target inside its disk."""
    best: tuple[int, str] | None = None
    for name, tr in trajectories.items():
        d = np.hypot(tr[:, 1] - target_xy_m[0], tr[:, 2] - target_xy_m[1])
        hit = np.flatnonzero(d <= sensor_radius_m)
        if hit.size and (best is None or hit[0] < best[0]):
            best = (int(hit[0]), name)
    return best



def concat_trajectories(segments: list[SegmentPlan]) -> dict[str, FloatArray]:
    """Whole-mission trajectories; each segment's first row repeats the previous end and is dropped."""
    out: dict[str, FloatArray] = {}
    for name in VEHICLES:
        parts = [s.trajectories[name] if i == 0 else s.trajectories[name][1:] for i, s in enumerate(segments)]
        out[name] = np.concatenate(parts) if parts else np.empty((0, 5))
    return out


def mission_positions(trajectories: dict[str, FloatArray]) -> FloatArray:
    """``(U, T, 2)`` positions of all vehicles (equal-length trajectories)."""
    return np.stack([trajectories[n][:, 1:3] for n in VEHICLES])


def mission_expected_time_s(
    belief0: BeliefGrid, trajectories: dict[str, FloatArray], sensor_radius_m: float, dt_s: float,
    horizon_steps: int | None = None,
) -> float:
    """Eq. 6 over the whole mission (or a longer common horizon, holding the mass after the end)."""
    pos = mission_positions(trajectories)
    t = pos.shape[1]
    h = t if horizon_steps is None else max(horizon_steps, t)
    et, _ = expected_detection_time(
        belief0.values, belief0.spacing_m, pos[None], np.array([t]), h, sensor_radius_m, dt_s
    )
    return float(et[0])


def assemble_plan(
    scenario: Scenario,
    optimizer: str,
    seed: int | None,
    ctx: MissionContext,
    belief0: BeliefGrid,
    belief: BeliefGrid,
    segments: list[SegmentPlan],
    detection: Detection | None,
    stop_reason: str = "",
) -> MissionPlan:
    trajs = concat_trajectories(segments)
    rs = ctx.sensor_radius_m
    return MissionPlan(
        scenario=scenario,
        optimizer=optimizer,
        seed=seed,
        dt_s=ctx.dt_s,
        segments=tuple(segments),
        trajectories=trajs,
        initial_belief=belief0,
        final_belief=belief,
        detection=detection,
        mission_et_s=mission_expected_time_s(belief0, trajs, rs, ctx.dt_s),
        remaining_mass=remaining_mass_curve(belief0.values, belief0.spacing_m, mission_positions(trajs), rs),
        grown_obstacles_m=ctx.obstacles.grown_rings_m(),
        stop_reason=stop_reason,
    )
