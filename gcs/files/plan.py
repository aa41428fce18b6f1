"""``plan.json``: serialising a :class:`planner.search.MissionPlan` (format in the README).

The file is plain JSON, written atomically.  :class:`PlanFile` is the pydantic
model of the format; its JSON Schema is ``schemas/plan.schema.json``.
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

from pydantic import BaseModel, ConfigDict, ValidationError

from gcs.files.atomic import atomic_write_text
from gcs.geo.local_frame import GeoOrigin
from planner.search import VEHICLES, MissionPlan

FORMAT = "mts-gcs-plan"
VERSION = 1


def _num(x: float) -> float | None:
    return float(x) if math.isfinite(x) else None


class SegmentRecord(BaseModel):
    model_config = ConfigDict(extra="allow")
    index: int
    t_start_s: float
    t_end_s: float
    waypoint_m: tuple[float, float]
    final_heading_rad: float
    azimuth_deg: float
    J: float | None
    ET: float | None
    CB: float | None
    tail: float | None
    best_J_per_iteration: list[float | None]
    J_quartiles_per_iteration: list[list[float]]
    iterations_used: int
    converged_iteration: int
    n_evaluations: int
    remaining_mass_end: float
    origin: str = "optimizer"  # optimizer | relaxed | fan | lawnmower / baseline names
    backtrack: bool = False
    stall_recovery_goal_m: tuple[float, float] | None = None
    tolerances: dict[str, float] | None = None


class DetectionRecord(BaseModel):
    t_s: float
    vehicle: str
    position_m: tuple[float, float]


class BeliefRecord(BaseModel):
    nx: int
    ny: int
    values: list[list[float]]
    mass: float


class OriginRecord(BaseModel):
    """WGS84 point of the plan's local ``(0, 0)``, copied from ``scenario.geo.origin``."""

    model_config = ConfigDict(extra="forbid")
    lat_deg: float
    lon_deg: float
    alt_m: float = 0.0
    projection: str = "aeqd"


class PlanFile(BaseModel):
    """The ``plan.json`` format (version 1)."""

    model_config = ConfigDict(extra="forbid")
    format: str
    version: int
    scenario: dict[str, Any]
    optimizer: str
    seed: int | None
    dt_s: float
    vehicles: list[str]
    segments: list[SegmentRecord]
    trajectories: dict[str, list[tuple[float, float, float, float, float]]]
    grown_obstacles_m: list[list[list[float]]]
    final_belief: BeliefRecord
    detection: DetectionRecord | None
    mission_et_s: float
    duration_s: float
    remaining_mass: list[float]
    stop_reason: str = ""  # target detected | time cap reached | N segments planned | no feasible segment ...
    origin: OriginRecord | None = None  # where on Earth the local frame is (None: the scenario had no geo block)


def plan_to_dict(plan: MissionPlan) -> dict[str, Any]:
    import numpy as np

    segs = []
    for s in plan.segments:
        quart = [
            [float(v) for v in np.quantile(f, [0.0, 0.25, 0.5, 0.75, 1.0])] if len(f) else []
            for f in s.J_per_iteration
        ]
        segs.append({
            "index": s.index, "t_start_s": s.t_start_s, "t_end_s": s.t_end_s,
            "waypoint_m": list(s.waypoint_m), "final_heading_rad": s.final_heading_rad,
            "azimuth_deg": s.azimuth_deg, "J": _num(s.J), "ET": _num(s.ET), "CB": _num(s.CB),
            "tail": _num(s.tail), "best_J_per_iteration": [_num(v) for v in s.best_J_per_iteration],
            "J_quartiles_per_iteration": quart, "iterations_used": s.iterations_used,
            "converged_iteration": s.converged_iteration, "n_evaluations": s.n_evaluations,
            "remaining_mass_end": s.remaining_mass_end,
            "origin": s.origin, "backtrack": s.backtrack,
            "stall_recovery_goal_m": None if s.stall_recovery_goal_m is None else list(s.stall_recovery_goal_m),
            "tolerances": s.tolerances,
        })
    fb = plan.final_belief
    det = plan.detection
    return {
        "format": FORMAT,
        "version": VERSION,
        "scenario": plan.scenario.model_dump(mode="json"),
        "optimizer": plan.optimizer,
        "seed": plan.seed,
        "dt_s": plan.dt_s,
        "vehicles": list(VEHICLES),
        "segments": segs,
        "trajectories": {k: np.round(v, 4).tolist() for k, v in plan.trajectories.items()},
        "grown_obstacles_m": plan.grown_obstacles_m,
        "final_belief": {"nx": fb.nx, "ny": fb.ny, "values": fb.cells().tolist(), "mass": fb.mass},
        "detection": None if det is None else {"t_s": det.t_s, "vehicle": det.vehicle,
                                               "position_m": list(det.position_m)},
        "mission_et_s": plan.mission_et_s,
        "duration_s": plan.duration_s,
        "remaining_mass": np.round(plan.remaining_mass, 8).tolist(),
        "stop_reason": plan.stop_reason,
        "origin": None if plan.scenario.geo is None else {**plan.scenario.geo.origin.model_dump(),
                                                          "projection": plan.scenario.geo.projection},
    }


