"""Closed-loop minimum-time search against real (or simulated) vehicles: Algorithm 1 in flight.

:class:`SearchRun` drives three MAVLink links (leader, follower 1, follower 2):

1. waits for each vehicle's heartbeat and refuses anything that is not a
   fixed-wing ArduPilot (``RunError`` naming the vehicle and what was seen);
2. plans segment 0 from the scenario start, uploads every vehicle's mission
   (home, takeoff, the segment's waypoints and speed changes, a final
   ``NAV_LOITER_UNLIM``), arms if needed and switches to ``AUTO``;
3. while segment ``k`` is flown, plans segment ``k + 1`` from the leader's
   predicted end pose on the belief **updated from the reported positions**
   (``GLOBAL_POSITION_INT``; positions between two reports are interpolated,
   the not yet flown rest of segment ``k`` is taken from its plan), and
   *appends* it to each vehicle's mission (the old final loiter's item
   becomes a waypoint one planned step into the new segment, nothing before
   it changes), so ``MISSION_CURRENT`` never goes back and the vehicles never
   stop between segments.  Enough is kept uploaded ahead (segments, plan
   time, and three times the recent plan + upload time in vehicle seconds,
   :meth:`SearchRun.lookahead_s`) that a vehicle normally never reaches its
   final loiter; if it does, it holds on a clear circle ahead
   (:func:`planner.holding.hold_centre_m`) and rejoins its plan with
   ``MISSION_SET_CURRENT`` after the next upload.  What a vehicle holds stays within
   ``max_mission_items`` (and a capacity learned from ``NO_SPACE``): past it the mission is
   re-based as a rolling window (:mod:`gcs.mission.window`, :mod:`gcs.search.uploads`);
4. ends on the first detection report (every vehicle told to ``LOITER``), on
   the scenario's time cap, on Ctrl-C / cancellation (vehicles told to loiter,
   ``found = false``) or when no feasible segment exists; ``record.verdict``
   (:mod:`gcs.search.verdict`) says ``degraded`` if a vehicle held, kept failing
   uploads or lost its link too long.

A vehicle whose link is lost is reported; the others keep flying.  A failed
upload (after its retries) is reported and retried with the next segment;
when a vehicle comes back its whole mission is uploaded again and it is set to
the item of the segment the leader is flying.

Planning runs in a worker process so the event loop keeps the links alive.
The stall detector (issue 10) keeps its state here, in the run, and hands the
worker only the goal of a recovery segment (a ``stall`` event says when it
fires); the fixed patterns (``lawnmower``, ``expanding-square``, ``sector``)
are planned once, blind, and flown segment by segment (:mod:`gcs.search.stall`).
Everything a run leaves is written by :mod:`gcs.study.run_outputs`.
"""

from __future__ import annotations

import asyncio
import collections
import concurrent.futures
import contextlib
import math
import multiprocessing
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np
from numpy.typing import NDArray
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from gcs.geo.local_frame import LocalFrame
from gcs.link.connection import LinkError, MavLink
from gcs.link.state import LinkState
from gcs.link.telemetry import DEFAULT_RATES_HZ, PositionFilter, PositionReport, VehicleTelemetry, step_points
from gcs.mission.build import build_segment_items, build_vehicle_mission, last_commanded_speed
from gcs.mission.fence import build_fence
from gcs.mission.mav_codes import MAV_CMD_NAV_WAYPOINT
from gcs.mission.options import MissionOptions, follower_mission_options
from gcs.mission.transfer import set_current
from gcs.mission.window import SeqMap
from gcs.protocol import TransferConfig
from gcs.protocol.detection import DetectionDecoder
from gcs.protocol.items import MissionItemInt
from gcs.search.clock import loop_time
from gcs.search.stall import PATTERNS, LoopStall, plan_pattern
from gcs.search.uploads import WindowedUploads
from gcs.search.verdict import VehicleHealth, run_verdict
from planner.belief import BeliefGrid
from planner.holding import hold_centre_m
from planner.problem import FleetState, MissionContext
from planner.scenario import Scenario
from planner.search import VEHICLES, SegmentPlan, SegmentStep, initial_fleet_state, plan_segment

FloatArray = NDArray[np.float64]
MAV_TYPE_FIXED_WING = 1
MAV_AUTOPILOT_ARDUPILOTMEGA = 3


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
    formation_law: str = "lag"  # lag: proportional on the plan lag; slot: gcs.search.formation_loop
    formation_gain_1_s: float = 0.05  # the "lag" law's gain
    formation_period_s: float = 0.1
    max_mission_items: int = 600  # a vehicle never holds more (ArduPlane SITL: 655; NO_SPACE teaches less)
    upload_failure_limit: int = 3  # this many consecutive failed uploads of a vehicle -> run degraded
    link_loss_limit_s: float = 30.0  # a link lost longer than this (wall seconds) -> run degraded


@dataclass
class VehicleTrack:
    """Accepted position reports of one vehicle (rules and time base: :mod:`gcs.link.telemetry`).

    ``t_s`` is the vehicle's own time (boot clock, continued across a reboot), ``rx_s`` the GCS's
    monotonic receive time (pair vehicles on it), ``rx_unix_s`` the ``.tlog``'s wall stamp of the
    same packet, ``gps_unix_s`` the vehicle's GPS time (from ``SYSTEM_TIME``), ``joined[i]`` whether
    report ``i`` continues report ``i - 1`` (no jump, no long gap).
    """

    t_s: list[float] = field(default_factory=list)
    x_m: list[float] = field(default_factory=list)
    y_m: list[float] = field(default_factory=list)
    heading_rad: list[float] = field(default_factory=list)
    speed_m_s: list[float] = field(default_factory=list)
    rx_s: list[float] = field(default_factory=list)
    rx_unix_s: list[float] = field(default_factory=list)
    boot_s: list[float] = field(default_factory=list)
    joined: list[bool] = field(default_factory=list)
    gps_unix_s: list[float] = field(default_factory=list)  # NaN until the vehicle sent SYSTEM_TIME

    def array(self) -> FloatArray:
        return np.array([self.t_s, self.x_m, self.y_m, self.heading_rad, self.speed_m_s]).T.reshape(-1, 5)

    def append(self, rep: PositionReport, heading_rad: float, speed_m_s: float) -> None:
        self.t_s.append(rep.vehicle_s)
        self.x_m.append(rep.x_m)
        self.y_m.append(rep.y_m)
        self.heading_rad.append(heading_rad)
        self.speed_m_s.append(speed_m_s)
        self.rx_s.append(rep.rx_s)
        self.rx_unix_s.append(rep.rx_unix_s)
        self.boot_s.append(rep.boot_s)
        self.joined.append(rep.joined and len(self.t_s) > 1)
        self.gps_unix_s.append(math.nan if rep.gps_unix_s is None else rep.gps_unix_s)

    def vehicle_s_at(self, rx_s: float) -> float | None:
        """This vehicle's own time when the GCS clock read ``rx_s`` (interpolated; ``None`` without reports)."""
        if not self.rx_s:
            return None
        return float(np.interp(rx_s, self.rx_s, self.t_s))


