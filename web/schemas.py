"""Request and response models of the REST API (one per direction, as the FastAPI template)."""

from __future__ import annotations

from typing import Annotated, Any, Literal

from pydantic import BaseModel, ConfigDict, Field

from planner.optim import OptimizerName

Seed = Annotated[int, Field(ge=0, le=2**32 - 1, description="random seed (same seed, same plan)")]
Id = Annotated[str, Field(min_length=1, max_length=128)]


class _In(BaseModel):
    model_config = ConfigDict(extra="forbid")


# ---------------------------------------------------------------- scenarios
class AreaPublic(BaseModel):
    width_m: float
    height_m: float
    nx: int
    ny: int


class ScenarioPublic(BaseModel):
    id: str
    name: str
    description: str
    source: Literal["shipped", "uploaded"]
    stop_mode: str
    has_target: bool
    area: AreaPublic


class ScenarioDetail(ScenarioPublic):
    scenario: dict[str, Any] = Field(description="the validated scenario (scenario.schema.json)")


class ScenariosPublic(BaseModel):
    scenarios: list[ScenarioPublic]


class ScenarioValid(BaseModel):
    valid: bool
    id: str = Field(description="the id it would get")
    name: str


class BeliefPublic(BaseModel):
    source: Literal["prior", "run"]
    scenario_id: str
    run_id: str | None
    nx: int
    ny: int
    width_m: float
    height_m: float
    cells: list[list[float]] = Field(description="ny rows (row 0 south) of nx cells")
    mass: float = Field(description="remaining probability mass")
    scale: float = Field(description="largest prior cell (a fixed colour scale)")
    mass_history: list[list[float]] = Field(default_factory=list, description="[plan_time_s, mass] rows")
    version: int = 0


class ScenarioMap(BaseModel):
    id: str
    name: str
    width_m: float
    height_m: float
    nx: int
    ny: int
    sensor_radius_m: float
    formation_distance_m: float
    obstacles: list[dict[str, Any]]
    grown_obstacles_m: list[list[list[float]]]
    geofence_m: list[list[float]]
    start: dict[str, float]
    prior: BeliefPublic
    geo: dict[str, Any] | None = Field(None, description="local metres -> WGS84 cubic fit for the map "
                                                         "(web/geo_view.py); null when it has no origin")


# ---------------------------------------------------------------- plans
class PlanCreate(_In):
    scenario_id: Id
    optimizer: Literal[OptimizerName, "lawnmower", "expanding-square", "sector"] = "acor"
    seed: Seed = 1


class SegmentSummary(BaseModel):
    index: int
    t_start_s: float
    t_end_s: float
    J: float | None
    ET: float | None
    CB: float | None
    azimuth_deg: float | None
    iterations_used: int
    converged_iteration: int
    best_J_per_iteration: list[float | None]
    remaining_mass_end: float | None


class PlanProgress(BaseModel):
    segments_done: int
    segment: int | None = Field(description="index of the last planned segment")
    iteration: int | None = Field(description="iterations the last segment used (no per-iteration callback yet)")
    best_J: float | None
    J: float | None
    ET: float | None
    CB: float | None
    remaining_mass: float | None


class PlanPublic(BaseModel):
    id: str
    scenario_id: str
    optimizer: str
    seed: int
    status: Literal["queued", "running", "done", "failed", "cancelled"]
    created_s: float
    started_s: float | None
    finished_s: float | None
    error: str | None
    stop_reason: str | None
    progress: PlanProgress
    segments: list[SegmentSummary]
    result_url: str | None


class PlansPublic(BaseModel):
    plans: list[PlanPublic]


# ---------------------------------------------------------------- missions
class MissionUploadCreate(_In):
    plan_id: Id
    fence: bool = Field(False, description="also upload the geofence (area inclusion, grown obstacles exclusion)")


class VehicleUploadPublic(BaseModel):
    vehicle: str
    status: Literal["pending", "uploading", "done", "failed"]
    progress: float
    items: int
    fence_items: int
    detail: str


class MissionUploadPublic(BaseModel):
    id: str
    plan_id: str
    fence: bool
    status: Literal["running", "done", "failed"]
    created_s: float
    finished_s: float | None
    error: str | None
    vehicles: list[VehicleUploadPublic]


class MissionUploadsPublic(BaseModel):
    uploads: list[MissionUploadPublic]


class MissionItemPublic(BaseModel):
    seq: int
    frame: int
    command: int
    command_name: str
    current: int
    autocontinue: int
    param1: float | None
    param2: float | None
    param3: float | None
    param4: float | None
    x: int
    y: int
    z: float | None
    lat_deg: float | None
    lon_deg: float | None


class OnboardMission(BaseModel):
    vehicle: str
    kind: str
    count: int
    items: list[MissionItemPublic]


# ---------------------------------------------------------------- vehicles
class VehiclePublic(BaseModel):
    name: str
    link: str = Field(description="none, closed, connecting, up or lost")
    mode: str | None
    armed: bool | None
    x_m: float | None
    y_m: float | None
    alt_m: float | None
    heading_rad: float | None = Field(description="from east, counter-clockwise")
    heading_deg: float | None
    speed_m_s: float | None
    mission_seq: int | None
    mission_total: int | None
    heartbeat_age_s: float | None
    upload_progress: float | None
    mission_pct: float | None = Field(None, description="progress along the planned mission in plan time, "
                                      "percent of what is planned so far (comparable between vehicles)")
    positions: int


# ---------------------------------------------------------------- run
class RunCreate(_In):
    scenario_id: Id
    optimizer: Literal[OptimizerName, "lawnmower", "expanding-square", "sector"] = Field(
        "acor", description="an optimiser (acor, acor+, pso) or a baseline (lawnmower, expanding-square, sector)")
    seed: Seed = 1


class RunPublic(BaseModel):
    id: str | None
    phase: str = Field(description="idle, starting, connecting, planning, uploading, flying, paused, writing, "
                                   "done or failed")
    scenario_id: str | None
    optimizer: str | None
    seed: int | None
    paused: bool
    segment: int | None = Field(description="last planned segment")
    current_segment: int | None = Field(description="segment the leader is flying")
    plan_time_s: float | None
    mission_time_s: float | None = Field(None, description="mission time: the leader's seconds since every "
                                         "vehicle was in AUTO (null before)")
    auto_utc: str | None = Field(None, description="UTC when every vehicle was in AUTO (ISO 8601)")
    found: bool
    detection: dict[str, Any] | None
    end_reason: str
    run_dir: str | None
    error: str | None
    started_s: float | None
    finished_s: float | None
    summary: dict[str, Any] | None
    speedup: float | None


class CommandResult(BaseModel):
    ok: bool
    message: str
    run: RunPublic


# ---------------------------------------------------------------- events, config
class EventPublic(BaseModel):
    id: int
    t_s: float = Field(description="seconds since the server started")
    kind: str
    message: str
    vehicle: str | None
    run_wall_s: float | None
    mission_s: float | None = Field(None, description="mission time: seconds since every vehicle was in AUTO "
                                    "(vehicle time; null outside a run or before AUTO)")
    utc: str | None = Field(None, description="UTC when the event happened (ISO 8601)")
    data: dict[str, Any]


class EventsPublic(BaseModel):
    events: list[EventPublic]
    last_id: int


class ConfigPublic(BaseModel):
    auth_required: bool
    fleet: dict[str, Any]
    live_hz: float
    vehicles: list[str]
    version: str
    tiles_url: str | None = None


class ErrorItem(BaseModel):
    loc: list[str | int]
    msg: str
    type: str


class ErrorPublic(BaseModel):
    detail: str | list[ErrorItem]
