"""The closed loop's records: options, errors, per-vehicle state, events and what a run leaves.

Plain data (no I/O) shared by the controller (:mod:`gcs.search.controller`), the asyncio driver
(:mod:`gcs.search.runner`, which re-exports these names) and the run outputs
(:mod:`gcs.study.run_outputs`).
"""

from __future__ import annotations

from dataclasses import KW_ONLY, dataclass, field
from typing import TYPE_CHECKING, Any

from gcs.link.telemetry import VehicleTelemetry
from gcs.mission.options import MissionOptions
from gcs.mission.window import SeqMap
from gcs.protocol import TransferConfig
from gcs.protocol.items import MissionItemInt
from gcs.search.tracks import PlanProgress, VehicleTrack
from planner.scenario import Scenario
from planner.search import SegmentPlan

if TYPE_CHECKING:
    from gcs.link.connection import MavLink

__all__ = ["RunError", "RunEvent", "RunOptions", "RunRecord", "SentUpload", "VehicleRuntime", "VehicleState"]


class RunError(RuntimeError):
    """The run cannot start or continue (message says which vehicle and why)."""


@dataclass(frozen=True)
class RunOptions:
    optimizer: str = "acor"
    seed: int = 1
    mission: MissionOptions = field(default_factory=lambda: MissionOptions(speed_tolerance_m_s=2.0))
    heartbeat_timeout_s: float = 15.0
    upload_attempts: int = 4
    upload_backoff_s: float = 0.5
    upload_heartbeat_wait_s: float = 2.0
    transfer: TransferConfig = field(default_factory=TransferConfig)
    require_fixed_wing: bool = True
    fence: bool = False
    poll_s: float = 0.05
    densify_m: float = 40.0
    lookahead_segments: int = 2  # at least this many segments planned and uploaded ahead ...
    lookahead_s: float = 300.0  # ... and at least this much plan time ahead (survives a lost link) ...
    lookahead_cycles: float = 3.0  # ... and this many times the recent plan+upload wall time, in vehicle time
    formation_law: str = "slot"  # slot: gcs.search.formation_loop (issue 12); lag: proportional on the plan lag
    # the followers' first-order airspeed lag (s) the slot law's schedule is solved for: ArduPlane's TECS
    # ~6 s (sitl_stub.dynamics); the demo and the panel's simulated fleet set their airframe's (1 s)
    speed_time_constant_s: float = 6.0
    formation_gain_1_s: float = 0.05  # the "lag" law's gain
    formation_period_s: float = 0.1
    max_mission_items: int = 600  # a vehicle never holds more (ArduPlane SITL: 655; NO_SPACE teaches less)
    upload_failure_limit: int = 3  # this many consecutive failed uploads of a vehicle -> run degraded
    link_loss_limit_s: float = 30.0  # a link lost longer than this (wall seconds) -> run degraded


@dataclass
class VehicleState:
    """What the run knows and keeps about one vehicle, without its link (the controller's view).

    Every field but ``name`` is keyword-only, so :class:`VehicleRuntime` (this plus the link) is
    still built as ``VehicleRuntime(name, link)``.
    """

    name: str
    _: KW_ONLY
    mission: list[MissionItemInt] = field(default_factory=list)
    uploaded_len: int = 0  # length of the mission the vehicle has (0 = none of ours)
    segment_first_seq: dict[int, int] = field(default_factory=dict)
    current_seq: int = 0
    current_history: list[tuple[float, int]] = field(default_factory=list)
    current_regressions: int = 0
    track: VehicleTrack = field(default_factory=VehicleTrack)
    upload_retries: int = 0
    upload_failures: int = 0
    needs_resync: bool = False
    loitered_early: bool = False
    progress: PlanProgress = field(default_factory=PlanProgress)
    last_speed_cmd: float = 0.0
    speed_commands: int = 0
    telemetry: VehicleTelemetry | None = None  # set by SearchRun (needs the run's frame)
    onboard: list[MissionItemInt] = field(default_factory=list)  # the list the vehicle holds
    seqmap: SeqMap = field(default_factory=SeqMap)  # vehicle seq <-> index along the plan (re-bases)
    plan_seq: int = 0  # MISSION_CURRENT as index along the plan (never goes back)
    capacity_learned: int | None = None  # from a NO_SPACE refusal after a smaller list was accepted
    max_accepted: int = 0  # longest list the vehicle accepted
    max_items_onboard: int = 0
    rolls: int = 0  # window re-bases done
    consecutive_upload_failures: int = 0
    max_consecutive_upload_failures: int = 0
    link_lost_since: float | None = None  # loop_time() when the link was lost
    link_lost_max_s: float = 0.0  # longest loss (wall seconds)
    link_up: bool = True  # as last reported by the link (on_link); the run starts after every heartbeat


@dataclass
class VehicleRuntime(VehicleState):
    """A :class:`VehicleState` and the link that reaches the vehicle (the driver's view)."""

    link: MavLink


@dataclass(frozen=True)
class RunEvent:
    wall_s: float
    kind: str  # planned, stall, uploaded, upload_failed, link_lost, link_regained, detection, state, error
    message: str
    vehicle: str | None = None
    data: dict[str, Any] = field(default_factory=dict)


@dataclass(frozen=True)
class SentUpload:
    """One list a vehicle accepted, as sent (``number`` counts that vehicle's accepted uploads from 1)."""

    vehicle: str
    number: int
    items: list[MissionItemInt]
    fence: list[MissionItemInt]
    label: str = ""


@dataclass
class RunRecord:
    """Everything the run produced (read by :mod:`gcs.study.run_outputs`)."""

    scenario: Scenario
    options: RunOptions
    segments: list[SegmentPlan] = field(default_factory=list)
    planning_time_s: list[float] = field(default_factory=list)
    missions: dict[str, list[list[MissionItemInt]]] = field(default_factory=dict)
    fences: dict[str, list[MissionItemInt]] = field(default_factory=dict)
    events: list[RunEvent] = field(default_factory=list)
    vehicles: dict[str, VehicleRuntime] = field(default_factory=dict)
    found: bool = False
    detection: dict[str, Any] | None = None
    end_reason: str = ""
    wall_time_s: float = 0.0
    search_start_s: float = 0.0  # leader's boot time when AUTO was engaged
    search_end_s: float | None = None  # leader's boot time when the search ended (detection, cap, abort)
    search_start_rx_s: float | None = None  # GCS receive clock (link clock) when AUTO was engaged
    search_end_rx_s: float | None = None  # GCS receive clock when the search ended
    verdict: str = ""  # found | completed | degraded | not_found | aborted | cancelled | failed (gcs.search.verdict)
    verdict_reasons: list[str] = field(default_factory=list)
    formation_keeping: dict[str, Any] = field(default_factory=dict)  # law and per-follower figures
    uploads: list[SentUpload] = field(default_factory=list)  # every accepted upload, in order (run dir missions/)