class PlanProgress:
    """Where a vehicle is along its planned trajectory: the plan time of its nearest planned point.

    The search window moves forward only (a track crossing itself does not jump).

    Examples
    --------
    >>> p = PlanProgress()
    >>> p.extend(np.array([[0, 0.0, 0, 0, 57], [1, 57.0, 0, 0, 57], [2, 114.0, 0, 0, 57]]))
    >>> p.update(80.0, 3.0); round(p.tau_s, 3)
    1.404
    """

    def __init__(self) -> None:
        self.rows = np.empty((0, 5))
        self.index = 0
        self.tau_s = 0.0
        self.last_report_s: float | None = None

    def extend(self, rows: FloatArray) -> None:
        if self.rows.shape[0] and rows.shape[0] and abs(rows[0, 0] - self.rows[-1, 0]) < 1e-9:
            rows = rows[1:]
        self.rows = np.concatenate([self.rows, rows])

    def update(self, x_m: float, y_m: float, back: int = 3, ahead: int = 40, t_s: float | None = None) -> None:
        """Move to the report at ``(x_m, y_m)``; ``t_s`` (vehicle time) widens the window after a gap.

        The window looks ``ahead`` planned rows forward, or twice the rows the
        vehicle can have flown since the previous report (after a telemetry gap
        or a lost link), whichever is more.
        """
        n = self.rows.shape[0]
        if n == 0:
            return
        if t_s is not None:
            if self.last_report_s is not None and n > 1:
                row_dt = max(float(self.rows[-1, 0] - self.rows[0, 0]) / (n - 1), 1e-6)
                ahead = max(ahead, int(math.ceil(2.0 * max(t_s - self.last_report_s, 0.0) / row_dt)) + 5)
            self.last_report_s = t_s
        lo, hi = max(self.index - back, 0), min(self.index + ahead, n)
        seg = self.rows[lo:hi]
        d = np.hypot(seg[:, 1] - x_m, seg[:, 2] - y_m)
        i = lo + int(np.argmin(d))
        self.index = i
        # refine by projection on the neighbouring planned step
        j = min(i + 1, n - 1)
        a, b = self.rows[i, 1:3], self.rows[j, 1:3]
        ab = b - a
        L2 = float(ab @ ab)
        u = 0.0 if L2 == 0 else float(np.clip(((x_m, y_m) - a) @ ab / L2, 0.0, 1.0))
        self.tau_s = float(self.rows[i, 0] + u * (self.rows[j, 0] - self.rows[i, 0]))

    def planned_speed(self, tau_s: float) -> float:
        if self.rows.shape[0] == 0:
            return 0.0
        return float(np.interp(tau_s, self.rows[:, 0], self.rows[:, 4]))


@dataclass
class VehicleRuntime:
    name: str
    link: MavLink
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


@dataclass(frozen=True)
class RunEvent:
    wall_s: float
    kind: str  # planned, stall, uploaded, upload_failed, link_lost, link_regained, detection, state, error
    message: str
    vehicle: str | None = None
    data: dict[str, Any] = field(default_factory=dict)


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


# ---------------------------------------------------------------------- planning worker

_WORKER: dict[str, Any] = {}


def _worker_init(scenario_json: str) -> None:
    scenario = Scenario.model_validate_json(scenario_json)
    _WORKER.clear()  # a fresh run (or a test planning in process) never sees the previous run's pattern
    _WORKER["ctx"] = MissionContext.from_scenario(scenario)
    _WORKER["belief0"] = BeliefGrid.from_scenario(scenario)


def _pattern_step(optimizer: str, index: int, seed: int) -> SegmentStep | None:
    """Segment ``index`` of the fixed pattern ``optimizer`` (planned once, blind: without the hidden target).

    ``None`` past its last segment, or when the pattern cannot even start.
    """
    ctx: MissionContext = _WORKER["ctx"]
    key = f"pattern:{optimizer}"
    if key not in _WORKER:
        try:
            _WORKER[key] = plan_pattern(ctx.scenario, optimizer, seed)
        except ValueError:  # cannot even start: the run ends with "no feasible first segment"
            _WORKER[key] = None  # (the CLI refuses such a run before connecting, naming why)
    plan = _WORKER[key]
    if plan is None or index >= len(plan.segments):
        return None
    seg = plan.segments[index]
    end = seg.trajectories
    nxt = FleetState(seg.t_end_s, end["leader"][-1, 1:4].copy(),
                     np.stack([end["follower_1"][-1, 1:5], end["follower_2"][-1, 1:5]]), seg.azimuth_deg)
    return SegmentStep(seg, _WORKER["belief0"], None, nxt)


def _worker_plan(
    state: FleetState, belief_values: FloatArray, optimizer: str, seed: int, index: int, time_cap_s: float,
    goal_m: tuple[float, float] | None = None,
) -> tuple[SegmentStep | None, float]:
    """Plan segment ``index`` in the worker; ``goal_m`` (stall recovery, :mod:`gcs.search.stall`) is passed on."""
    ctx: MissionContext = _WORKER["ctx"]
    b0: BeliefGrid = _WORKER["belief0"]
    belief = replace(b0, values=belief_values)
    t0 = time.perf_counter()
    if optimizer in PATTERNS:
        return _pattern_step(optimizer, index, seed), time.perf_counter() - t0
    step = None
    for attempt in range(3):  # a stochastic optimiser may miss a narrow feasible set: retry with other draws
        step = plan_segment(ctx, state, belief, optimizer, np.random.default_rng([seed, index, attempt]), index,
                            None, time_cap_s, require_continuation=True, goal_m=goal_m)
        if step is not None:
            break
    return step, time.perf_counter() - t0


def _worker_warmup() -> bool:
    ctx: MissionContext = _WORKER["ctx"]
    state = initial_fleet_state(ctx, ctx.scenario)
    from planner.problem import SegmentProblem

    p = SegmentProblem(ctx, state, _WORKER["belief0"])
    p.evaluate(p.random(4, np.random.default_rng(0)))
    return True


# ---------------------------------------------------------------------- helpers


def densify(track: FloatArray, spacing_m: float, joined: Sequence[bool] | None = None) -> FloatArray:
    """Positions along a reported track with at most ``spacing_m`` between points, ``(m, 2)``.

    With ``joined`` (:attr:`VehicleTrack.joined`), a step into a report that does not continue
    the previous one (a jump, a long gap) is not filled in: its two ends only.

    Examples
    --------
    >>> np.round(densify(np.array([[0, 0.0, 0.0, 0, 0], [1, 100.0, 0.0, 0, 0]]), 40.0)[:, 0], 3).tolist()
    [0.0, 33.333, 66.667, 100.0]
    >>> densify(np.array([[0, 0.0, 0.0, 0, 0], [1, 1e7, 0.0, 0, 0]]), 40.0, [False, False])[:, 0].tolist()
    [0.0, 10000000.0]
    """
    if track.shape[0] < 2:
        return np.asarray(track[:, 1:3], dtype=np.float64)
    xy = track[:, 1:3]
    seg = np.diff(xy, axis=0)
    n = np.maximum(np.ceil(np.hypot(seg[:, 0], seg[:, 1]) / spacing_m).astype(int), 1)
    if joined is not None:
        n = np.where(np.asarray(joined[1:], dtype=bool), n, 1)
    idx = np.repeat(np.arange(len(n)), n)
    frac = np.concatenate([np.arange(k) / k for k in n])
    pts = xy[idx] + seg[idx] * frac[:, None]
    return np.asarray(np.vstack([pts, xy[-1:]]), dtype=np.float64)