def write_plan(plan: MissionPlan, path: str | Path) -> None:
    """Write ``plan.json`` atomically."""
    d = plan_to_dict(plan)
    PlanFile.model_validate(d)
    atomic_write_text(path, json.dumps(d, separators=(",", ":")) + "\n")


def read_plan(path: str | Path) -> dict[str, Any]:
    """Read and validate a ``plan.json``; returns the dict (consumers use it as is)."""
    p = Path(path)
    try:
        d = json.loads(p.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise ValueError(f"{p}: file not found") from None
    except json.JSONDecodeError as exc:
        raise ValueError(f"{p}: invalid JSON at line {exc.lineno}: {exc.msg}") from None
    if not isinstance(d, dict) or d.get("format") != FORMAT:
        got = d.get("format") if isinstance(d, dict) else type(d).__name__
        raise ValueError(f"{p}: format: expected {FORMAT!r}, got {got!r}")
    if d.get("version") != VERSION:
        raise ValueError(f"{p}: version: expected {VERSION}, got {d.get('version')!r}")
    try:
        PlanFile.model_validate(d)
    except ValidationError as exc:
        raise ValueError(f"{p}: {validation_text(exc)}") from None
    return d


def validation_text(exc: ValidationError) -> str:
    """The first error of a pydantic ``exc`` as one line ``field.path: what`` (no dump, no URL).

    Examples
    --------
    >>> try:
    ...     DetectionRecord.model_validate({"t_s": 1.0, "vehicle": "leader"})
    ... except ValidationError as e:
    ...     validation_text(e)
    'position_m: missing'
    """
    errors = exc.errors(include_url=False)
    if not errors:
        return str(exc).splitlines()[0]
    first = errors[0]
    loc = ".".join(str(part) for part in first.get("loc", ())) or "top level"
    what = "missing" if first.get("type") == "missing" else str(first.get("msg", "invalid")).lower()
    more = f" (and {len(errors) - 1} more problems)" if len(errors) > 1 else ""
    return f"{loc}: {what}{more}"


def plan_origin(d: dict[str, Any], where: str = "plan.json") -> GeoOrigin | None:
    """The origin a plan dict records (top-level ``origin``, else ``scenario.geo.origin``), or ``None``.

    Raises
    ------
    ValueError
        When the two records disagree (a hand-edited file).
    """
    from gcs.geo.origin import OriginError, origin_from_dict, resolve_origin

    top = d.get("origin")
    mine = None if top is None else GeoOrigin(top["lat_deg"], top["lon_deg"], top.get("alt_m", 0.0))
    echo = origin_from_dict(d.get("scenario"), where)
    if mine is not None and echo is not None:
        try:
            resolve_origin(echo, mine, f"{where} scenario")
        except OriginError:
            raise OriginError(f"{where}: origin and scenario.geo.origin disagree; fix the file") from None
    return mine or echo


def plan_json_schema() -> dict[str, Any]:
    return PlanFile.model_json_schema()
