"""Missions and fence straight from a ``plan.json`` (format ``mts-gcs-plan`` version 1).

Reads the plan's vehicles, trajectories, segments and scenario, checking each field it
uses (a plan is a file: a wrong one is refused naming the field, e.g.
``plan.trajectories.leader``), and hands them to :mod:`gcs.mission.build` and
:mod:`gcs.mission.fence`: full missions for ``mts-gcs upload``, and the missions of
consecutive segments the closed loop uploads one window at a time.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any

from gcs.geo.local_frame import LocalFrame
from gcs.mission.build import build_vehicle_mission
from gcs.mission.fence import build_fence
from gcs.mission.options import MissionOptions
from gcs.mission.placement import FloatArray, validate_samples
from gcs.protocol.items import MissionItemInt

__all__ = ["build_mission_for_segments", "fence_from_plan", "missions_from_plan"]


def _field(mapping: Mapping[str, Any], key: str, path: str) -> Any:
    if not isinstance(mapping, Mapping):
        raise ValueError(f"{path}: expected an object, got {type(mapping).__name__}")
    if key not in mapping:
        raise ValueError(f"{path}.{key}: missing" if path else f"{key}: missing")
    return mapping[key]


def _check_plan(plan: Mapping[str, Any]) -> None:
    if not isinstance(plan, Mapping):
        raise ValueError(f"plan: expected a dict, got {type(plan).__name__}")
    fmt = _field(plan, "format", "plan")
    if fmt != "mts-gcs-plan":
        raise ValueError(f"plan.format: expected 'mts-gcs-plan', got {fmt!r}")
    version = _field(plan, "version", "plan")
    if version != 1:
        raise ValueError(f"plan.version: expected 1, got {version!r}")


def _trajectory(plan: Mapping[str, Any], vehicle: str) -> FloatArray:
    _check_plan(plan)
    vehicles = _field(plan, "vehicles", "plan")
    if not isinstance(vehicles, Sequence) or vehicle not in vehicles:
        raise ValueError(f"vehicle: {vehicle!r} is not in plan.vehicles {vehicles!r}")
    trajectories = _field(plan, "trajectories", "plan")
    rows = _field(trajectories, vehicle, "plan.trajectories")
    return validate_samples(rows, name=f"plan.trajectories.{vehicle}")


def build_mission_for_segments(
    plan: Mapping[str, Any],
    vehicle: str,
    segment_indices: Sequence[int],
    frame: LocalFrame,
    opts: MissionOptions,
    *,
    include_takeoff: bool | None = None,
    final_loiter: bool = True,
    last_commanded_speed_m_s: float | None = None,
) -> list[MissionItemInt]:
    """Mission for consecutive plan segments of one vehicle (closed-loop upload).

    The vehicle's trajectory is cut to ``[t_start_s, t_end_s]`` of the first
    and last segment given.  Home is the vehicle's first planned sample (the
    same for every upload).  ``include_takeoff=None`` means "only when the
    first segment is segment 0".

    Raises
    ------
    ValueError
        If the plan is malformed, the vehicle unknown, the indices empty, not
        consecutive ascending or out of range, or the slice has < 2 samples.
    """
    full = _trajectory(plan, vehicle)
    segments = _field(plan, "segments", "plan")
    if not isinstance(segments, Sequence) or not segments:
        raise ValueError("plan.segments: expected a non-empty list")
    idx = [int(i) for i in segment_indices]
    if not idx:
        raise ValueError("segment_indices: expected at least one segment index")
    if any(b != a + 1 for a, b in zip(idx, idx[1:], strict=False)):
        raise ValueError(f"segment_indices: expected consecutive ascending indices, got {idx}")
    if idx[0] < 0 or idx[-1] >= len(segments):
        raise ValueError(f"segment_indices: expected indices in [0, {len(segments) - 1}], got {idx}")
    t0 = float(_field(segments[idx[0]], "t_start_s", f"plan.segments[{idx[0]}]"))
    t1 = float(_field(segments[idx[-1]], "t_end_s", f"plan.segments[{idx[-1]}]"))
    if not (math.isfinite(t0) and math.isfinite(t1) and t1 > t0):
        raise ValueError(f"plan.segments: expected t_start_s < t_end_s, got [{t0}, {t1}]")
    eps = 1e-9 * max(1.0, abs(t1))
    mask = (full[:, 0] >= t0 - eps) & (full[:, 0] <= t1 + eps)
    part = full[mask]
    if part.shape[0] < 2:
        raise ValueError(
            f"plan.trajectories.{vehicle}: fewer than 2 samples in [{t0}, {t1}] s for segments {idx}"
        )
    return build_vehicle_mission(
        part,
        frame,
        opts,
        home_m=(float(full[0, 1]), float(full[0, 2])),
        include_takeoff=(idx[0] == 0) if include_takeoff is None else include_takeoff,
        final_loiter=final_loiter,
        last_commanded_speed_m_s=last_commanded_speed_m_s,
    )


def missions_from_plan(
    plan: Mapping[str, Any], frame: LocalFrame, opts: MissionOptions
) -> dict[str, list[MissionItemInt]]:
    """Full missions (home, takeoff, trajectory, loiter) for every vehicle of a plan.

    Returns
    -------
    dict of str to list of MissionItemInt
        Keyed by vehicle name, in ``plan["vehicles"]`` order.
    """
    _check_plan(plan)
    vehicles = _field(plan, "vehicles", "plan")
    if not isinstance(vehicles, Sequence) or isinstance(vehicles, str) or not vehicles:
        raise ValueError("plan.vehicles: expected a non-empty list of vehicle names")
    return {str(v): build_vehicle_mission(_trajectory(plan, str(v)), frame, opts) for v in vehicles}


def fence_from_plan(plan: Mapping[str, Any], frame: LocalFrame) -> list[MissionItemInt]:
    """:func:`build_fence` from ``plan["scenario"]["area"]`` and ``plan["grown_obstacles_m"]``."""
    _check_plan(plan)
    area = _field(_field(plan, "scenario", "plan"), "area", "plan.scenario")
    width = _field(area, "width_m", "plan.scenario.area")
    height = _field(area, "height_m", "plan.scenario.area")
    grown = plan.get("grown_obstacles_m", [])
    return build_fence(width, height, grown, frame, area.get("polygon_m"))  # a drawn area: its polygon