def _hz(x: object) -> str:
    return f"{x:.1f}" if isinstance(x, float) else "-"


def _nav_first(items: list[MissionItemInt]) -> list[MissionItemInt]:
    """``items`` with the first ``NAV_WAYPOINT`` moved in front of the DO items before it (seq renumbered)."""
    i = next((k for k, it in enumerate(items) if it.command == MAV_CMD_NAV_WAYPOINT), 0)
    if i == 0:
        return items
    first = items[0].seq
    order = [items[i], *items[:i], *items[i + 1:]]
    return [replace(it, seq=first + k) for k, it in enumerate(order)]


def _loiter_at(template: MissionItemInt, seq: int, frame: LocalFrame, x_m: float, y_m: float) -> MissionItemInt:
    lat, lon = frame.to_wgs84(x_m, y_m)
    return replace(template, seq=seq, x=int(round(float(lat) * 1e7)), y=int(round(float(lon) * 1e7)))


class SearchRun(WindowedUploads):
    """One closed-loop search (see the module docstring)."""

    def __init__(
        self,
        scenario: Scenario,
        links: Sequence[MavLink],
        frame: LocalFrame,
        options: RunOptions | None = None,
        on_event: Callable[[RunEvent], None] | None = None,
    ) -> None:
        if len(links) != 3:
            raise ValueError(f"links: expected 3 (leader, follower_1, follower_2), got {len(links)}")
        self.scenario = scenario
        self.frame = frame
        opts = options or RunOptions()
        if opts.mission.loiter_radius_m is None:
            # hold on the tightest circle the aircraft flies (the autopilot's default may be wider)
            opts = replace(opts, mission=replace(opts.mission, loiter_radius_m=scenario.uav.min_turn_radius_m))
        self.opts = opts
        self._clock: collections.deque[tuple[float, float]] = collections.deque(maxlen=512)  # (GCS rx, leader time)
        self._cycle_wall_s: collections.deque[float] = collections.deque(maxlen=5)  # plan + upload per segment
        self.on_event = on_event
        self.ctx = MissionContext.from_scenario(scenario)
        self.belief0 = BeliefGrid.from_scenario(scenario)
        self.record = RunRecord(scenario, self.opts)
        self.vehicles = [VehicleRuntime(n, link) for n, link in zip(VEHICLES, links, strict=True)]
        self.record.vehicles = {v.name: v for v in self.vehicles}
        self.record.missions = {v.name: [] for v in self.vehicles}
        max_speed = max(60.0, 3.0 * float(scenario.uav.speed_range_m_s[1]))
        for v in self.vehicles:
            # the frame's method, not the run's: the record is pickled to write the run outputs
            v.telemetry = VehicleTelemetry(PositionFilter(frame.to_local, max_speed_m_s=max_speed))
        self.rates_hz: dict[str, float] = dict(DEFAULT_RATES_HZ)
        self._rate_tasks: set[asyncio.Future[None]] = set()
        self._decoder = DetectionDecoder()
        self._detected: asyncio.Event | None = None
        self._stop: asyncio.Event | None = None  # detection or abort
        self._resumed: asyncio.Event | None = None  # cleared while paused
        self._aborted = False
        self.upload_progress: dict[str, float] = {n: 0.0 for n in VEHICLES}
        self._t0 = loop_time()
        self._belief_reports: BeliefGrid = self.belief0  # belief after every coverage point consumed so far
        self._final_segment = False
        self._no_more_reason = ""
        self._segment_end_heading: dict[int, float] = {}  # the leader's final heading per segment
        # the stall detector's state lives here, not in the (stateless) planning worker (gcs.search.stall)
        self._stall = LoopStall.for_run(scenario, opts.optimizer, self.ctx.waypoint_max_m)
        if self._stall is not None:
            self._stall.start(self.belief0.mass)
        self.phase = "idle"

    # -------------------------------------------------------------- events
    def _emit(self, kind: str, message: str, vehicle: str | None = None, **data: Any) -> None:
        ev = RunEvent(loop_time() - self._t0, kind, message, vehicle, data)
        self.record.events.append(ev)
        if self.on_event is not None:
            self.on_event(ev)

    # -------------------------------------------------------------- telemetry
    def _listener(self, v: VehicleRuntime) -> Callable[[Any], None]:
        def on_msg(msg: Any) -> None:
            t = msg.get_type()
            if t == "GLOBAL_POSITION_INT":
                self._on_position(v, msg)
            elif t == "GPS_RAW_INT":
                self._telemetry(v).filter.gps_raw(int(msg.fix_type))
            elif t == "SYSTEM_TIME":
                self._telemetry(v).filter.system_time(int(msg.time_unix_usec), int(msg.time_boot_ms))
            elif t == "MISSION_CURRENT":
                seq = int(msg.seq)
                # progress along the plan: a re-base of the window changes the seq, not this index
                absolute = v.seqmap.absolute(seq)
                if v.current_history and absolute < v.plan_seq and v.uploaded_len > 0:
                    v.current_regressions += 1
                    self._emit("error", f"{v.name}: MISSION_CURRENT went back from {v.current_seq} to {seq} "
                               f"(plan item {v.plan_seq} -> {absolute})", v.name, previous=v.current_seq, seq=seq)
                if seq != v.current_seq or not v.current_history:
                    v.current_history.append((loop_time() - self._t0, seq))
                    # the DO_CHANGE_SPEED items before the new NAV item just replaced the formation
                    # keeper's speed command: have it sent again with the next position report
                    v.last_speed_cmd = 0.0
                v.current_seq = seq
                v.plan_seq = absolute
                if (
                    v.uploaded_len > 0
                    and seq == v.uploaded_len - 1
                    and self.phase == "flying"
                    and not self._final_segment
                    and not v.loitered_early
                ):
                    v.loitered_early = True
                    self._emit("loiter", f"{v.name} reached its final loiter before the next segment arrived",
                               v.name)
            elif t in ("STATUSTEXT", "NAMED_VALUE_INT"):
                report = self._decoder.feed(msg)
                if report is not None and self.record.detection is None:
                    x, y = self.frame.to_local(report.lat_deg, report.lon_deg)
                    rx, _ = self._rx_stamps(v)
                    # the report's time is the detecting vehicle's boot clock: its own flight time since AUTO
                    # comes from its own clock, at the GCS time AUTO was engaged
                    boot_s = report.time_boot_ms / 1000.0
                    tr = v.track
                    own_s = (boot_s - tr.boot_s[-1] + tr.t_s[-1]) if tr.t_s else None
                    start = (tr.vehicle_s_at(self.record.search_start_rx_s)
                             if self.record.search_start_rx_s is not None else None)
                    self.record.detection = {
                        "vehicle": v.name,
                        "t_s": boot_s,  # the detecting vehicle's time_boot_ms (its own clock)
                        "search_time_s": (own_s - start) if own_s is not None and start is not None else None,
                        "rx_s": rx,
                        "position_m": [float(x), float(y)],
                        "wall_s": loop_time() - self._t0,
                    }
                    self._emit("detection", f"target detected by {v.name} at ({x:.0f}, {y:.0f}) m", v.name)
                    if self._detected is not None:
                        self._detected.set()
                    if self._stop is not None:
                        self._stop.set()

        return on_msg

    # ---- telemetry: rates, gating, stamps (rules in gcs.link.telemetry)
    @staticmethod
    def _telemetry(v: VehicleRuntime) -> VehicleTelemetry:
        assert v.telemetry is not None
        return v.telemetry

    @staticmethod
    def _rx_stamps(v: VehicleRuntime) -> tuple[float, float]:
        """The link's receive stamps of the message being delivered (monotonic, tlog wall)."""
        rx = float(getattr(v.link, "last_rx_s", math.nan))
        unix = float(getattr(v.link, "last_rx_unix_s", math.nan))
        if not math.isfinite(rx):  # fed without a link (tests, replays)
            rx, unix = loop_time(), time.time()
        return rx, unix

    def _on_position(self, v: VehicleRuntime, msg: Any) -> None:
        """One GLOBAL_POSITION_INT: gate, stamp, append, queue its coverage; O(1) work per report."""
        tel = self._telemetry(v)
        rx, unix = self._rx_stamps(v)
        rep = tel.filter.position(int(msg.lat), int(msg.lon), int(msg.time_boot_ms), rx, unix)
        if tel.filter.reboots > tel.handled_reboots:
            tel.handled_reboots = tel.filter.reboots
            self._emit("telemetry", f"{v.name}: vehicle rebooted (time_boot_ms went back); asking for rates again",
                       v.name)
            self.request_rates_soon(v, "reboot")
        if rep is None:
            return
        tr = v.track
        if tr.t_s:
            if rep.joined:
                pts = step_points(tr.x_m[-1], tr.y_m[-1], rep.x_m, rep.y_m, self.opts.densify_m)
            else:
                pts = np.array([[rep.x_m, rep.y_m]])
        else:
            pts = np.array([[rep.x_m, rep.y_m]])
        tel.pending_points.append(pts)
        tel.points_added = int(pts.shape[0])
        # GLOBAL_POSITION_INT: vx is north, vy east (cm/s); local heading is from east, CCW
        heading = math.atan2(msg.vx, msg.vy) if (msg.vx or msg.vy) else math.radians(90.0 - msg.hdg / 100.0)
        tr.append(rep, heading, math.hypot(msg.vx, msg.vy) / 100.0)
        tel.meter.add(rx, rep.vehicle_s)
        if v is self.vehicles[0]:
            self._clock.append((rx, rep.vehicle_s))
        v.progress.update(rep.x_m, rep.y_m, t_s=rep.vehicle_s)
        if tel.rate_event_due(rx):
            d = tel.summary()
            vhz, whz = d["position_rate_vehicle_hz"], d["position_rate_wall_hz"]
            asked = tel.requested_hz.get("GLOBAL_POSITION_INT")
            self._emit("telemetry", f"{v.name}: positions at {_hz(vhz)} Hz vehicle time ({_hz(whz)} Hz wall), "
                       f"asked {asked if asked is not None else '-'} Hz", v.name,
                       vehicle_hz=vhz, wall_hz=whz)

    def request_rates_soon(self, v: VehicleRuntime, why: str) -> None:
        """Ask ``v`` for :attr:`rates_hz` in the background (start, link regained, reboot)."""
        try:
            task = asyncio.ensure_future(self._request_rates(v, why))
        except RuntimeError:  # no running loop (unit tests feeding messages by hand)
            return
        self._rate_tasks.add(task)
        task.add_done_callback(self._rate_tasks.discard)

    async def _request_rates(self, v: VehicleRuntime, why: str) -> None:
        tel = self._telemetry(v)
        try:
            res = await v.link.request_message_rates(self.rates_hz)
        except (LinkError, ValueError, OSError) as exc:
            self._emit("error", f"{v.name}: cannot ask for telemetry rates ({why}): {exc}", v.name)
            return
        tel.requests += 1
        tel.requested_hz = dict(res.requested_hz)
        tel.request_results = dict(res.results)
        tel.fallback_streams = dict(res.fallback_streams)
        tel.requested_at_rx_s = v.link.now()
        tel.rate_reported = False
        self._emit("telemetry", f"{v.name}: rates asked ({why}): {res.summary()}", v.name,
                   accepted=res.all_accepted)

    def _state_listener(self, v: VehicleRuntime) -> Callable[[LinkState, LinkState], None]:
        def on_state(old: LinkState, new: LinkState) -> None:
            if new == LinkState.LOST:
                v.link_lost_since = loop_time()
                self._emit("link_lost", f"{v.name}: link lost (no heartbeat for {v.link.lost_after_s:g} s)",
                           v.name)
            elif new == LinkState.UP and old == LinkState.LOST:
                self._close_link_loss(v)
                v.needs_resync = True
                self._emit("link_regained", f"{v.name}: link regained", v.name)
                self.request_rates_soon(v, "link regained")  # a rebooted or reconnected autopilot forgot them

        return on_state

    @staticmethod
    def _close_link_loss(v: VehicleRuntime) -> None:
        if v.link_lost_since is not None:
            v.link_lost_max_s = max(v.link_lost_max_s, loop_time() - v.link_lost_since)
            v.link_lost_since = None

    def plan_time_s(self) -> float:
        """The leader's progress along the plan (plan time of its nearest planned point)."""
        return self.vehicles[0].progress.tau_s

    async def _formation_keeper(self) -> None:
        """Close the loop on position reports: each follower's speed holds its place along the plan.

        With ``tau_L`` the leader's and ``tau_F`` the follower's progress (plan
        time of the nearest planned point), the follower is commanded
        ``v_plan(tau_F) + K * v_plan * (tau_L - tau_F)`` (``MAV_CMD_DO_CHANGE_SPEED``,
        clipped to the follower speed range), so a follower that lags speeds up.
        That is the default ``lag`` law; ``formation_law="slot"`` runs
        :class:`gcs.search.formation_loop.FormationLoop` instead (better on ArduPlane-like dynamics with
        10 Hz positions; with positions seconds apart, e.g. the stub at speed-up 50, it is worse).
        """
        if self.opts.formation_law == "slot":
            from gcs.search.formation_loop import FormationLoop

            keeping = FormationLoop(self)
            try:
                await keeping.run_forever()
            finally:
                self.record.formation_keeping = {"law": "slot", "followers": keeping.summary()}
            return
        self.record.formation_keeping = {"law": "lag"}
        lo, hi = self.scenario.uav.speed_range_m_s
        k = self.opts.formation_gain_1_s
        seen = [0, 0, 0]
        while True:
            await asyncio.sleep(self.opts.formation_period_s)
            lead = self.vehicles[0]
            tau_l = lead.progress.tau_s
            for i, v in enumerate(self.vehicles[1:], start=1):
                n = len(v.track.t_s)
                if n == seen[i] or not v.link.is_up or v.link.target_system is None:
                    continue
                seen[i] = n
                tau_f = v.progress.tau_s
                v_plan = v.progress.planned_speed(tau_f)
                cmd = float(np.clip(v_plan * (1.0 + k * (tau_l - tau_f)), lo, hi))
                if abs(cmd - v.last_speed_cmd) < 0.2:
                    continue
                v.last_speed_cmd = cmd
                v.speed_commands += 1
                v.link.send(mavlink2.MAVLink_command_long_message(
                    v.link.target_system, v.link.target_component, mavlink2.MAV_CMD_DO_CHANGE_SPEED, 0,
                    0.0, cmd, -1.0, 0.0, 0.0, 0.0, 0.0))

    def vehicle_time_rate(self) -> float:
        """Vehicle seconds per GCS second, from the leader's recent reports (its own clock's deltas; 1 until known)."""
        if len(self._clock) < 2:
            return 1.0
        (w0, t0), (w1, t1) = self._clock[0], self._clock[-1]
        return (t1 - t0) / (w1 - w0) if w1 - w0 > 0.5 and t1 > t0 else 1.0

    def lookahead_s(self) -> float:
        """Plan time to keep uploaded ahead of the leader.

        At least ``lookahead_s``, and at least ``lookahead_cycles`` times the
        longest recent plan + upload wall time in vehicle time: with uploads of
        a growing mission and a loaded CPU (or a high speed-up) a fixed margin
        can run dry, and a vehicle then holds at its final loiter.
        """
        cycle = max(self._cycle_wall_s, default=0.0)
        return max(self.opts.lookahead_s, self.opts.lookahead_cycles * cycle * self.vehicle_time_rate())

    def sim_time_s(self) -> float:
        """The leader's time at its last accepted report (its boot clock, continued across a reboot)."""
        tr = self.vehicles[0].track
        return tr.t_s[-1] if tr.t_s else 0.0

    def belief_from_reports(self) -> BeliefGrid:
        """Belief after the non-detections along every reported track (Eq. 2 with reports).

        Incremental: each report queued its own densified step (:func:`gcs.link.telemetry.step_points`,
        bounded by the jump rule); only the points queued since the last call are observed.
        """
        pts = []
        for v in self.vehicles:
            tel = self._telemetry(v)
            pts.extend(tel.pending_points)
            tel.pending_points = []
        if pts:
            self._belief_reports = self._belief_reports.observe(np.concatenate(pts), self.ctx.sensor_radius_m)
        return self._belief_reports

    # -------------------------------------------------------------- missions
    def _append_segment(self, seg: SegmentPlan) -> None:
        # every vehicle, followers included, keeps its planned speed changes as DO_CHANGE_SPEED items
        # (feed-forward that survives a lost link); the formation keeper corrects on top of them
        self._segment_end_heading[seg.index] = float(seg.trajectories["leader"][-1, 3])
        for v in self.vehicles:
            # followers carry a sparser speed profile: the formation keeper commands their speed anyway
            opts = self.opts.mission if v is self.vehicles[0] else follower_mission_options(self.opts.mission)
            samples = seg.trajectories[v.name]
            v.progress.extend(samples)
            if not v.mission:
                v.mission = build_vehicle_mission(samples, self.frame, opts, include_takeoff=True,
                                                  final_loiter=True)
                v.segment_first_seq[seg.index] = 2
                hx, hy = self._hold_point(v, samples[-1], seg.index)
                v.mission[-1] = _loiter_at(v.mission[-1], len(v.mission) - 1, self.frame, hx, hy)
            else:
                # the old final loiter's seq gets the new segment's first waypoint (its speed item, if
                # any, right after it): a vehicle holding there (the next segment came late) keeps its
                # index on the new mission, as ArduPilot does, and finds a NAV item.  No extra junction
                # waypoint: one on top of the first new waypoint makes a zero-length leg that can only
                # be reached, not passed, and a vehicle orbiting just outside its acceptance radius
                # never gets there.
                body = v.mission[:-1]
                loiter = v.mission[-1]
                # a segment of a single time step (the planner cut it at the time cap) adds no waypoint:
                # the vehicle keeps holding at the (moved) final loiter
                new = [] if samples.shape[0] < 3 else _nav_first(build_segment_items(
                    samples[1:], self.frame, opts, start_seq=len(body),
                    last_commanded_speed_m_s=last_commanded_speed(body)))
                hx, hy = self._hold_point(v, samples[-1], seg.index)
                v.segment_first_seq[seg.index] = v.seqmap.base + len(body)  # index along the plan
                v.mission = [*body, *new, _loiter_at(loiter, len(body) + len(new), self.frame, hx, hy)]
            self.record.missions[v.name].append(list(v.mission))

    def rejoin_seq(self, v: VehicleRuntime, from_seq: int) -> int | None:
        """The mission item a vehicle holding ahead of its plan should fly to next (``None``: keep going).

        A vehicle that held at its final loiter (moved ahead out of a corridor, see
        :meth:`_hold_point`) is past the start of the segment appended since; flying back to its
        first waypoint would need a U-turn on the way.  It rejoins at the waypoint after the
        nearest one of the remaining mission instead.
        """
        if not v.track.t_s:
            return None
        here = np.array([v.track.x_m[-1], v.track.y_m[-1]])
        nav = [(i, it) for i, it in enumerate(v.mission) if i >= from_seq and it.command == MAV_CMD_NAV_WAYPOINT]
        if len(nav) < 2:
            return None
        xy = np.array([self.frame.to_local(it.x / 1e7, it.y / 1e7) for _, it in nav], dtype=np.float64)
        j = int(np.argmin(np.hypot(xy[:, 0] - here[0], xy[:, 1] - here[1])))
        j = min(j + 1, len(nav) - 1)
        return nav[j][0] if nav[j][0] > from_seq else None

    async def _rejoin(self, v: VehicleRuntime, from_seq: int) -> None:
        seq = self.rejoin_seq(v, from_seq)
        if seq is None:
            return
        out = await set_current(v.link, seq, config=self.opts.transfer)
        self._emit("state", f"{v.name}: held at its final loiter; rejoins its plan at item {seq} "
                   f"({out.result.name.lower()})", v.name, seq=seq)

    def _hold_point(self, v: VehicleRuntime, end: FloatArray, index: int) -> tuple[float, float]:
        """Where ``v`` holds after the end ``end`` (a sample row) of segment ``index``.

        Straight ahead on its final heading (then on the leader's, which a follower's may deviate
        from) to the first place where the loiter circle is clear of the grown obstacles and the
        area's border (:func:`planner.holding.hold_centre_m`); at the end itself, with a warning
        event, when there is none within 8 Rmin.
        """
        radius = abs(float(self.opts.mission.loiter_radius_m or self.scenario.uav.min_turn_radius_m))
        lead_heading = float(self._segment_end_heading.get(index, end[3]))
        centre = hold_centre_m(self.ctx.obstacles, (float(end[1]), float(end[2])), [float(end[3]), lead_heading],
                               radius, 8.0 * self.ctx.rmin_m)
        if centre is None:
            self._emit("state", f"{v.name}: no clear holding circle ahead of the end of segment {index}; "
                       "it would hold at the end", v.name)
            return float(end[1]), float(end[2])
        return centre

    async def _upload_all(self, k: int) -> None:
        """Upload every vehicle's mission (appended, or re-based within its capacity).

        The vehicles keep their current item across the upload (ArduPilot keeps its
        index), so a vehicle that had reached its old final loiter, or that missed
        uploads while its link was down, continues along its own planned path with
        the first new item; it never cuts across to where the leader is (which could
        cross a confidence area).  The formation keeper then speeds it up.
        """

        async def one(v: VehicleRuntime) -> None:
            fence = self.record.fences.get(v.name) if v.uploaded_len == 0 else None
            holding = v.uploaded_len > 0 and v.current_seq >= v.uploaded_len - 1  # at its old final loiter
            hold_at = v.seqmap.absolute(v.uploaded_len - 1)
            ok = await self._upload(v, f"mission to segment {k}" + (" and fence" if fence else ""), fence)
            v.uploaded_len = len(v.onboard)
            if not ok:
                return
            if holding and self.phase == "flying":
                await self._rejoin(v, v.seqmap.to_seq(hold_at))
            if v.needs_resync:
                self._emit("state", f"{v.name}: mission re-sent after the link came back (item {v.current_seq})",
                           v.name)
                v.needs_resync = False
            v.uploaded_len = len(v.onboard)

        await asyncio.gather(*(one(v) for v in self.vehicles))

    # -------------------------------------------------------------- main
    async def _wait_vehicles(self) -> None:
        async def one(v: VehicleRuntime) -> None:
            try:
                hb = await v.link.wait_heartbeat(timeout_s=self.opts.heartbeat_timeout_s)
            except LinkError:
                raise RunError(f"{v.name} ({v.link.url}): no heartbeat within "
                               f"{self.opts.heartbeat_timeout_s:g} s") from None
            if self.opts.require_fixed_wing and (
                hb.type != MAV_TYPE_FIXED_WING or hb.autopilot != MAV_AUTOPILOT_ARDUPILOTMEGA
            ):
                raise RunError(
                    f"{v.name} ({v.link.url}): expected a fixed-wing ArduPilot (MAV_TYPE 1, MAV_AUTOPILOT 3), "
                    f"heartbeat says type {hb.type}, autopilot {hb.autopilot}"
                )

        await asyncio.gather(*(one(v) for v in self.vehicles))

    async def _start_flying(self) -> None:
        """Arm every vehicle (retrying while ArduPlane's PreArm refuses), then switch all to AUTO at once."""

        async def arm(v: VehicleRuntime) -> None:
            hb = v.link.heartbeat
            if hb is None or hb.armed:
                return
            for _ in range(30):  # ArduPlane refuses to arm for ~15 s after boot (PreArm)
                ack = await v.link.arm()
                if ack.accepted:
                    return
                await asyncio.sleep(1.0)
            raise RunError(f"{v.name}: arming refused ({ack.result_name})")

        async def auto(v: VehicleRuntime) -> None:
            ack = await v.link.set_mode("AUTO", timeout_s=0.3, retries=10)
            if not ack.accepted:
                raise RunError(f"{v.name}: AUTO refused ({ack.result_name})")

        await asyncio.gather(*(arm(v) for v in self.vehicles))
        await asyncio.gather(*(auto(v) for v in self.vehicles))  # together: the formation starts as one
        self.record.search_start_s = self.sim_time_s()
        self.record.search_start_rx_s = self.vehicles[0].link.now()
        self._emit("state", "all vehicles armed and in AUTO")

    async def _all_mode(self, mode: str, reason: str) -> bool:
        ok = True

        async def one(v: VehicleRuntime) -> None:
            nonlocal ok
            if not v.link.is_up:
                ok = False
                self._emit("error", f"{v.name}: link down, cannot command {mode}", v.name)
                return
            try:
                ack = await v.link.set_mode(mode, timeout_s=0.5, retries=4)
                if not ack.accepted:
                    ok = False
                    self._emit("error", f"{v.name}: {mode} refused ({ack.result_name})", v.name)
            except Exception as exc:  # noqa: BLE001 - report and keep going
                ok = False
                self._emit("error", f"{v.name}: {mode} command failed: {exc}", v.name)

        await asyncio.gather(*(one(v) for v in self.vehicles))
        self._emit("state", f"all vehicles told to {mode} ({reason})")
        return ok

    async def _all_loiter(self, reason: str) -> None:
        await self._all_mode("LOITER", reason)

    # -------------------------------------------------------------- state for the panel / API
    def vehicle_states(self) -> list[dict[str, Any]]:
        """Link, mode, armed, position, heading, speed, mission progress and heartbeat age per vehicle."""
        out = []
        now = loop_time()
        for v in self.vehicles:
            hb = v.link.heartbeat
            tr = v.track
            last = len(tr.t_s) - 1
            out.append({
                "name": v.name,
                "link": v.link.state.value,
                "mode": hb.mode_name if hb is not None else None,
                "armed": hb.armed if hb is not None else None,
                "x_m": tr.x_m[last] if last >= 0 else None,
                "y_m": tr.y_m[last] if last >= 0 else None,
                "heading_rad": tr.heading_rad[last] if last >= 0 else None,
                "speed_m_s": tr.speed_m_s[last] if last >= 0 else None,
                "mission_seq": v.current_seq,
                "mission_total": len(v.mission),
                "heartbeat_age_s": (v.link.now() - hb.received_s) if hb is not None else None,
                "upload_progress": self.upload_progress[v.name],
                "upload_retries": v.upload_retries,
                "upload_failures": v.upload_failures,
                "speed_commands": v.speed_commands,
                "telemetry": self._telemetry(v).summary(),
                "wall_s": now,
            })
        return out

    def snapshot(self, track_every: int = 5) -> dict[str, Any]:
        """JSON-ready state of the run (vehicles, segments, tracks, belief, events)."""
        seg = self.record.segments[-1] if self.record.segments else None
        belief = self.belief_from_reports()
        return {
            "phase": self.phase,
            "scenario": self.scenario.name,
            "segment": seg.index if seg is not None else None,
            "plan_time_s": self.plan_time_s(),
            "vehicles": self.vehicle_states(),
            "planned": {n: np.round(seg.trajectories[n][:, 1:3], 1).tolist() for n in VEHICLES} if seg else {},
            "tracks": {v.name: [[round(x, 1), round(y, 1)] for x, y in
                                zip(v.track.x_m[::track_every], v.track.y_m[::track_every], strict=True)]
                       for v in self.vehicles},
            "belief": {"nx": belief.nx, "ny": belief.ny, "mass": belief.mass,
                       "cells": np.round(belief.cells(), 8).tolist()},
            "segments": [{"index": s.index, "J": s.J, "ET": s.ET, "CB": s.CB, "azimuth_deg": s.azimuth_deg,
                          "best_J_per_iteration": list(s.best_J_per_iteration)} for s in self.record.segments],
            "detection": self.record.detection,
            "found": self.record.found,
            "end_reason": self.record.end_reason,
        }

    # -------------------------------------------------------------- operator commands
    @property
    def paused(self) -> bool:
        return self._resumed is not None and not self._resumed.is_set()

    async def pause(self) -> bool:
        """Loiter every vehicle; no new segment is planned or uploaded until :meth:`resume`."""
        if self.phase != "flying" or self._resumed is None:
            raise RunError(f"pause: the run is {self.phase}, not flying")
        self._resumed.clear()
        self.phase = "paused"
        return await self._all_mode("LOITER", "paused by the operator")

    async def resume(self) -> bool:
        """Back to AUTO: the vehicles continue their missions where they left them."""
        if self.phase != "paused" or self._resumed is None:
            raise RunError(f"resume: the run is {self.phase}, not paused")
        ok = await self._all_mode("AUTO", "resumed by the operator")
        self.phase = "flying"
        self._resumed.set()
        return ok

    async def abort(self) -> None:
        """End the run: every vehicle is told to RTL."""
        if self._stop is None:
            raise RunError("abort: the run has not started")
        self._aborted = True
        self._stop.set()
        if self._resumed is not None:
            self._resumed.set()

    async def run(self) -> RunRecord:
        """Fly the search; always returns the record (``found`` tells the outcome)."""
        loop = asyncio.get_running_loop()
        self._detected = asyncio.Event()
        self._stop = asyncio.Event()
        self._resumed = asyncio.Event()
        self._resumed.set()
        self._t0 = loop_time()
        unsubs = []
        for v in self.vehicles:
            unsubs.append(v.link.add_listener(self._listener(v)))
            unsubs.append(v.link.add_state_listener(self._state_listener(v)))
        pool = concurrent.futures.ProcessPoolExecutor(
            1, mp_context=multiprocessing.get_context("spawn"), initializer=_worker_init,
            initargs=(self.scenario.model_dump_json(),),
        )
        try:
            warm = loop.run_in_executor(pool, _worker_warmup)
            self.phase = "connecting"
            await self._wait_vehicles()
            for v in self.vehicles:
                self.request_rates_soon(v, "start")
            await warm
            await self._fly(loop, pool)
        except asyncio.CancelledError:
            self.record.end_reason = "cancelled by the operator"
            await asyncio.shield(self._all_loiter("run cancelled"))
            raise
        finally:
            for u in unsubs:
                u()
            pool.shutdown(wait=False, cancel_futures=True)
            for task in list(self._rate_tasks):
                task.cancel()
            self.record.wall_time_s = loop_time() - self._t0
            self._set_verdict()
            self.phase = "done"
        return self.record

    def _set_verdict(self) -> None:
        """``record.verdict``: found / completed / degraded ... (:func:`gcs.search.verdict.run_verdict`)."""
        for v in self.vehicles:
            self._close_link_loss(v)
        health = [VehicleHealth(v.name, v.loitered_early, v.max_consecutive_upload_failures, v.link_lost_max_s)
                  for v in self.vehicles]
        self.record.verdict, self.record.verdict_reasons = run_verdict(
            found=self.record.found, end_reason=self.record.end_reason, has_target=self.scenario.target is not None,
            vehicles=health, upload_failure_limit=self.opts.upload_failure_limit,
            link_loss_limit_s=self.opts.link_loss_limit_s)
        if self.record.verdict_reasons:
            self._emit("error", "run degraded: " + "; ".join(self.record.verdict_reasons))

    async def _plan(self, loop: asyncio.AbstractEventLoop, pool: concurrent.futures.Executor,
                    state: FleetState, belief: BeliefGrid, k: int) -> SegmentStep | None:
        """Plan segment ``k`` from ``state`` on ``belief`` in the worker; record it and emit ``planned``.

        Before the segment the stall detector (:class:`gcs.search.stall.LoopStall`) is asked for a
        goal; when it fires a ``stall`` event says why and where the recovery heads.  After it the
        detector is fed the segment's predicted remaining mass.
        """
        self.phase = "planning" if k == 0 else self.phase
        goal: tuple[float, float] | None = None
        if self._stall is not None:
            goal, fired = self._stall.next_goal(belief, (float(state.leader[0]), float(state.leader[1])))
            if fired and goal is not None:
                self._emit("stall", f"segment {k}: stall detected (remaining mass {belief.mass:.3f}, down by at "
                           f"most {100 * self._stall.min_drop_fraction:.0f} % over {self._stall.window_segments} "
                           f"segments); heading for the heaviest unsearched cluster at ({goal[0]:.0f}, "
                           f"{goal[1]:.0f}) m", segment=k, goal_m=list(goal), remaining_mass=belief.mass)
        step, dt = await loop.run_in_executor(
            pool, _worker_plan, state, belief.values, self.opts.optimizer, self.opts.seed, k,
            self.scenario.stop.time_cap_s, goal,
        )
        if step is not None:
            self.record.segments.append(step.segment)
            self.record.planning_time_s.append(dt)
            if self._stall is not None:
                self._stall.segment_done(step.belief.mass)
            s = step.segment
            why = "" if s.origin == "optimizer" else f", origin {s.origin}"
            why += "" if s.stall_recovery_goal_m is None else ", stall recovery"
            self._emit("planned", f"segment {k}: planned in {dt:.2f} s, J={s.J:.1f} ET={s.ET:.1f} "
                       f"CB={s.CB:.2f}, azimuth {s.azimuth_deg:.0f} deg, {s.t_end_s - s.t_start_s:.0f} s long{why}",
                       segment=k, planning_s=dt)
        return step

    def _predicted_belief(self, segs: Sequence[SegmentPlan]) -> BeliefGrid:
        """Belief from reports plus the not yet flown rest of the uploaded segments (planned)."""
        b = self.belief_from_reports()
        now = self.plan_time_s()
        rest = [s.trajectories[n][s.trajectories[n][:, 0] > now, 1:3] for s in segs for n in VEHICLES]
        pts = np.concatenate(rest)
        return b.observe(pts, self.ctx.sensor_radius_m) if len(pts) else b

    async def _fly(self, loop: asyncio.AbstractEventLoop, pool: concurrent.futures.Executor) -> None:
        assert self._detected is not None
        state = initial_fleet_state(self.ctx, self.scenario)
        step = await self._plan(loop, pool, state, self.belief0, 0)
        if step is None:
            self.record.end_reason = "no feasible first segment"
            return
        self._append_segment(step.segment)
        planned = [step]
        # plan the look-ahead before the vehicles start, so the first segments never run dry
        for k in range(1, 100):
            last = planned[-1]
            if k > self.opts.lookahead_segments and last.segment.t_end_s >= self.opts.lookahead_s:
                break
            if max(len(v.mission) for v in self.vehicles) > self.opts.max_mission_items // 2:
                break  # the first upload must fit (and leave room) under max_mission_items
            if last.segment.t_end_s >= self.scenario.stop.time_cap_s or (
                self.scenario.stop.mode == "segments" and len(planned) >= self.scenario.stop.segments
            ):
                break
            nxt = await self._plan(loop, pool, last.next_state,
                                   self._predicted_belief([p.segment for p in planned]), k)
            if nxt is None:
                break
            self._append_segment(nxt.segment)
            planned.append(nxt)
        if self.opts.fence:
            fence = build_fence(self.scenario.area.width_m, self.scenario.area.height_m,
                                self.ctx.obstacles.grown_rings_m(), self.frame)
            for v in self.vehicles:
                self.record.fences[v.name] = fence  # sent with the first mission upload
        self.phase = "uploading"
        await self._upload_all(len(planned) - 1)
        if any(v.uploaded_len == 0 for v in self.vehicles):
            raise RunError("the first segment could not be uploaded to every vehicle")
        await self._start_flying()
        self.phase = "flying"
        keeper = asyncio.ensure_future(self._formation_keeper())
        try:
            await self._segments_loop(loop, pool, planned)
        finally:
            keeper.cancel()
            with contextlib.suppress(asyncio.CancelledError):
                await keeper
        self.record.search_end_s = self.sim_time_s()
        self.record.search_end_rx_s = self.vehicles[0].link.now()
        if self._detected.is_set():
            self.record.found = True
            self.record.end_reason = "target detected"
        if self._aborted:
            self.record.end_reason = "aborted by the operator"
            await self._all_mode("RTL", self.record.end_reason)
        else:
            await self._all_loiter(self.record.end_reason)

    async def _segments_loop(self, loop: asyncio.AbstractEventLoop, pool: concurrent.futures.Executor,
                             planned: list[SegmentStep]) -> None:
        """Keep ``lookahead_segments`` planned and uploaded ahead of the one being flown."""
        assert self._stop is not None and self._resumed is not None
        stop = self.scenario.stop
        cap = stop.time_cap_s
        max_segments = stop.segments if stop.mode == "segments" else 10**6
        k = 0  # segment the leader is flying
        no_more = False
        while not self._stop.is_set():
            await self._resumed.wait()  # paused: vehicles loiter, nothing new is planned or uploaded
            # the time cap (vehicle time) is checked here too: a leader that held and rejoined lags its
            # plan, the look-ahead then never fills and this loop alone kept a run going past the cap
            # (ArduPlane SITL: 5175 s of flight under a 3700 s cap, ended only by Ctrl-C)
            while not no_more and not self._stop.is_set() and not self.time_cap_passed() and (
                len(planned) < k + 1 + self.opts.lookahead_segments
                or planned[-1].segment.t_end_s - self.plan_time_s() < self.lookahead_s()
            ):
                last = planned[-1]
                if last.segment.t_end_s >= cap or len(planned) >= max_segments:
                    no_more = True
                    # the missions on board are complete: a follower ahead of its plan that reaches
                    # its final loiter now has reached the end, not run out of segments
                    self._final_segment = True
                    break
                # plan the next segment on the reported belief + the predicted rest of what is uploaded
                cycle_t0 = loop_time()
                nxt = await self._until_stop(self._plan(
                    loop, pool, last.next_state, self._predicted_belief([p.segment for p in planned[k:]]),
                    len(planned)))
                if self._stop.is_set():
                    return
                if nxt is None:
                    no_more = True
                    pattern = self.opts.optimizer in PATTERNS
                    self._no_more_reason = (f"{self.opts.optimizer} pattern complete" if pattern
                                            else f"no feasible segment after segment {len(planned) - 1}")
                    break
                self._append_segment(nxt.segment)
                planned.append(nxt)
                await self._until_stop(self._upload_all(nxt.segment.index))
                self._cycle_wall_s.append(loop_time() - cycle_t0)
            if self._stop.is_set():
                return
            seg = planned[k].segment
            if k + 1 >= len(planned):  # flying the last segment
                self._final_segment = True
                lead = self.vehicles[0]
                await self._wait_leader(seg.t_end_s, lead.seqmap.base + len(lead.mission) - 1)
                if self._no_more_reason:
                    self.record.end_reason = self._no_more_reason
                elif self.time_cap_passed() and self.plan_time_s() < seg.t_end_s - 1.0:
                    self.record.end_reason = "time cap reached (vehicle time; the leader was behind its plan)"
                else:
                    self.record.end_reason = "time cap reached" if seg.t_end_s >= cap else f"{k + 1} segments flown"
                return
            await self._wait_leader(seg.t_end_s, self.vehicles[0].segment_first_seq[k + 1])
            if self.time_cap_passed() and not self._stop.is_set():
                self.record.end_reason = "time cap reached (vehicle time; the leader was behind its plan)"
                self._emit("error", f"time cap of {self.scenario.stop.time_cap_s:.0f} s of flight reached while the "
                           f"leader was still on segment {k}")
                return
            k += 1

    async def _until_stop(self, coro: Any) -> Any:
        """Run ``coro`` but give up (cancel it) as soon as the run must stop (detection, abort)."""
        assert self._stop is not None
        task = asyncio.ensure_future(coro)
        stopper = asyncio.ensure_future(self._stop.wait())
        try:
            await asyncio.wait({task, stopper}, return_when=asyncio.FIRST_COMPLETED)
        finally:
            stopper.cancel()
        if not task.done():
            task.cancel()
            with contextlib.suppress(asyncio.CancelledError):
                await task
            return None
        return task.result()

    def time_cap_passed(self) -> bool:
        """Whether the leader has flown the scenario's time cap (vehicle time since AUTO), whatever the plan says."""
        return self.sim_time_s() - self.record.search_start_s >= self.scenario.stop.time_cap_s

    async def _wait_leader(self, t_end_s: float, seq: int | None = None) -> None:
        """Until the leader is within 1 s of plan time ``t_end_s``, at mission item ``seq``, or past the time cap.

        The cap is a safety net: a vehicle that stops progressing along its mission (e.g. an
        autopilot orbiting a waypoint it cannot reach) must not keep the run waiting forever.
        """
        lead = self.vehicles[0]

        def done() -> bool:
            return (self.plan_time_s() >= t_end_s - 1.0 or (seq is not None and lead.plan_seq >= seq)
                    or self.time_cap_passed())

        await self._wait_until(done)

    async def _wait_until(self, cond: Callable[[], bool]) -> None:
        assert self._stop is not None
        while not cond() and not self._stop.is_set():
            await asyncio.sleep(self.opts.poll_s)
